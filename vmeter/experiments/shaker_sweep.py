"""The shaker sweep of §3.2 (Eq 15, Fig 8) on the virtual meter.

The casing is still while the drive locks, then a_y = A·sin φ(t) sweeps exponentially from f1
to f2 in T seconds (Eq 15).  Two estimates of |T_Δφ,ay| come out of the run:

* **Sweep (the paper's way).** The reading divided by the casing acceleration at each sweep
  frequency.  A disturbance at f reaches the reading at the baseband frequency f − f₃ (phase
  demodulation), delayed by the low-pass.  So in a window around the time the sweep passes f
  (plus the low-pass group delay), the reading is fitted by least squares with the casing
  acceleration itself, shifted to baseband with the drive phase and delayed:
  ``Δφ ≈ Re(c·u(t − τ)) + const``, ``u = analytic(a_y)·e^{−jθ}``, and ``|c|`` is the estimate.
  This is a lock-in on the sweep: unlike the RMS of the reading in a window it does not fail
  at f ≈ f₃ (where the reading is nearly DC) and it rejects the noise outside the sweep's
  frequency, so the 42 Hz peak shows even though the low-pass takes 75 dB off it.
* **H1.** Welch cross-spectra of the baseband casing acceleration ``u`` and the complex phase
  ``z = 2·Y_cor/Y_act`` (Eq 11 in phasor form; the reading is Im z): ``H1 = P_uz / P_uu`` at
  the baseband frequency ν, plotted at f = f₃ + ν (|ν| < 50 Hz at the 100 Hz output rate).

Both estimates (and the paper's RMS ratio) are computed by the one Fig 8 analysis,
:func:`dsp.transmissibility.sweep_estimate`, which ``vmeter analyze`` and ``vmeter replay`` use
on recordings too; this module runs the sweep and feeds it.

The noise floor: a still run of the same meter gives the reading's noise PSD S(ν); noise alone
gives a lock-in estimate of RMS size ``sqrt(2·1.5·S(|ν|)/W)/A`` in a (Hann-weighted) window of
W seconds.
Estimates below twice that are marked as below the noise floor (as the paper marks the low and
high ends of Fig 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dsp.generators import ExpSweep
from dsp.transmissibility import (
    AnalyticSampler,
    SweepEstimate,
    WindowMoments,
    sweep_estimate,
)
from vmeter.errors import VmeterError, check_accel_m_s2, check_duration_s
from vmeter.experiments.experiment_run import DelayedSource, run_experiment
from vmeter.frequency import transfer
from vmeter.frequency.transfer import lowpass_delay_s
from vmeter.instrument.block import AXES
from vmeter.instrument.meter import settle_time_s
from vmeter.model.design import Design
from vmeter.paper import (
    FIT_BAND_HZ,
    SWEEP_DURATION_S,
    SWEEP_F1_HZ,
    SWEEP_F2_HZ,
)

#: Duration of the still run that measures the reading's noise (s, after settling).
NOISE_RUN_S = 30.0
#: Window of the paper's RMS-ratio estimate (s).
RMS_WINDOW_S = 1.0


@dataclass(frozen=True)
class SweepConfig:
    """The sweep of Eq 15 and how it is applied.

    ``amplitude_m_s2 = None`` picks :func:`default_amplitude_m_s2` (the largest amplitude that
    keeps the sensors within their range at the strongest resonance, with 20 % margin).
    """

    f1_hz: float = SWEEP_F1_HZ
    f2_hz: float = SWEEP_F2_HZ
    duration_s: float = SWEEP_DURATION_S
    amplitude_m_s2: float | None = None
    axis: str = "ay"
    seed: int = 1
    noise_s: float = NOISE_RUN_S
    #: Log-spaced analysis frequencies along the sweep.
    n_points: int = 400

    def validate(self) -> None:
        """Raise :class:`~vmeter.errors.VmeterError` (one line) if a setting is out of range."""
        if not (self.f1_hz > 0 and self.f2_hz > self.f1_hz and math.isfinite(self.f2_hz)):
            raise VmeterError(f"sweep: need 0 < f1 < f2, got {self.f1_hz:g}, {self.f2_hz:g} Hz")
        check_duration_s(self.duration_s, "sweep: `duration_s`")
        if self.amplitude_m_s2 is not None:
            check_accel_m_s2(self.amplitude_m_s2, "sweep: `amplitude_m_s2`")
        if self.axis not in AXES:
            raise VmeterError(f"sweep: unknown axis {self.axis!r} (use one of {', '.join(AXES)})")
        if not self.noise_s > 0:
            raise VmeterError(f"sweep: noise run of {self.noise_s:g} s: must be > 0")


def default_amplitude_m_s2(model, f1_hz: float, f2_hz: float, axis: str = "ay",
                           margin: float = 0.8) -> float:
    """The largest sweep amplitude (2 significant digits) for which |y_act| + |y_cor| stays
    within the sensor range, using ``margin`` of the headroom left by the drive, at every
    frequency of the sweep (steady state)."""
    d = model.design
    f = np.unique(np.concatenate([np.geomspace(f1_hz, f2_hz, 4000), model.frequencies_hz]))
    f = f[(f >= f1_hz) & (f <= f2_hz)]
    ycor = np.abs(transfer.transmissibility(model, f, axis, demod=False)) * d.actuator.amplitude_m / 2
    head = margin * (d.sensors.range_m - d.actuator.amplitude_m)
    if head <= 0:
        raise VmeterError("sweep: the actuation amplitude leaves no sensor range for a sweep; "
                          "give `amplitude_m_s2`")
    a = head / float(np.max(ycor))
    return float(f"{a:.2g}")


@dataclass
class SweepRun:
    """What the analysis needs from a sweep run and its still (noise) run (output-rate series
    only: the full-rate acceleration was turned into its delayed analytic signal while the
    meter ran)."""

    design: Design
    config: SweepConfig
    amplitude_m_s2: float
    start_s: float
    fs_hz: float
    t_out_s: np.ndarray
    dphi_rad: np.ndarray
    z: np.ndarray  # 2·Y_cor/Y_act, complex
    drive_freq_hz: np.ndarray
    analytic_delayed: np.ndarray  # analytic(a)(t_out − τ) on the sweep axis
    delay_s: float
    rms_moments: WindowMoments
    noise_dphi_rad: np.ndarray
    saturated_samples: int
    recordings: dict = field(default_factory=dict)

    @property
    def sweep(self) -> ExpSweep:
        """The excitation: the exponential sweep of Eq 15 at the meter's full rate."""
        c = self.config
        return ExpSweep(c.f1_hz, c.f2_hz, c.duration_s, self.amplitude_m_s2, self.fs_hz)

    @property
    def fs_out_hz(self) -> float:
        """Output rate of the meter, Hz."""
        return float(self.design.electronics.output_rate_hz)


