"""``vmeter estimate``: σ_Δφ of a floor PSD (Eq 16) and the flow error σ_Δφ / S (Table 1)."""

from __future__ import annotations

import math

import numpy as np

from vmeter.cli import _args, _model, _verdicts
from vmeter.errors import InputDataError, VmeterError, check_accel_m_s2
from vmeter.model.modal import AXES
from vmeter.paper import TABLE1
from vmeter.paper import TABLE1_BAND_HZ as FLAT_BAND_HZ


def register(subparsers) -> None:
    """Add ``vmeter estimate`` to the command parsers."""
    p = subparsers.add_parser("estimate", help="RMS phase and flow error of a floor PSD (Eq 16, Table 1)")
    _model.common_flags(p)
    p.add_argument("--psd", metavar="FILE.csv", help="acceleration PSD, header frequency_hz,psd")
    p.add_argument("--axis", default="ay", choices=AXES, help="casing axis of the PSD (default ay)")
    p.add_argument("--rms", type=float, metavar="R",
                   help="RMS acceleration: scales --psd to it, or a flat 10–500 Hz spectrum")
    p.add_argument("--compensate", choices=["off", "model"], default="off",
                   help="what remains with the model compensation filter and the design's "
                        "casing accelerometer (its noise, bandwidth, gain error)")
    p.add_argument("--youngs-error", type=float, default=0.0, metavar="REL",
                   help="with --compensate: the filter's model has Young's modulus off by REL "
                        "(e.g. 0.01), a stated model mismatch (default 0: exact)")
    p.add_argument("--accel-noise", type=float, default=None, metavar="M_S2_RTHZ",
                   help="with --compensate: accelerometer noise density (default: the design's)")
    _verdicts.strict_flag(p)
    p.set_defaults(func=cmd_estimate)


def cmd_estimate(args) -> int:
    """``vmeter estimate``: σ_Δφ of a PSD (Eq 16) and the flow error σ_Δφ / S."""
    from vmeter.frequency import transfer
    from vmeter.psdfile import read_psd_csv
    if args.rms is not None:
        check_accel_m_s2(args.rms, "--rms", zero_ok=True)
    if args.compensate == "off" and args.accel_noise is not None:  # (it would be ignored)
        raise VmeterError("--accel-noise: needs --compensate model")
    _args.youngs_error(args.youngs_error, args.compensate)
    psd_data = read_psd_csv(args.psd) if args.psd else None
    model, flow = _model.model_from_args(args)
    s = _model.sensitivity(model, flow)
    comp = _compensation(args, model) if args.compensate != "off" else None

    def one(f_hz, psd):
        try:
            sig = transfer.sigma_dphi(model, f_hz, psd, args.axis, True, flow)
            if comp is not None:
                from vmeter.frequency.compensated import compensated_sigma_dphi

                c = compensated_sigma_dphi(model, comp[0], comp[1], f_hz, psd, args.axis, flow)
                comp_rows.append(c)
                sig = c["sigma_compensated_rad"]
        except ValueError as exc:
            raise InputDataError(f"{args.psd or 'spectrum'}: {exc}") from None
        return sig, (None if s is None else sig / abs(s))

    comp_rows: list[dict] = []
    head = _model.header(model, flow) | {"axis": args.axis, "demod": True, "sensitivity_rad_s_kg": s}
    if comp is not None:
        head |= {"compensate": "model", "youngs_error_rel": args.youngs_error,
                 "accelerometer": comp[1].__dict__ | {"axes": list(comp[1].axes)}}
    if psd_data is not None or args.rms is not None:
        if psd_data is not None:
            f_hz, psd = psd_data
            rms_in = float(np.sqrt(np.trapezoid(psd, f_hz)))
            if args.rms is not None:
                if rms_in == 0:
                    raise InputDataError(f"{args.psd}: an all-zero PSD cannot be scaled to --rms")
                psd = psd * (args.rms / rms_in) ** 2
            source = args.psd
        else:
            f_hz, psd = transfer.flat_psd(args.rms, *FLAT_BAND_HZ)
            source = f"flat {FLAT_BAND_HZ[0]:g}-{FLAT_BAND_HZ[1]:g} Hz"
        rms = float(np.sqrt(np.trapezoid(psd, f_hz)))
        from vmeter.assessment.error_band import error_band
        from vmeter.assessment.findings import Finding

        band = error_band(model, args.axis)
        warnings = []
        if f_hz[0] > band.f_lo_hz or f_hz[-1] < band.f_hi_hz:
            warnings.append(Finding(
                "bandwidth", f"{source} covers {f_hz[0]:.4g}–{f_hz[-1]:.4g} Hz, but the error "
                f"of {model.design.name} comes from {band.text()} (99 % of Eq 16 for a flat "
                "floor)", ("sigma_dphi",)))
            sig = sflow = None
        else:
            sig, sflow = one(f_hz, psd)
        out = head | {"spectrum": source, "rms": rms, "f_min_hz": float(f_hz[0]),
                      "f_max_hz": float(f_hz[-1]), "error_band_hz": [band.f_lo_hz, band.f_hi_hz],
                      "sigma_dphi_rad": sig, "sigma_flow_kg_s": sflow, "warnings": warnings}
        if comp_rows:
            out |= _comp_fields(comp_rows[0])
        if args.json:
            _model.print_json(out)
            return _verdicts.exit_code(args, warnings)
        print(f"spectrum: {source}  ({f_hz[0]:g}-{f_hz[-1]:g} Hz, RMS {rms:.4g} {_model.unit(args.axis)}, axis {args.axis})")
        if sig is None:
            print(f"sigma_dphi: cannot be told from this spectrum: {warnings[0].message}")
            _verdicts.print_findings(warnings)
            return _verdicts.exit_code(args, warnings)
        if comp_rows:
            c = comp_rows[0]
            print(f"sigma_dphi without compensation (Eq 16): {c['sigma_uncompensated_rad'] * 1e3:.4g} mrad")
            print(f"  remaining: model mismatch {c['sigma_path_rad'] * 1e3:.4g} mrad, accelerometer "
                  f"noise {c['sigma_noise_rad'] * 1e3:.4g} mrad; reduction {_db(c['reduction_db'])}")
        print(f"sigma_dphi (Eq 16{', compensated' if comp_rows else ''}): {sig * 1e3:.4g} mrad")
        print("sigma_flow: " + ("n/a (no fluid)" if sflow is None else f"{sflow:.4g} kg/s ({sflow * 3.6e6:.4g} g/h)"))
        _pair_line(model)
        return 0

    cases = []
    for row in TABLE1:
        rms = row.disturbance_rms_m_s2
        sig, sflow = one(*transfer.flat_psd(rms, *FLAT_BAND_HZ))
        cases.append({"experiment": row.experiment, "rms_m_s2": rms, "sigma_dphi_rad": sig,
                      "sigma_flow_kg_s": sflow, "paper_measured_mrad": row.measured_rad * 1e3,
                      "paper_model_mrad": row.model_rad * 1e3}
                     | (_comp_fields(comp_rows[-1]) if comp_rows else {}))
    out = head | {
        "spectrum": f"paper Table 1: flat {FLAT_BAND_HZ[0]:g}-{FLAT_BAND_HZ[1]:g} Hz",
        "cases": cases,
        "sigma_dphi_rad": [c["sigma_dphi_rad"] for c in cases],
        "sigma_flow_kg_s": [c["sigma_flow_kg_s"] for c in cases],
    }
    if args.json:
        _model.print_json(out)
        return 0
    print(f"flat {FLAT_BAND_HZ[0]:g}-{FLAT_BAND_HZ[1]:g} Hz spectra along {args.axis} (paper Table 1); "
          f"design {out['design']}, fluid {out['fluid']}")
    if comp_rows:
        print(f"with the model compensation filter (Young's modulus off by {args.youngs_error:g}, "
              f"accelerometer noise {comp[1].noise_density_m_s2_rthz:g} m/s2/rtHz)")
    extra = f"  {'uncomp. [mrad]':>14}  {'reduction [dB]':>14}" if comp_rows else ""
    print(f"{'exp':>3}  {'RMS [m/s2]':>10}  {'sigma [mrad]':>12}  {'paper model':>11}  {'paper meas.':>11}  {'sigma_flow [g/h]':>16}" + extra)
    for c in cases:
        fl = "n/a" if c["sigma_flow_kg_s"] is None else f"{c['sigma_flow_kg_s'] * 3.6e6:.4g}"
        tail = (f"  {c['sigma_uncompensated_rad'] * 1e3:14.4g}  {_db(c['reduction_db']):>14}"
                if comp_rows else "")
        print(f"{c['experiment']:>3}  {c['rms_m_s2']:10.4g}  {c['sigma_dphi_rad'] * 1e3:12.4g}  "
              f"{c['paper_model_mrad']:11.4g}  {c['paper_measured_mrad']:11.4g}  {fl:>16}" + tail)
    _pair_line(model)
    return 0


