"""Vibration compensation under Table 1 experiment 4's disturbance: the time-domain reduction of
the RMS Δφ beside the frequency-domain estimate (:mod:`vmeter.frequency.compensated`).

Four cases: an ideal accelerometer with the exact model; accelerometer noise of
1e-4 m/s²/√Hz; a compensation model with 1 % error in the tube's Young's modulus; both.  Each is
run with the model and the adaptive filter, and once uncompensated.  The runs have the
displacement sensors' noise off, so the RMS Δφ is the vibration's alone (their noise floor,
≈ 0.035 mrad, is 40 dB below experiment 4 and would otherwise cap every reduction near 40 dB).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vmeter.experiments.disturbances import measurement_period_s, table1_disturbances
from vmeter.experiments.experiment_run import DelayedSource
from vmeter.frequency import transfer
from vmeter.frequency.compensated import compensated_sigma_dphi
from vmeter.instrument.compensation import CompensationConfig, accelerometer_of, mismatched_design
from vmeter.instrument.meter import MeterConfig, VirtualMeter, settle_time_s
from vmeter.instrument.simulation import run_meter
from vmeter.model.design import Design

#: The four cases: (name, accelerometer noise m/s²/√Hz, relative Young's modulus error).
CASES = (
    ("ideal accelerometer, exact model", 0.0, 0.0),
    ("accelerometer noise 1e-4 m/s2/rtHz", 1e-4, 0.0),
    ("model with E +1 %", 0.0, 0.01),
    ("noise and E +1 %", 1e-4, 0.01),
)


#: LMS step and leakage of the adaptive filter started from zero weights (it has everything to
#: learn: a larger step than the model-started filter's fine-tuning, and nothing to leak to).
ZERO_START_STEP = 1e-2


@dataclass(frozen=True)
class CaseResult:
    """One case: the RMS Δφ off / model / adaptive (model start) / adaptive (zero start) in the
    time domain, and the frequency-domain estimate of off and model."""

    case: str
    noise_m_s2_rthz: float
    youngs_error_rel: float
    rms_off_rad: float
    rms_model_rad: float
    rms_adaptive_rad: float
    rms_adaptive_zero_rad: float
    estimate_model_rad: float
    estimate_off_rad: float
    window_end_after_lock_s: float

    @staticmethod
    def db(a: float, b: float) -> float:
        """20·log10(a / b): the reduction from RMS a to RMS b, dB."""
        return float(20 * np.log10(a / b)) if b > 0 else float("inf")

    @property
    def model_db(self) -> float:
        """Reduction by the model filter, dB (time domain)."""
        return self.db(self.rms_off_rad, self.rms_model_rad)

    @property
    def adaptive_db(self) -> float:
        """Reduction by the adaptive filter started from the model's weights, dB."""
        return self.db(self.rms_off_rad, self.rms_adaptive_rad)

    @property
    def adaptive_zero_db(self) -> float:
        """Reduction by the adaptive filter started from zero weights, dB."""
        return self.db(self.rms_off_rad, self.rms_adaptive_zero_rad)

    @property
    def estimate_db(self) -> float:
        """Reduction by the model filter, frequency-domain estimate, dB."""
        return self.db(self.estimate_off_rad, self.estimate_model_rad)

    @property
    def estimate_ratio(self) -> float:
        """Frequency-domain estimate of the model filter's residual / time-domain RMS."""
        return self.estimate_model_rad / self.rms_model_rad if self.rms_model_rad > 0 else float("nan")

    def as_dict(self) -> dict:
        """Plain data with the reductions in dB."""
        return dataclasses.asdict(self) | {
            "model_db": self.model_db, "adaptive_db": self.adaptive_db,
            "adaptive_zero_db": self.adaptive_zero_db, "estimate_db": self.estimate_db,
            "estimate_ratio": self.estimate_ratio}


def with_accelerometer_noise(design: Design, noise_m_s2_rthz: float) -> Design:
    """``design`` with its accelerometer's noise density set (m/s²/√Hz)."""
    acc = accelerometer_of(design)
    return dataclasses.replace(design, accelerometer=dataclasses.replace(
        acc, noise_density_m_s2_rthz=float(noise_m_s2_rthz)))