def run_sweep(design: Design, config: SweepConfig = SweepConfig(), *, model=None,
              record: Path | None = None, noise_record: Path | None = None, command: str = "",
              force: bool = False, progress: bool | None = None) -> SweepRun:
    """Run the sweep (after the settling time) and a still run for the noise floor."""
    config.validate()
    if model is None:
        from vmeter.model.cache import cached_model

        model = cached_model(design)
    amp = config.amplitude_m_s2 or default_amplitude_m_s2(model, config.f1_hz, config.f2_hz, config.axis)
    start = settle_time_s(design)
    fs = float(design.electronics.fs_hz)
    start_n = int(round(start * fs))
    start = start_n / fs
    duration = start + config.duration_s + 1.0
    exc = {"kind": "sweep", "law": "exponential (Eq 15)", "f1_hz": config.f1_hz,
           "f2_hz": config.f2_hz, "duration_s": config.duration_s, "amplitude_m_s2": amp,
           "start_s": start, "axis": config.axis}
    col = AXES.index(config.axis)
    tau = lowpass_delay_s(design)
    dec = int(round(fs / design.electronics.output_rate_hz))
    first = int(round(((dec - 1) / fs - tau) * fs))  # output j at sample (j+1)·D − 1, minus τ
    sampler = AnalyticSampler(fs, min(0.5 * config.f1_hz, 0.24 * fs), first, dec)
    moments = WindowMoments(fs, RMS_WINDOW_S, max(0.0, (dec - 1) / fs - tau))
    parts = {"u": [], "z": []}

    def on_block(b):
        a = b.a0[:, col]
        parts["u"].append(sampler.update(a))
        moments.update(a)
        with np.errstate(divide="ignore", invalid="ignore"):
            parts["z"].append(2.0 * b.y_cor / b.y_act)

    def source(meter):
        return DelayedSource(ExpSweep(config.f1_hz, config.f2_hz, config.duration_s, amp,
                                      meter.fs_hz), start_n, config.axis)

    res, meter = run_experiment(design, duration, source, model=model, seed=config.seed,
                                record=record, excitation=exc, command=command, force=force,
                                progress=progress, on_block=on_block)
    noise_dur = start + config.noise_s
    still, _ = run_experiment(design, noise_dur, lambda meter: None,
                              model=model, seed=config.seed + 1000, record=noise_record,
                              excitation={"kind": "still", "axis": config.axis,
                                          "purpose": "noise floor of the sweep"},
                              command=command, force=force, progress=progress)
    sel = still.t_s >= start
    recs = {k: str(v) for k, v in (("sweep", record), ("noise", noise_record)) if v is not None}
    n_out = res.t_s.size
    u = np.concatenate(parts["u"] + [sampler.finish(n_out)])[:n_out]
    return SweepRun(design=design, config=config, amplitude_m_s2=amp, start_s=start, fs_hz=fs,
                    t_out_s=res.t_s, dphi_rad=res.dphi_rad, z=np.concatenate(parts["z"]),
                    drive_freq_hz=res.drive_freq_hz, analytic_delayed=u, delay_s=tau,
                    rms_moments=moments, noise_dphi_rad=still.dphi_rad[sel],
                    saturated_samples=res.summary.saturated_samples, recordings=recs)


