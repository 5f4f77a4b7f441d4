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
    spectrum = load_spectrum(args.floor, args.axis, [build_model(d) for _, d in designs])
    rep = assess_site(spectrum, designs, args.axis, comp, err or 0.0)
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
    return _verdicts.exit_code(args, findings)
