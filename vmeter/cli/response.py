"""``vmeter response``: transmissibility T_Δφ,a0 with and without demodulation (Eq 14, Fig 6)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vmeter.cli import _model
from vmeter.errors import VmeterError
from vmeter.model.modal import AXES


def register(subparsers) -> None:
    """Add ``vmeter response`` to the command parsers."""
    p = subparsers.add_parser("response", help="transmissibility of casing vibration to Δφ (Eq 14, Fig 6)")
    _model.common_flags(p)
    p.add_argument("--axis", default="ay", choices=AXES, help="casing axis (default ay)")
    p.add_argument("--fmin", type=float, default=10.0, help="lowest frequency, Hz (default 10)")
    p.add_argument("--fmax", type=float, default=500.0, help="highest frequency, Hz (default 500)")
    p.add_argument("--points", type=int, default=200, help="log-spaced frequencies (default 200)")
    p.add_argument("--csv", metavar="FILE", help="write the table as CSV")
    p.add_argument("--png", metavar="FILE", help="write a log-log plot")
    p.set_defaults(func=cmd_response)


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
    csv_path = _model.check_output(args.csv, "--csv", [args.design])
    png_path = _model.check_output(args.png, "--png", [args.design, args.csv])
    f = _frequencies(args)
    model, flow = _model.model_from_args(args)
    f3 = transfer.actuation_frequency_hz(model, flow)
    t = np.abs(transfer.transmissibility(model, f, args.axis, demod=False, mass_flow_kg_s=flow)) * 1e3
    td = np.abs(transfer.transmissibility(model, f, args.axis, demod=True, mass_flow_kg_s=flow,
                                          f_drive_hz=f3)) * 1e3
    unit = _model.unit(args.axis)
    col = f"mrad_per_{unit.replace('/', '_')}"
    if csv_path is not None:
        lines = [f"frequency_hz,t_{col},t_demod_{col}"]
        lines += [f"{a!r},{b!r},{c!r}" for a, b, c in zip(f.tolist(), t.tolist(), td.tolist())]
        write_text_atomic(csv_path, "\n".join(lines) + "\n")
    if png_path is not None:
        _plot(png_path, model, f, t, td, args.axis, unit, f3)
    if args.json:
        _model.print_json(_model.header(model, flow) | {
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