# ---------------------------------------------------------------------------------------------
# analysis: the one Fig 8 estimate (dsp.transmissibility.sweep_estimate) fed with the run


def analyse_sweep(run: SweepRun, model) -> SweepEstimate:
    """Lock-in, H1 and RMS-ratio estimates of |T_Δφ,ay| from a :class:`SweepRun` beside the
    model (Eq 14 with the demodulation), with the noise floor from the still run."""
    import scipy.signal as ss  # (slow to import: table1 and the others do not need it)

    c = run.config
    fs_out = run.fs_out_hz
    locked = run.t_out_s >= run.start_s
    f_drive = float(np.median(run.drive_freq_hz[locked]))
    sw = run.sweep
    theta = 2 * np.pi * np.cumsum(run.drive_freq_hz) / fs_out
    noise = run.noise_dphi_rad - np.mean(run.noise_dphi_rad)
    fn, sn = ss.welch(noise, fs=fs_out, nperseg=min(256, noise.size))

    def f_of_t(t):
        t = np.asarray(t, dtype=float) - run.start_s
        return np.where((t >= 0) & (t <= c.duration_s),
                        sw.instantaneous_frequency(np.clip(t, 0, c.duration_s)), np.nan)

    def t_of_f(f):
        return run.start_s + sw.time_of_frequency(np.asarray(f, dtype=float))

    def model_of_f(f):
        return np.abs(transfer.transmissibility(model, np.asarray(f, float), c.axis, demod=True,
                                                f_drive_hz=f_drive))

    rms = run.rms_moments.ratio(run.dphi_rad, fs_out, float(run.t_out_s[0]) - run.delay_s,
                                f_of_t)
    keep = np.isfinite(rms.freq_hz) & (rms.rms_in > 0)
    rms = type(rms)(*(getattr(rms, k)[keep] for k in ("freq_hz", "magnitude", "t_s", "rms_in",
                                                       "rms_out")))
    return sweep_estimate(
        run.t_out_s, run.dphi_rad, theta, run.analytic_delayed, fs_out_hz=fs_out,
        f_of_t=f_of_t, t_of_f=t_of_f, f1_hz=c.f1_hz, f2_hz=c.f2_hz, t_start_s=run.start_s,
        duration_s=c.duration_s, f_centre_hz=f_drive, delay_s=run.delay_s, z=run.z,
        n_points=c.n_points, model_of_f=model_of_f, noise_psd=(fn, sn), rms=rms,
        meta={"axis": c.axis, "frequency_source": "config", "window_s": RMS_WINDOW_S,
              "amplitude_m_s2": run.amplitude_m_s2})


def sweep_summary(a: SweepEstimate, band=FIT_BAND_HZ) -> dict:
    """The numbers of Fig 8 the report and ``vmeter experiment sweep`` print."""
    f, e = a.error_db(band)
    fh, eh = a.h1_error_db(band)
    peak_hz, prominence = a.peak(36.0, 48.0)
    i = np.argmin(np.abs(a.freq_hz - peak_hz)) if np.isfinite(peak_hz) else None
    return {
        "amplitude_m_s2": a.meta.get("amplitude_m_s2", float("nan")),
        "drive_frequency_hz": a.f_centre_hz,
        "lowpass_delay_s": a.delay_s,
        "fit_band_hz": list(band),
        "sweep_max_abs_error_db": float(np.max(np.abs(e))) if e.size else float("nan"),
        "sweep_rms_error_db": float(np.sqrt(np.mean(e**2))) if e.size else float("nan"),
        "h1_max_abs_error_db": float(np.max(np.abs(eh))) if eh.size else float("nan"),
        "rms_ratio_max_abs_error_db_beyond_1hz": a.max_abs_error_db(band, "rms", 1.0),
        "coriolis_peak_hz": peak_hz,
        "coriolis_peak_prominence": prominence,
        "coriolis_peak_above_floor": bool(i is not None and not a.below_floor[i]),
        "fraction_below_floor": float(np.mean(a.below_floor)),
    }
