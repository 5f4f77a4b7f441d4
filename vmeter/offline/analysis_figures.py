"""Figures of an offline analysis: casing PSD with the VC curves, the reading error and its
cumulative RMS beside Eq 16, and Fig 8 from a sweep (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vmeter.errors import VmeterError
from vmeter.files import make_dirs
from vmeter.frequency import transfer
from vmeter.instrument.block import AXES
from vmeter.offline.loading import meter_model

__all__ = ["write_figures", "sweep_figure"]


def write_figures(result: dict, out_dir, stem: str | None = None, force: bool = False) -> list:
    """PNG figures of :func:`analyze`'s result into ``out_dir``: ``<stem>-psd.png`` (PSD and
    VC curves), ``<stem>-error.png`` (Δφ error in time, measured and Eq 16 cumulative RMS) and,
    for a sweep, ``<stem>-transmissibility.png`` (Fig 8).  Returns the paths written."""
    from vmeter.files import pyplot
    from vmeter.floor import CURVES, floor_curve

    plt = pyplot("the analysis figures")

    out_dir = Path(out_dir)
    stem = stem or Path(result["path"]).stem
    a = result["_arrays"]
    planned = []
    if "psd" in a:
        planned.append("psd")
    if "dphi_err" in a:
        planned.append("error")
    if "sweep" in a:
        planned.append("transmissibility")
    paths = [out_dir / f"{stem}-{p}.png" for p in planned]
    clash = [p for p in paths if p.exists()]
    if clash and not force:
        raise VmeterError(f"{clash[0]} exists; refusing to overwrite it (use `force=True`)")
    if out_dir.exists() and not out_dir.is_dir():
        raise VmeterError(f"`out_dir` {out_dir}: not a folder")
    make_dirs(out_dir)
    written = []
    title = Path(result["path"]).name
    if "psd" in a:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        f, p = a["psd_f_hz"], a["psd"]
        for i, name in enumerate(AXES):
            if np.any(p[i][1:] > 0) and name in result["accel"]["axes_excited"]:
                ax.loglog(f[1:], p[i][1:], lw=1.2, label=f"$a_{{{name[1]}}}$ ({name})")
        for c in CURVES:
            if c.startswith("VC-"):
                fc, pc = floor_curve(c, f_min_hz=1.0, f_max_hz=1000.0)
                ax.loglog(fc, pc, lw=0.7, color="0.6", ls="--")
                ax.text(fc[-1], pc[-1], c, fontsize=6, color="0.4", va="center")
        acc = result["accel"]
        ax.set(xlabel="frequency [Hz]", ylabel="acceleration PSD [(m/s²)²/Hz]",
               title=f"{title}: casing acceleration, class {acc['vc_class']}",
               xlim=(1, max(f[-1], 10)))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        written.append(_save(fig, paths[planned.index("psd")]))
    if "dphi_err" in a:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6.5))
        t, e = a["t_out_s"], a["dphi_err"]
        ax1.plot(t, e * 1e3, lw=0.6)
        ax1.axvline(a["settle_s"], color="0.5", ls=":", lw=1)
        er = result["error"]
        ax1.set(xlabel="time [s]", ylabel="Δφ error [mrad]",
                title=f"{title}: reading error, RMS {er['dphi_rms_rad'] * 1e3:.4g} mrad "
                      f"({er['rms_error_g_h']:.3g} g/h) after {a['settle_s']:g} s")
        ax1.grid(True, alpha=0.3)
        if "err_cum" in a:
            ax2.semilogx(a["err_f_hz"][1:], a["err_cum"][1:] * 1e3,
                         label="measured, vs reading frequency |f − f₃|")
        if "eq16_cum" in a:
            f = a["psd_f_hz"]
            for ax_name, c in a["eq16_cum"].items():
                ax2.semilogx(f[1:], c[1:] * 1e3, ls="--",
                             label=f"Eq 16 from the recorded PSD ({ax_name}), vs disturbance f")
        ax2.set(xlabel="frequency [Hz]", ylabel="cumulative RMS Δφ [mrad]")
        ax2.grid(True, which="both", alpha=0.3)
        ax2.legend(fontsize=8)
        written.append(_save(fig, paths[planned.index("error")]))
    if "sweep" in a:
        written.append(sweep_figure(a["sweep"], a["design"], paths[planned.index("transmissibility")],
                                    title=title))
    return written


def sweep_figure(sw, design, path, title: str = "") -> Path:
    """Fig 8: the sweep estimates of |T_Δφ,a0| (lock-in, H1, RMS ratio) beside the model with
    and without the demodulation; written to ``path`` (PNG)."""
    from vmeter.files import pyplot

    plt = pyplot("the sweep figure")
    axis = sw.meta.get("axis", "ay")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    fm = np.geomspace(max(1.0, sw.freq_hz.min() * 0.8), sw.freq_hz.max() * 1.25, 800)
    model = meter_model(design)
    ax.semilogy(fm, np.abs(transfer.transmissibility(model, fm, axis, True,
                                                     f_drive_hz=sw.f_centre_hz)),
                color="k", lw=1.5, label="model, with demodulation (Eq 14)")
    ax.semilogy(fm, np.abs(transfer.transmissibility(model, fm, axis, False)),
                color="0.6", lw=0.8, ls="--", label="model, without demodulation")
    if sw.rms is not None and sw.rms.freq_hz.size:
        ax.semilogy(sw.rms.freq_hz, sw.rms.magnitude, ".", ms=3, alpha=0.6,
                    label=f"sweep: RMS Δφ / RMS a ({sw.meta.get('window_s', 1):g} s windows)")
    ax.semilogy(sw.freq_hz, sw.magnitude, ".", ms=3, alpha=0.8,
                label="sweep: lock-in of Δφ on the baseband acceleration")
    if sw.h1_freq_hz.size:
        good = sw.h1_coherence >= 0.5
        ax.semilogy(sw.h1_freq_hz, np.where(good, sw.h1_magnitude, np.nan), "-", lw=0.8,
                    label="H1 at baseband (coherence ≥ 0.5)")
    ax.axvspan(83, 93, color="C2", alpha=0.08)
    ax.set(xlabel=f"disturbance frequency [Hz] ({axis})",
           ylabel=f"|T_Δφ,{axis}| [rad/(m/s²)]",
           title=f"{title}: transmissibility from the sweep (Fig 8)".lstrip(": "))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, Path(path))


def _save(fig, path: Path) -> Path:
    from vmeter.files import save_figure

    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
