"""``vmeter modes``, ``vmeter response``, ``vmeter estimate``: the model in the frequency domain.

* ``modes``    — natural frequencies and roles of the modes (Fig 4) and the sensitivity S (Eq 12);
* ``response`` — transmissibility T_Δφ,a0 with and without demodulation (Eq 14, Fig 6);
* ``estimate`` — σ_Δφ of a floor PSD (Eq 16) and the flow error σ_Δφ / S (Table 1).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from vmeter.cli import _args
from vmeter.errors import InputDataError, VmeterError, check_accel_m_s2
from vmeter.model.modal import AXES
from vmeter.paper import TABLE1
from vmeter.paper import TABLE1_BAND_HZ as FLAT_BAND_HZ


def register(subparsers) -> None:
    """Add ``vmeter modes``, ``response`` and ``estimate`` to the command parsers."""
    p = subparsers.add_parser("modes", help="natural frequencies, mode roles and the sensitivity S (Eq 12)")
    _common(p)
    p.set_defaults(func=cmd_modes)

    p = subparsers.add_parser("response", help="transmissibility of casing vibration to Δφ (Eq 14, Fig 6)")
    _common(p)
    p.add_argument("--axis", default="ay", choices=AXES, help="casing axis (default ay)")
    p.add_argument("--fmin", type=float, default=10.0, help="lowest frequency, Hz (default 10)")
    p.add_argument("--fmax", type=float, default=500.0, help="highest frequency, Hz (default 500)")
    p.add_argument("--points", type=int, default=200, help="log-spaced frequencies (default 200)")
    p.add_argument("--csv", metavar="FILE", help="write the table as CSV")
    p.add_argument("--png", metavar="FILE", help="write a log-log plot")
    p.set_defaults(func=cmd_response)

    p = subparsers.add_parser("estimate", help="RMS phase and flow error of a floor PSD (Eq 16, Table 1)")
    _common(p)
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
    p.set_defaults(func=cmd_estimate)


def _common(p) -> None:
    p.add_argument("--design", metavar="FILE", help="design TOML (default: the paper-like meter)")
    p.add_argument("--fluid", metavar="NAME|DENSITY", help="air, water, none or a density in kg/m3")
    p.add_argument("--flow", type=float, metavar="KG_S", help="mass flow, kg/s")
    p.add_argument("--json", action="store_true", help="machine-readable output")


# ---------------------------------------------------------------------------------------------


def _model(args):
    from vmeter.model import load_design  # (heavy: only when run)
    from vmeter.model.cache import cached_model
    design = load_design(args.design)
    if args.fluid is not None:
        design = design.with_fluid(args.fluid)
    if args.flow is not None:
        if not math.isfinite(args.flow):
            raise VmeterError(f"--flow: must be finite, got {args.flow}")
        design = design.with_flow(args.flow)
    flow = design.flow.mass_flow_kg_s
    if flow != 0 and design.fluid.density_kg_m3 <= 0:
        raise VmeterError(f"--flow: a mass flow of {flow:g} kg/s needs a fluid with density > 0 (fluid is {design.fluid.name})")
    try:
        model = cached_model(design)  # (bit for bit a fresh build; built and stored on a miss)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise VmeterError(f"{args.design or 'default design'}: cannot build the model ({exc})") from None
    return model, flow


def _sensitivity(model, flow):
    """S at the given flow (or 1 % of full scale); None when the tube holds no fluid."""
    from vmeter.frequency import transfer
    if model.fe.fluid_mass_per_m <= 0:
        return None
    try:
        return transfer.sensitivity(model, flow if flow else None)
    except ValueError as exc:
        raise VmeterError(f"sensitivity: {exc}") from None


def _header(model, flow) -> dict:
    d = model.design
    return {
        "design": d.name,
        "fluid": d.fluid.name,
        "fluid_density_kg_m3": d.fluid.density_kg_m3,
        "mass_flow_kg_s": flow,
    }


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def _unit(axis: str) -> str:
    return "m/s2" if axis.startswith("a") else "rad/s2"


def _check_output(path: str | None, flag: str, inputs) -> Path | None:
    """An output path whose directory exists and that is none of the input files."""
    if path is None:
        return None
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputDataError(f"{flag} {p}: directory {parent} does not exist")
    if p.is_dir():
        raise InputDataError(f"{flag} {p}: is a directory")
    for other in inputs:
        if other is not None and Path(other).exists() and p.exists() and p.resolve() == Path(other).resolve():
            raise InputDataError(f"{flag} {p}: would overwrite an input file")
    return p


# ---------------------------------------------------------------------------------------------


def cmd_modes(args) -> int:
    """``vmeter modes``: natural frequencies, mode roles and S (Eq 12)."""
    from vmeter.frequency import transfer
    model, flow = _model(args)
    at = transfer.modes_at_flow(model, flow)  # eigenvalues of Eq 10 at Φ, followed from Φ = 0
    onset = at.onset
    s = None if onset is not None else _sensitivity(model, flow)
    f_act = None if onset is not None else transfer.actuation_frequency_hz(model, flow)
    modes = []
    for m, f, f0, z in zip(model.modes, at.frequency_hz, at.frequency_zero_flow_hz, at.damping_ratio):
        modes.append(m.as_dict() | {"frequency_hz": float(f), "frequency_zero_flow_hz": float(f0),
                                    "damping_ratio": float(z)})
    stability = None
    if onset is not None:
        stability = {"kind": onset.kind, "onset_mass_flow_kg_s": abs(onset.mass_flow_kg_s),
                     "mode": onset.mode, "onset_velocity_u": onset.velocity_u}
    out = _header(model, flow) | {
        "modes": modes,
        "actuation_mode": model.act_mode + 1,
        "actuation_frequency_hz": f_act,
        "sensitivity_rad_s_kg": s,
        "stability": stability,
    }
    if args.json:
        _print_json(out)
        return 0
    print(f"design: {out['design']}   fluid: {out['fluid']} ({out['fluid_density_kg_m3']:g} kg/m3)   "
          f"flow: {flow:g} kg/s")
    print(f"{'mode':>4}  {'f [Hz]':>10}  {'f(0) [Hz]':>10}  {'shift':>9}  {'zeta':>9}  "
          f"{'plane':<13} {'symmetry':<14} role")
    for m in modes:
        shift = m["frequency_hz"] / m["frequency_zero_flow_hz"] - 1
        print(f"{m['index']:>4}  {m['frequency_hz']:10.4f}  {m['frequency_zero_flow_hz']:10.4f}  "
              f"{shift:9.2e}  {m['damping_ratio']:9.2e}  {m['plane']:<13} {m['symmetry']:<14} {m['role']}")
    if onset is not None:
        verb = "diverges (static buckling)" if onset.kind == "divergence" else "flutters"
        print(f"unstable: the tube {verb} at {abs(onset.mass_flow_kg_s):.6g} kg/s "
              f"(u = v·L·sqrt(m_f/EI) = {onset.velocity_u:.4f}, mode {onset.mode}), below the "
              f"{abs(flow):g} kg/s asked for; no drive frequency or sensitivity there")
        return 0
    print(f"actuation frequency: {f_act:.3f} Hz")
    print("sensitivity S (Eq 12): " + ("n/a (no fluid)" if s is None else f"{s:.4g} rad·s/kg"))
    return 0


def _frequencies(args) -> np.ndarray:
    if not (math.isfinite(args.fmin) and args.fmin > 0):
        raise VmeterError(f"--fmin: must be a frequency > 0 Hz, got {args.fmin}")
    if not (math.isfinite(args.fmax) and args.fmax > args.fmin):
        raise VmeterError(f"--fmax: must be above --fmin ({args.fmin:g} Hz), got {args.fmax}")
    if not 2 <= args.points <= 1_000_000:
        raise VmeterError(f"--points: must be 2..1000000, got {args.points}")
    return np.geomspace(args.fmin, args.fmax, args.points)


def cmd_response(args) -> int:
    """``vmeter response``: T_Δφ,a0 with and without demodulation (Eq 14)."""
    from vmeter.frequency import transfer
    from vmeter.psdfile import write_text_atomic
    csv_path = _check_output(args.csv, "--csv", [args.design])
    png_path = _check_output(args.png, "--png", [args.design, args.csv])
    f = _frequencies(args)
    model, flow = _model(args)
    f3 = transfer.actuation_frequency_hz(model, flow)
    t = np.abs(transfer.transmissibility(model, f, args.axis, demod=False, mass_flow_kg_s=flow)) * 1e3
    td = np.abs(transfer.transmissibility(model, f, args.axis, demod=True, mass_flow_kg_s=flow,
                                          f_drive_hz=f3)) * 1e3
    unit = _unit(args.axis)
    col = f"mrad_per_{unit.replace('/', '_')}"
    if csv_path is not None:
        lines = [f"frequency_hz,t_{col},t_demod_{col}"]
        lines += [f"{a!r},{b!r},{c!r}" for a, b, c in zip(f.tolist(), t.tolist(), td.tolist())]
        write_text_atomic(csv_path, "\n".join(lines) + "\n")
    if png_path is not None:
        _plot(png_path, model, f, t, td, args.axis, unit, f3)
    if args.json:
        _print_json(_header(model, flow) | {
            "axis": args.axis,
            "unit": f"mrad/({unit})",
            "actuation_frequency_hz": f3,
            "mode_frequencies_hz": model.frequencies_hz.tolist(),
            "frequency_hz": f.tolist(),
            "t_mrad": t.tolist(),
            "t_demod_mrad": td.tolist(),
            "csv": str(csv_path) if csv_path else None,
            "png": str(png_path) if png_path else None,
        })
        return 0
    print(f"|T_dphi,{args.axis}| in mrad/({unit}); demodulation at {f3:.3f} Hz, "
          f"{model.design.electronics.lpf_cutoff_hz:g} Hz low-pass")
    print(f"{'f [Hz]':>10}  {'no demod':>12}  {'demod':>12}")
    for a, b, c in zip(f, t, td):
        print(f"{a:10.3f}  {b:12.4g}  {c:12.4g}")
    for what, p in (("csv", csv_path), ("png", png_path)):
        if p is not None:
            print(f"wrote {what}: {p}")
    return 0


def _plot(path: Path, model, f, t, td, axis, unit, f3) -> None:
    from vmeter.files import pyplot

    plt = pyplot("--png")

    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
    bottom = max(t.min(), 1e-300) * 1e-4
    ax.loglog(f, t, label="without demodulation")
    ax.loglog(f, np.where(td >= bottom, td, np.nan),
              label=f"with demodulation + {model.design.electronics.lpf_cutoff_hz:g} Hz low-pass")
    for m in model.modes:
        if f[0] <= m.frequency_hz <= f[-1]:
            style = {"actuation": "-", "coriolis": "--"}.get(m.role, ":")
            ax.axvline(m.frequency_hz, color="grey", lw=0.8, ls=style)
            if m.role != "other":
                ax.text(m.frequency_hz, 1.01, f"{m.index}: {m.frequency_hz:.0f} Hz",
                        rotation=90, transform=ax.get_xaxis_transform(), fontsize=7, va="bottom",
                        ha="center")
    ax.set_ylim(bottom=bottom)
    ax.set_xlabel(f"disturbance frequency of {axis} [Hz]")
    ax.set_ylabel(f"|T_Δφ,{axis}| [mrad/({unit.replace('2', '²')})]")
    fig.suptitle(f"{model.design.name}: casing {axis} → Δφ (Eq 14), drive {f3:.1f} Hz", fontsize=9)
    ax.text(0.99, 0.98, "modes: — actuation, -- Coriolis, ··· other", transform=ax.transAxes,
            ha="right", va="top", fontsize=7, color="grey")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    from vmeter.files import save_figure

    save_figure(fig, path, dpi=100)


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
    model, flow = _model(args)
    s = _sensitivity(model, flow)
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
    head = _header(model, flow) | {"axis": args.axis, "demod": True, "sensitivity_rad_s_kg": s}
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
        sig, sflow = one(f_hz, psd)
        out = head | {"spectrum": source, "rms": rms, "f_min_hz": float(f_hz[0]),
                      "f_max_hz": float(f_hz[-1]), "sigma_dphi_rad": sig, "sigma_flow_kg_s": sflow}
        if comp_rows:
            out |= _comp_fields(comp_rows[0])
        if args.json:
            _print_json(out)
            return 0
        print(f"spectrum: {source}  ({f_hz[0]:g}-{f_hz[-1]:g} Hz, RMS {rms:.4g} {_unit(args.axis)}, axis {args.axis})")
        if comp_rows:
            c = comp_rows[0]
            print(f"sigma_dphi without compensation (Eq 16): {c['sigma_uncompensated_rad'] * 1e3:.4g} mrad")
            print(f"  remaining: model mismatch {c['sigma_path_rad'] * 1e3:.4g} mrad, accelerometer "
                  f"noise {c['sigma_noise_rad'] * 1e3:.4g} mrad; reduction {_db(c['reduction_db'])}")
        print(f"sigma_dphi (Eq 16{', compensated' if comp_rows else ''}): {sig * 1e3:.4g} mrad")
        print("sigma_flow: " + ("n/a (no fluid)" if sflow is None else f"{sflow:.4g} kg/s ({sflow * 3.6e6:.4g} g/h)"))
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
        _print_json(out)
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
    return 0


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
