"""The sensor characteristic and Table 1 experiment 5.

The paper's measured σ_Δφ of experiment 5 is 11 % above its model ("non-linear effects… due to
the limited sensor range, resulting in a higher measurement value"); a symmetric hard clip makes
ours fall below Eq 16 instead.  An even-order term in the sensors' characteristic
``s = x + k2·x² + k3·x³`` can raise it: in ``y_cor = (s1 + s2)/2`` it adds ``k2·(x_cor² + x_act²)``,
and the square of the large response of the Coriolis mode 1 (f₁ ≈ 42 Hz) lies around
2·f₁ ≈ 84 Hz, 4 Hz from the drive at f₃ ≈ 88 Hz, inside the demodulator's 5 Hz low-pass.  It grows
with the square of the disturbance, so it shows in experiment 5 and hardly in 2–4.

This module runs Table 1 with a characteristic (:func:`table1_with_characteristic`) and computes
the spectrum of y_cor before demodulation with and without it (:func:`ycor_spectra`), the
mechanism; ``tools/sensor_characteristic.py`` prints the table and draws the spectra.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dsp.spectra import band_integral, welch_psd
from vmeter.experiments.disturbances import (
    Disturbance,
    measurement_period_s,
    prepare_multisines,
    table1_disturbances,
)
from vmeter.experiments.experiment_run import DelayedSource, run_experiment
from vmeter.experiments.table1 import Table1Result, run_one
from vmeter.frequency import transfer
from vmeter.instrument.meter import settle_time_s
from vmeter.model.design import Design, validate


@dataclass(frozen=True)
class Characteristic:
    """A sensor characteristic s = x + k2·x² + k3·x³ with its range (hard limit ±range_m)."""

    quadratic_per_m: float = 0.0
    cubic_per_m2: float = 0.0
    range_m: float = 85e-6

    def deviation(self, x_m: float) -> float:
        """(s − x)/x at a displacement."""
        return self.quadratic_per_m * x_m + self.cubic_per_m2 * x_m**2

    def apply(self, design: Design) -> Design:
        """The design with these sensors (validated: the characteristic must rise over the range)."""
        d = dataclasses.replace(design, sensors=dataclasses.replace(
            design.sensors, quadratic_per_m=self.quadratic_per_m, cubic_per_m2=self.cubic_per_m2,
            range_m=self.range_m))
        validate(d)
        return d


#: The characteristic chosen (docs/design/experiments.md): 2.5 % low at +70 µm and 2.5 % high
#: at −70 µm (an asymmetric sensor whose gain falls as the gap grows), with the range at 110 µm.
#: With the shipped 85 µm hard range no characteristic within 3 % of linear lifts experiment 5
#: above Eq 16: the clip removes the large Coriolis-mode excursions whose squares make the 84 Hz.
CHOSEN = Characteristic(quadratic_per_m=-0.025 / 70e-6, cubic_per_m2=0.0, range_m=110e-6)


def table1_with_characteristic(design: Design, ch: Characteristic, experiments=(2, 3, 4, 5),
                               periods: int = 1, model=None) -> list[Table1Result]:
    """Table 1 experiments on ``design`` with the sensor characteristic ``ch``.

    The Eq 16 estimate does not depend on the sensors (a linear model), so ``ratio`` of each row
    is measured / Eq 16 with the characteristic in the measurement only.
    """
    d = ch.apply(design)
    if model is None:
        from vmeter.model.cache import cached_model

        model = cached_model(d)
    chosen = [dist for dist in table1_disturbances() if dist.experiment in experiments]
    prepare_multisines(chosen, float(d.electronics.fs_hz), transfer.actuation_frequency_hz(model))
    return [run_one(d, dist, model=model, periods=periods, no_range=False, progress=False)
            for dist in chosen]


@dataclass(frozen=True)
class YcorSpectra:
    """Welch PSDs of the measured y_cor = (s1 + s2)/2 of one experiment, m²/Hz.

    ``psd_difference`` is that of y_cor(with) − y_cor(linear) (same seed, same multisine);
    ``psd_predicted`` that of the even- and odd-order products the characteristic makes of the
    linear run's own sensor signals, ((P(s1) − s1) + (P(s2) − s2))/2 with P(x) = x + k2x² + k3x³
    — for a quadratic k2·(y_cor² + y_act²), whose y_cor² part sits around 2·f₁.
    """

    f_hz: np.ndarray
    psd_linear: np.ndarray
    psd_characteristic: np.ndarray
    psd_difference: np.ndarray
    psd_predicted: np.ndarray
    f_drive_hz: float
    f_coriolis_hz: float
    lpf_cutoff_hz: float

    def band_rms_m(self, which: str, centre_hz: float | None = None) -> float:
        """RMS of one spectrum ('linear', 'characteristic', 'difference', 'predicted') in
        centre ± the low-pass cutoff (default centre: f₃, the band that reaches the reading)."""
        c = self.f_drive_hz if centre_hz is None else centre_hz
        p = getattr(self, f"psd_{which}")
        return float(np.sqrt(band_integral(self.f_hz, p, c - self.lpf_cutoff_hz,
                                           c + self.lpf_cutoff_hz)))


def _signals(design: Design, dist: Disturbance, model, seconds: float):
    """Measured s1, s2 over ``seconds`` after settling (the same multisine as Table 1)."""
    f_drive = transfer.actuation_frequency_hz(model)
    fs = float(design.electronics.fs_hz)
    settle = settle_time_s(design)
    seed = dist.experiment
    gen = dist.multisine(fs, f_drive, seed=seed)
    s1, s2 = [], []

    def source(meter):
        gen.reset()
        return DelayedSource(gen, 0, "ay")

    def on_block(b):
        sel = b.t_ns() > settle * 1e9
        s1.append(b.s1_m[sel])
        s2.append(b.s2_m[sel])

    run_experiment(design, settle + seconds, source, model=model, seed=seed, on_block=on_block,
                   progress=False)
    return np.concatenate(s1), np.concatenate(s2), fs


def ycor_spectra(design: Design, ch: Characteristic, experiment: int = 5,
                 seconds: float | None = None, model=None) -> YcorSpectra:
    """Spectra of y_cor before demodulation, for the linear sensors of ``design`` and with ``ch``
    (same range), under one Table 1 disturbance."""
    from vmeter.model.cache import cached_model

    model = cached_model(design) if model is None else model
    dist = next(d for d in table1_disturbances() if d.experiment == experiment)
    f_drive = transfer.actuation_frequency_hz(model)
    if seconds is None:
        seconds = measurement_period_s(float(design.electronics.fs_hz), f_drive)
    linear = dataclasses.replace(ch, quadratic_per_m=0.0, cubic_per_m2=0.0)
    a1, a2, fs = _signals(linear.apply(design), dist, model, seconds)
    b1, b2, _ = _signals(ch.apply(design), dist, model, seconds)
    y0, y1 = 0.5 * (a1 + a2), 0.5 * (b1 + b2)  # Eq 9, as measured

    def extra(x):
        return (ch.quadratic_per_m + ch.cubic_per_m2 * x) * x * x

    nper = int(fs * 4)  # 0.25 Hz resolution
    f, p0 = welch_psd(y0, fs, nperseg=nper)
    _, p1 = welch_psd(y1, fs, nperseg=nper)
    _, pd = welch_psd(y1 - y0, fs, nperseg=nper)
    _, pp = welch_psd(0.5 * (extra(a1) + extra(a2)), fs, nperseg=nper)
    f1 = float(model.frequencies_hz[[m.role for m in model.modes].index("coriolis")])
    return YcorSpectra(f_hz=f, psd_linear=p0, psd_characteristic=p1, psd_difference=pd,
                       psd_predicted=pp, f_drive_hz=f_drive, f_coriolis_hz=f1,
                       lpf_cutoff_hz=design.electronics.lpf_cutoff_hz)


def plot_ycor_spectra(path, s: YcorSpectra, ch: Characteristic, title: str = "") -> None:
    """The spectra, the band f₃ ± cutoff that reaches the reading and 2·f₁ marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vmeter.files import save_figure

    fig, ax = plt.subplots(figsize=(9, 5), dpi=110)
    sel = (s.f_hz >= 20) & (s.f_hz <= 200)

    def amp(p):
        return np.sqrt(p[sel]) * 1e9  # nm/√Hz

    name = (f"s = x {ch.quadratic_per_m:+.4g}·x²" + (f" {ch.cubic_per_m2:+.3g}·x³" if ch.cubic_per_m2 else "")
            + f" ({ch.deviation(70e-6):+.1%} at +70 µm), range ±{ch.range_m * 1e6:g} µm")
    ax.semilogy(s.f_hz[sel], amp(s.psd_linear), lw=0.8, color="C0", label="y_cor, linear sensors")
    ax.semilogy(s.f_hz[sel], amp(s.psd_characteristic), lw=0.8, color="C1", alpha=0.8,
                label=f"y_cor, {name}")
    ax.semilogy(s.f_hz[sel], amp(s.psd_difference), lw=0.9, color="C3",
                label="difference of the two runs")
    ax.semilogy(s.f_hz[sel], amp(s.psd_predicted), lw=0.9, color="k", ls=":",
                label="predicted: (P(s1)−s1 + P(s2)−s2)/2 of the linear run")
    ax.axvspan(s.f_drive_hz - s.lpf_cutoff_hz, s.f_drive_hz + s.lpf_cutoff_hz, color="C2",
               alpha=0.15, label=f"f₃ ± {s.lpf_cutoff_hz:g} Hz: reaches the reading")
    for f, lab, y in ((s.f_coriolis_hz, "f₁", 1.01), (2 * s.f_coriolis_hz, "2·f₁", 1.01),
                      (s.f_drive_hz, "f₃", 1.05)):
        ax.axvline(f, color="grey", lw=0.7, ls="--")
        ax.text(f, y, lab, transform=ax.get_xaxis_transform(), ha="center", fontsize=8)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("y_cor before demodulation [nm/√Hz]")
    ax.set_title(title or "Table 1 exp 5: y_cor with and without the sensor characteristic",
                 fontsize=9, pad=22)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
