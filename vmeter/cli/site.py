"""``vmeter site``: VC class of a floor and, per design, the predicted flow error and the
frequencies that dominate it."""

from __future__ import annotations

from vmeter.cli import _studies, _verdicts
from vmeter.errors import VmeterError
from vmeter.files import dumps_json


def register(sub) -> None:
    """Add ``vmeter site`` to the command parsers."""
    p = sub.add_parser("site", help="predicted flow error of designs on a measured floor",
                       description="VC class of a floor (recording or PSD CSV) and, per design, the "
                                   "predicted flow error and the frequencies that dominate it.")
    p.add_argument("floor", help="floor recording (.mcap), PSD CSV (frequency_hz,psd) or a curve name")
    p.add_argument("--design", action="append", default=[], metavar="FILE",
                   help="design TOML (repeatable; default: the default design)")
    p.add_argument("--axis", default="ay", help="casing axis of the floor acceleration (default ay)")
    p.add_argument("--json", action="store_true", help="print JSON on stdout")
    p.add_argument("--mount", metavar="CORNER_HZ[,ZETA]", default=None,
                   help="also the error with the casing on an isolator of this corner frequency "
                        "(Hz) and damping ratio (default 0.05) on every axis; the casing is the "
                        "design's [casing], else 1 kg with 1e-3 kg·m² about each axis")
    _verdicts.strict_flag(p)
    _studies.compensate_flags(p)
    p.set_defaults(func=_site)


def _site(args) -> int:
    from vmeter.model import build_model
    from vmeter.model.design import load_design
    from vmeter.model.modal import AXES
    from vmeter.studies.floor_spectra import load_spectrum
    from vmeter.studies.site import assess_site

    if args.axis not in AXES:
        raise VmeterError(f"--axis: unknown casing axis {args.axis!r} (use one of {', '.join(AXES)})")
    designs = [(d, load_design(d)) for d in args.design] or [("default", load_design(None))]
    from vmeter.frequency.design_check import check_design

    for _, d in designs:  # the check every command makes when it loads a design
        check_design(d)
    for _, d in designs:
        comp, err = _studies.compensation(args, d)
    mount = None if args.mount is None else _mount(args.mount)
    if mount is not None and comp != "off":
        raise VmeterError("--mount: the isolator is weighed without compensation; drop --compensate")
    models = [build_model(d) for _, d in designs]
    if mount is not None:
        from vmeter.errors import DesignError
        from vmeter.studies.site import isolated

        try:
            iso = [isolated(d, mount) for _, d in designs]
        except DesignError as exc:
            raise VmeterError(f"--mount: {str(exc).removeprefix('mount.')}") from None
        models += [build_model(d) for d in iso]
    spectrum = load_spectrum(args.floor, args.axis, models)
    rep = assess_site(spectrum, designs, args.axis, comp, err or 0.0, mount)
    findings = _verdicts.all_findings(rep)
    if args.json:
        print(dumps_json(rep))
        return _verdicts.exit_code(args, findings)
    rms = _verdicts.with_ci(rep["rms_m_s2"], rep["rms_ci95_m_s2"], unit="m/s² RMS")
    mean = "" if rep["mean_m_s2"] is None else f", mean {rep['mean_m_s2']:.3g} m/s² (offset)"
    vc = ("class cannot be told" if rep["vc_class"] is None else
          f"class {rep['vc_class']}" + ("" if rep["vc_margin"] is None
                                        else f" (margin {rep['vc_margin']:.3g}x)"))
    print(f"floor {rep['spectrum']} ({rep['axis']}): {rms}{mean}, {vc}")
    _verdicts.print_findings(rep["warnings"])
    if comp == "model":
        print(f"  with model vibration compensation (filter's Young's modulus off by {err or 0:g})")
    for d in rep["designs"]:
        why = _verdicts.reason_for(d["warnings"])
        print(f"  {d['design']}: S {d['sensitivity_rad_s_kg']:.4g} rad·s/kg, error band "
              f"{d['error_band_hz'][0]:.1f}–{d['error_band_hz'][1]:.1f} Hz")
        if d["sigma_dphi_rad"] is None:
            print(f"    error: cannot be told from this log: {why}")
        else:
            print(f"    error {_verdicts.with_ci(d['flow_error_g_h'], d['flow_error_g_h_ci95'], unit='g/h RMS', digits=4)}"
                  f" ({100 * d['full_scale_fraction']:.3g}% of full scale), σΔφ "
                  f"{_verdicts.with_ci(d['sigma_dphi_rad'], d['sigma_dphi_ci95_rad'], 1e3, 'mrad', 4)}")
            bands = ", ".join(f"{b['centre_hz']:g} Hz {100 * b['share']:.0f}%" for b in d["bands"])
            print(f"    90% of it between {d['f05_hz']:.1f} and {d['f95_hz']:.1f} Hz (median "
                  f"{d['f50_hz']:.1f} Hz, peak {d['peak_hz']:.1f} Hz); bands: {bands}")
        _verdicts.print_findings([f for f in d["warnings"] if f.message != why], "    ")
        if "isolated" in d:
            _print_isolated(d)
    return _verdicts.exit_code(args, findings)


def _mount(text: str):
    """``CORNER_HZ[,ZETA]`` as a :class:`~vmeter.model.design.Mount` (VmeterError: one line)."""
    from vmeter.model.design import Mount

    parts = [p.strip() for p in str(text).split(",")]
    try:
        if not 1 <= len(parts) <= 2:
            raise ValueError
        vals = [float(p) for p in parts]
    except ValueError:
        raise VmeterError(f"--mount: expected CORNER_HZ or CORNER_HZ,ZETA (numbers), got {text!r}") from None
    return Mount(corner_hz=vals[0], **({"damping_ratio": vals[1]} if len(vals) == 2 else {}))


def _print_isolated(d) -> None:
    iso, spec = d["isolated"], d["isolator"]
    why = _verdicts.reason_for(iso["warnings"])
    print(f"    on an isolator at {spec['corner_hz']:g} Hz, damping ratio {spec['damping_ratio']:g} "
          f"(casing {spec['casing_mass_kg']:g} kg): S {iso['sensitivity_rad_s_kg']:.4g} rad·s/kg, "
          f"error band {iso['error_band_hz'][0]:.1f}–{iso['error_band_hz'][1]:.1f} Hz")
    if iso["sigma_dphi_rad"] is None:
        print(f"      error: cannot be told from this log: {why}")
    else:
        ratio = ("" if not d["sigma_dphi_rad"] else
                 f", {iso['sigma_dphi_rad'] / d['sigma_dphi_rad']:.3g}x without the isolator")
        print(f"      error {_verdicts.with_ci(iso['flow_error_g_h'], iso['flow_error_g_h_ci95'], unit='g/h RMS', digits=4)}, "
              f"σΔφ {_verdicts.with_ci(iso['sigma_dphi_rad'], iso['sigma_dphi_ci95_rad'], 1e3, 'mrad', 4)}{ratio}")
    _verdicts.print_findings([f for f in iso["warnings"] if f.message != why], "      ")
