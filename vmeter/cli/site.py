"""``vmeter site``: VC class of a floor and, per design, the predicted flow error and the
frequencies that dominate it."""

from __future__ import annotations

from vmeter.cli import _studies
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
    _studies.compensate_flags(p)
    p.set_defaults(func=_site)


def _site(args) -> int:
    from vmeter.model.design import load_design
    from vmeter.model.modal import AXES
    from vmeter.studies.floor_spectra import load_spectrum
    from vmeter.studies.site import assess_site

    if args.axis not in AXES:
        raise VmeterError(f"--axis: unknown casing axis {args.axis!r} (use one of {', '.join(AXES)})")
    spectrum = load_spectrum(args.floor, args.axis)
    designs = [(d, load_design(d)) for d in args.design] or [("default", load_design(None))]
    for _, d in designs:
        comp, err = _studies.compensation(args, d)
    rep = assess_site(spectrum, designs, args.axis, comp, err or 0.0)
    if args.json:
        print(dumps_json(rep))
        return 0
    print(f"floor {rep['spectrum']}: {rep['rms_m_s2']:.3g} m/s² RMS, class {rep['vc_class']} "
          f"(margin {rep['vc_margin']:.3g}x)")
    if comp == "model":
        print(f"  with model vibration compensation (filter's Young's modulus off by {err or 0:g})")
    for d in rep["designs"]:
        bands = ", ".join(f"{b['centre_hz']:g} Hz {100 * b['share']:.0f}%" for b in d["bands"])
        print(f"  {d['design']}: error {d['flow_error_g_h']:.4g} g/h RMS "
              f"({100 * d['full_scale_fraction']:.3g}% of full scale), σΔφ {d['sigma_dphi_rad'] * 1e3:.4g} mrad, "
              f"S {d['sensitivity_rad_s_kg']:.4g} rad·s/kg")
        print(f"    90% of it between {d['f05_hz']:.1f} and {d['f95_hz']:.1f} Hz (median {d['f50_hz']:.1f} Hz, "
              f"peak {d['peak_hz']:.1f} Hz); bands: {bands}")
    return 0

