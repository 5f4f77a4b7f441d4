"""Figures 6, 8, 9 and the Table 1 comparison (matplotlib, Agg) and their CSV data."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsp.spectra import welch_psd
from vmeter import floor
from vmeter.experiments.disturbances import Disturbance, measurement_period_s, prepare_multisines
from vmeter.experiments.experiment_run import save_figure, write_csv
from vmeter.frequency import transfer
from vmeter.paper import FIT_BAND_HZ

VC_CURVES = ("VC-A", "VC-B", "VC-C", "VC-D", "VC-E")
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd")


def _plt():
    from vmeter.files import pyplot

    return pyplot("the experiment figures")


def fig6_data(model, axis: str = "ay") -> dict[str, np.ndarray]:
    """|T_Δφ,ay| (Eq 14) with and without the demodulation + low-pass, 5 Hz – 1 kHz."""
    f = np.unique(np.concatenate([np.geomspace(5.0, 1000.0, 3000),
                                  *(fm + np.linspace(-2, 2, 81) * max(fm * z, 0.05)
                                    for fm, z in zip(model.frequencies_hz, model.zeta))]))
    f = f[(f >= 5.0) & (f <= 1000.0)]
    return {"frequency_hz": f,
            "t_no_demod_rad_per_m_s2": np.abs(transfer.transmissibility(model, f, axis, demod=False)),
            "t_demod_rad_per_m_s2": np.abs(transfer.transmissibility(model, f, axis, demod=True))}


def write_fig6(model, out: Path) -> dict[str, Path]:
    """Write Fig 6 (T with and without demodulation) as CSV and PNG into ``out``."""
    d = fig6_data(model)
    csv, png = Path(out) / "fig6.csv", Path(out) / "fig6.png"
    write_csv(csv, d, "Fig 6: |T_dphi,ay| (Eq 14), rad per m/s2, without and with phase demodulation + LPF")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    ax.loglog(d["frequency_hz"], d["t_no_demod_rad_per_m_s2"], color="0.45", lw=1.2,
              label="without demodulation")
    ax.loglog(d["frequency_hz"], d["t_demod_rad_per_m_s2"], color="C0", lw=1.6,
              label=f"with demodulation + {model.design.electronics.lpf_cutoff_hz:g} Hz low-pass")
    for fm, name in zip(model.frequencies_hz[:4], ("mode 1 (Coriolis)", "mode 2", "mode 3 (actuation)", "mode 4 (Coriolis)")):
        if name != "mode 2":
            ax.axvline(fm, color="0.8", lw=0.8, zorder=0)
            ax.text(fm * 1.02, 2e-10, f"{fm:.0f} Hz\n{name}", fontsize=7, color="0.35", va="bottom")
    ax.set_xlim(5, 1000)
    ax.set_ylim(1e-10, 3e2)
    ax.set_xlabel("frequency of the casing acceleration a_y [Hz]")
    ax.set_ylabel("|T_Δφ,ay|  [rad / (m/s²)]")
    ax.set_title("Fig 6: casing a_y to phase difference Δφ (Eq 14), default design")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, png)
    return {"csv": csv, "png": png}


def fig9_data(disturbances, fs_hz: float, f_drive_hz: float) -> dict[str, np.ndarray]:
    """Welch PSD (1 Hz resolution) of one measurement period of each generated a_y."""
    cols: dict[str, np.ndarray] = {}
    n = int(round(measurement_period_s(fs_hz, f_drive_hz) * fs_hz))
    prepare_multisines(disturbances, fs_hz, f_drive_hz)  # on all cores
    for dist in disturbances:
        x = dist.multisine(fs_hz, f_drive_hz).generate(n)
        f, p = welch_psd(x, fs_hz, nperseg=int(fs_hz))
        cols.setdefault("frequency_hz", f)
        cols[f"exp{dist.experiment}_psd_m2_s4_hz"] = p
        cols[f"exp{dist.experiment}_rms_m_s2"] = np.array([np.sqrt(np.mean(x * x))])
    return cols


def write_fig9(disturbances: tuple[Disturbance, ...], fs_hz: float, f_drive_hz: float,
               out: Path) -> dict[str, Path]:
    """Write Fig 9 (the disturbance PSDs and the VC curves) as CSV and PNG into ``out``."""
    d = fig9_data(disturbances, fs_hz, f_drive_hz)
    csv, png = Path(out) / "fig9.csv", Path(out) / "fig9.png"
    f = d["frequency_hz"]
    cols = {"frequency_hz": f}
    cols.update({k: v for k, v in d.items() if k.endswith("_hz") and k != "frequency_hz"})
    write_csv(csv, cols, "Fig 9: Welch PSD of the generated a_y, (m/s2)^2/Hz, 1 Hz resolution")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    sel = (f >= 5) & (f <= 600)
    for dist, c in zip(disturbances, COLOURS):
        p = d[f"exp{dist.experiment}_psd_m2_s4_hz"]
        ax.loglog(f[sel], np.maximum(p[sel], 1e-14), color=c, lw=1.0,
                  label=f"exp {dist.experiment}: {dist.rms_m_s2:g} m/s² RMS")
    for name in VC_CURVES:
        fc, pc = floor.floor_curve(name, f_min_hz=4.0, f_max_hz=630.0)
        ax.loglog(fc, pc, color="0.3", lw=0.9, ls="--")
        k = np.searchsorted(fc, 7.0)
        ax.text(fc[k], pc[k] * 1.25, name, fontsize=7, color="0.25")
    ax.set_xlim(5, 600)
    ax.set_ylim(1e-12, 1e-2)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of a_y  [(m/s²)²/Hz]")
    ax.set_title("Fig 9: the five Table 1 disturbances (multisines) and the VC curves")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="lower right", fontsize=7.5, ncol=2)
    fig.tight_layout()
    save_figure(fig, png)
    return {"csv": csv, "png": png}


def write_fig8(result, out: Path, title_extra: str = "") -> dict[str, Path]:
    """Fig 8 from a :class:`dsp.transmissibility.SweepEstimate` (:func:`vmeter.experiments.shaker_sweep.analyse_sweep`)."""
    a = result
    csv, csv_h1, png = Path(out) / "fig8.csv", Path(out) / "fig8_h1.csv", Path(out) / "fig8.png"
    write_csv(csv, {"frequency_hz": a.freq_hz, "sweep_rad_per_m_s2": a.magnitude,
                    "model_rad_per_m_s2": a.model, "noise_floor_rad_per_m_s2": a.noise_floor,
                    "below_noise_floor": a.below_floor, "window_s": a.window_s},
              "Fig 8: sweep estimate (lock-in on the reading) of |T_dphi,ay| vs the model")
    write_csv(csv_h1, {"frequency_hz": a.h1_freq_hz, "h1_rad_per_m_s2": a.h1_magnitude,
                       "coherence": a.h1_coherence, "model_rad_per_m_s2": a.h1_model},
              "Fig 8: H1 estimate at baseband (f = f3 + nu) vs the model")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    f = a.freq_hz
    fm = np.geomspace(f[0], f[-1], 2000)
    ax.loglog(f, a.model, color="k", lw=1.5, label="model, Eq 14 with demodulation", zorder=3)
    ok = ~a.below_floor
    ax.loglog(f[ok], a.magnitude[ok], ".", color="C0", ms=4,
              label="sweep: reading / casing acceleration")
    if np.any(a.below_floor):
        ax.loglog(f[a.below_floor], a.magnitude[a.below_floor], ".", color="0.65", ms=3,
                  label="sweep, below the noise floor")
        _shade(ax, f, a.below_floor)
    ax.loglog(f, a.noise_floor, ":", color="0.4", lw=1.0, label="noise floor of the sweep estimate")
    good = a.h1_coherence >= 0.5
    h1 = np.where(good, a.h1_magnitude, np.nan)
    ax.loglog(a.h1_freq_hz, h1, "-", color="C1", lw=1.0, alpha=0.9,
              label="H1 (coherence ≥ 0.5)")
    ax.axvspan(*FIT_BAND_HZ, color="C2", alpha=0.08, lw=0)
    ax.set_xlim(f[0], f[-1])
    lo = np.nanmin(np.concatenate([a.model, a.noise_floor]))
    ax.set_ylim(max(lo * 0.3, 1e-9), 1.0)
    ax.set_xlabel("sweep frequency [Hz]")
    ax.set_ylabel("|T_Δφ,ay|  [rad / (m/s²)]")
    ax.set_title("Fig 8: transmissibility from a virtual shaker sweep" + title_extra, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="lower center", fontsize=7.5)
    del fm
    fig.tight_layout()
    save_figure(fig, png)
    return {"csv": csv, "csv_h1": csv_h1, "png": png}


def _shade(ax, f, mask):
    """Grey spans over the runs of ``mask`` (frequency ranges below the noise floor)."""
    idx = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for a, b in zip(idx[::2], idx[1::2]):
        lo = f[max(a - 1, 0)] if a > 0 else f[0]
        hi = f[min(b, f.size - 1)]
        ax.axvspan(lo, hi, color="0.5", alpha=0.12, lw=0)


def write_table1_figure(rows, out: Path) -> dict[str, Path]:
    """Bar chart: our measured / Eq 16 / the paper's two columns, per experiment (log y)."""
    png = Path(out) / "table1.png"
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    x = np.arange(len(rows))
    w = 0.2
    series = [("virtual meter, measured", [r.measured_rms_rad for r in rows], "C0"),
              ("our Eq 16", [r.model_rad for r in rows], "C0"),
              ("paper, measured", [r.paper_measured_rad for r in rows], "C3"),
              ("paper, Eq 16", [r.paper_model_rad for r in rows], "C3")]
    for k, (lab, v, c) in enumerate(series):
        ax.bar(x + (k - 1.5) * w, np.asarray(v) * 1e3, w, label=lab, color=c,
               alpha=1.0 if "measured" in lab else 0.45, edgecolor=c)
    ax.set_yscale("log")
    ax.set_xticks(x, [f"exp {r.experiment}\n{r.disturbance_rms_m_s2:g} m/s²" for r in rows])
    ax.set_ylabel("RMS Δφ  [mrad]")
    ax.set_title("Table 1: flow error (Δφ RMS) from the five disturbances")
    ax.grid(True, axis="y", which="both", alpha=0.25)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    save_figure(fig, png)
    return {"png": png}