def _pair_line(model) -> None:
    """For a dual-tube design: why one axis says little, and where every axis is."""
    if model.design.pair is not None:
        print("dual-tube design: each sensor reads tube A less tube B, so what moves both tubes "
              "alike does not reach Δφ; `vmeter modes` lists every casing axis and the "
              "wall-mismatch slope")


def _compensation(args, model):
    """(filter model, accelerometer) of ``estimate --compensate model``."""
    import dataclasses

    from vmeter.model import build_model

    design = model.design
    if design.accelerometer is None:
        raise VmeterError(f"--compensate: design {design.name!r} has no [accelerometer]")
    acc = design.accelerometer
    if args.accel_noise is not None:
        if not (math.isfinite(args.accel_noise) and args.accel_noise >= 0):
            raise VmeterError(f"--accel-noise: must be >= 0, got {args.accel_noise}")
        acc = dataclasses.replace(acc, noise_density_m_s2_rthz=float(args.accel_noise))
    if args.youngs_error == 0:
        return model, acc
    m = design.material
    wrong = dataclasses.replace(design, material=dataclasses.replace(
        m, youngs_modulus_pa=m.youngs_modulus_pa * (1.0 + args.youngs_error)))
    return build_model(wrong), acc


def _comp_fields(c: dict) -> dict:
    return {"sigma_uncompensated_rad": c["sigma_uncompensated_rad"],
            "sigma_path_rad": c["sigma_path_rad"], "sigma_noise_rad": c["sigma_noise_rad"],
            # an exact model with an ideal accelerometer leaves nothing: no finite dB
            "reduction_db": c["reduction_db"] if math.isfinite(c["reduction_db"]) else None}


def _db(x) -> str:
    return "complete" if x is None or not math.isfinite(x) else f"{x:.1f} dB"