@dataclass
class Exp4Run:
    """One experiment-4 run: Δφ at the output rate and its RMS in the measurement window."""

    t_s: np.ndarray
    dphi_rad: np.ndarray
    rms_rad: float
    window_s: tuple[float, float]
    lock_time_s: float | None
    meter: VirtualMeter


def run_exp4(design: Design, compensation: CompensationConfig | None = None, *, model=None,
             periods: int = 1, seed: int = 4, sensor_noise: bool = False,
             on_block=None) -> Exp4Run:
    """Table 1 experiment 4's multisine on a_y (as :func:`vmeter.experiments.table1.run_one`),
    with the given compensation; RMS of Δφ after the settling time over ``periods`` periods."""
    dist = next(d for d in table1_disturbances() if d.experiment == 4)
    cfg = MeterConfig(seed=seed, sensor_noise=sensor_noise,
                      compensation=compensation or CompensationConfig())
    meter = VirtualMeter(design, cfg, model=model)
    f_drive = transfer.actuation_frequency_hz(meter.model)
    fs = meter.fs_hz
    settle = settle_time_s(design)
    measure = periods * measurement_period_s(fs, f_drive)
    gen = dist.multisine(fs, f_drive, seed=seed)
    res = run_meter(meter, settle + measure + 0.02, casing=DelayedSource(gen, 0, "ay"),
                    progress=False, on_block=on_block)
    sel = (res.t_s > settle) & (res.t_s <= settle + measure + 1e-9)
    return Exp4Run(t_s=res.t_s, dphi_rad=res.dphi_rad, rms_rad=float(np.std(res.dphi_rad[sel])),
                   window_s=(settle, settle + measure), lock_time_s=res.summary.lock_time_s,
                   meter=meter)


def exp4_estimate(model, comp_model, design: Design) -> dict:
    """The frequency-domain estimate (Eq 16 with compensation) for experiment 4's spectrum."""
    dist = next(d for d in table1_disturbances() if d.experiment == 4)
    f, p = dist.psd()
    return compensated_sigma_dphi(model, comp_model, accelerometer_of(design), f, p, "ay")


def unlimited_range(design: Design) -> Design:
    """``design`` with sensors that never reach their range (as Table 1's no-range runs)."""
    return dataclasses.replace(design, sensors=dataclasses.replace(design.sensors, range_m=1.0))


def compensation_table(design: Design, *, model=None, periods: int = 1, cases=CASES,
                       model_of=None, progress=None) -> list[CaseResult]:
    """The cases of :data:`CASES`, each with the model filter and the adaptive one (started
    from the model's weights and from zero), beside the uncompensated run of ``design``."""
    if model_of is None:
        from vmeter.model.modal import build_model as model_of
    model = model if model is not None else model_of(design)
    base = run_exp4(design, None, model=model, periods=periods)
    off = base.rms_rad
    lock = base.lock_time_s if base.lock_time_s is not None else float("nan")
    comp_models = {}
    rows = []
    for name, noise, e_rel in cases:
        d = with_accelerometer_noise(design, noise)
        cd = mismatched_design(d, e_rel) if e_rel else None
        if e_rel not in comp_models:
            comp_models[e_rel] = model if cd is None else model_of(cd)
        cm = comp_models[e_rel]
        rms = {}
        for key, cfg in (("model", CompensationConfig("model", cd)),
                         ("adaptive", CompensationConfig("adaptive", cd)),
                         ("zero", CompensationConfig("adaptive", cd, init="zero",
                                                     step=ZERO_START_STEP, leak_per_s=0.0))):
            rms[key] = run_exp4(d, cfg, model=model, periods=periods).rms_rad
            if progress:
                progress(f"{name}: {key} {rms[key]:.4g} rad")
        est = exp4_estimate(model, cm, d)
        rows.append(CaseResult(case=name, noise_m_s2_rthz=noise, youngs_error_rel=e_rel,
                               rms_off_rad=off, rms_model_rad=rms["model"],
                               rms_adaptive_rad=rms["adaptive"], rms_adaptive_zero_rad=rms["zero"],
                               estimate_model_rad=est["sigma_compensated_rad"],
                               estimate_off_rad=est["sigma_uncompensated_rad"],
                               window_end_after_lock_s=base.window_s[1] - lock))
    return rows
