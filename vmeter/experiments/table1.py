"""Table 1 on the virtual meter: the five multisine disturbances, the time-domain RMS of Δφ
against the Eq 16 estimate (§3.3).

Each experiment shakes a fresh meter along a_y (:mod:`vmeter.experiments.disturbances`), lets
the drive lock and the low-pass settle, and takes the RMS of Δφ over a whole number of the
multisine's measurement periods (≈ 20 s each), where the tone sum is exact.  The same run with
the sensor range removed tells how much of the difference is the range (experiment 5).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from vmeter.errors import VmeterError
from vmeter.experiments.disturbances import (
    Disturbance,
    measurement_period_s,
    prepare_multisines,
    table1_disturbances,
)
from vmeter.experiments.experiment_run import DelayedSource, run_experiment
from vmeter.frequency import transfer
from vmeter.instrument.meter import settle_time_s
from vmeter.model.design import Design
from vmeter.paper import TABLE1

#: Default and --full number of measurement periods per experiment.
DEFAULT_PERIODS = 1
FULL_PERIODS = 6


@dataclass(frozen=True)
class Table1Result:
    """One experiment: our measured RMS and Eq 16 beside the paper's."""

    experiment: int
    disturbance_rms_m_s2: float
    measured_rms_rad: float
    model_rad: float
    paper_measured_rad: float
    paper_model_rad: float
    #: The same run with unlimited sensor range (isolates the range effect).
    measured_no_range_rad: float
    #: Fraction of the full-rate samples in the measurement window with a sensor at its range.
    saturated_fraction: float
    #: Fraction of the RMS in the flat 10–500 Hz band (the rest: the 25 Hz platform peak).
    band_fraction: float
    shape: str
    measure_s: float
    recording: str | None = None
    #: 95 % interval of the measured RMS (its degrees of freedom 2·B_eff·T from the PSD of Δφ;
    #: a multisine over whole periods scatters less than noise, so this errs wide).
    measured_ci95_rad: tuple[float, float] | None = None

    @property
    def agree(self) -> bool | None:
        """Whether Eq 16 lies within the measured RMS's 95 % interval (Eq 16 of the
        multisine's known spectrum is exact: it has no interval of its own)."""
        if self.measured_ci95_rad is None or not np.all(np.isfinite(self.measured_ci95_rad)):
            return None
        lo, hi = self.measured_ci95_rad
        return bool(lo <= self.model_rad <= hi)

    @property
    def ratio(self) -> float:
        """measured / Eq 16."""
        return self.measured_rms_rad / self.model_rad

    def as_dict(self) -> dict:
        """Plain-data form (for JSON and CSV)."""
        return dataclasses.asdict(self)


def _window_rms(t_s: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float:
    sel = (t_s > t0) & (t_s <= t1 + 1e-9)
    v = x[sel]
    return float(np.std(v)) if v.size else float("nan")


def _window_rms_ci95(t_s: np.ndarray, x: np.ndarray, t0: float, t1: float):
    """The 95 % interval of :func:`_window_rms` (:mod:`vmeter.assessment.intervals`)."""
    from dsp.spectra import welch_psd
    from vmeter.assessment.intervals import mean_square_dof, rms_interval

    sel = (t_s > t0) & (t_s <= t1 + 1e-9)
    v = x[sel]
    if v.size < 16:
        return None
    fo = float(1.0 / np.median(np.diff(t_s[sel])))
    nper = min(v.size, int(8 * fo))
    f, p = welch_psd(v - v.mean(), fo, nperseg=nper)
    k = max(1, 1 + (v.size - nper) // (nper - nper // 2))
    return rms_interval(float(np.std(v)), mean_square_dof(f, p, v.size / fo, k))


def run_one(design: Design, dist: Disturbance, *, model=None, periods: int = DEFAULT_PERIODS,
            seed: int | None = None, record: Path | None = None, command: str = "",
            force: bool = False, progress: bool | None = None,
            no_range: bool = True, measure_s: float | None = None) -> Table1Result:
    """Run one Table 1 experiment on a fresh meter of ``design``.

    Parameters
    ----------
    periods : int
        Measurement periods (≈ 20 s each) after the settling time.
    measure_s : float, optional
        Measure this long instead (s; shorter than a period, the tones' sum is no longer exact
        and the RMS scatters with the random tone phases).
    record : Path, optional
        Full-rate MCAP of the run.
    no_range : bool
        Also run it (unrecorded) with the sensor range removed.
    """
    if periods < 1:
        raise VmeterError(f"periods must be >= 1, got {periods}")
    seed = dist.experiment if seed is None else int(seed)
    settle = settle_time_s(design)
    model = model if model is not None else _model(design)
    f_drive = transfer.actuation_frequency_hz(model)
    fs = float(design.electronics.fs_hz)
    period = measurement_period_s(fs, f_drive)
    measure = periods * period if measure_s is None else float(measure_s)
    if not measure > 0:
        raise VmeterError(f"measure_s must be > 0 s, got {measure:g}")
    duration = settle + measure + 0.02
    f, p = dist.psd()
    excitation = {"kind": "multisine", "table1_experiment": dist.experiment, "axis": "ay",
                  "f_lo_hz": dist.f_lo_hz, "f_hi_hz": dist.f_hi_hz, "rms_m_s2": dist.rms_m_s2,
                  "band_fraction": dist.band_fraction, "peak_hz": dist.peak_hz,
                  "peak_width_rel": dist.peak_width_rel, "shape": dist.shape,
                  "tone_spacing_hz": 2.0 / period, "seed": seed, "measure_from_s": settle,
                  "measure_s": measure}

    gen = dist.multisine(fs, f_drive, seed=seed)  # built once (its crest-factor search costs)

    def source(meter):
        gen.reset()
        return DelayedSource(gen, 0, "ay")

    def counter(r_m: float, t_from_ns: int) -> tuple[list, Callable]:
        acc = [0, 0]

        def on_block(b):
            sel = b.t_ns() > t_from_ns
            if np.any(sel):
                s1, s2 = b.s1_m[sel], b.s2_m[sel]
                acc[0] += int(np.count_nonzero((np.abs(s1) >= r_m) | (np.abs(s2) >= r_m)))
                acc[1] += int(np.count_nonzero(sel))
        return acc, on_block

    acc, on_block = counter(design.sensors.range_m, int(settle * 1e9))
    res, _ = run_experiment(design, duration, source, model=model, seed=seed, record=record,
                            excitation=excitation, command=command, force=force,
                            progress=progress, on_block=on_block)
    measured = _window_rms(res.t_s, res.dphi_rad, settle, settle + measure)
    measured_ci = _window_rms_ci95(res.t_s, res.dphi_rad, settle, settle + measure)
    free = float("nan")
    if no_range:
        big = dataclasses.replace(design, sensors=dataclasses.replace(design.sensors, range_m=1.0))
        res2, _ = run_experiment(big, duration, source, model=model, seed=seed, progress=False)
        free = _window_rms(res2.t_s, res2.dphi_rad, settle, settle + measure)
    paper = next(r for r in TABLE1 if r.experiment == dist.experiment)
    return Table1Result(
        experiment=dist.experiment, disturbance_rms_m_s2=float(np.sqrt(np.trapezoid(p, f))),
        measured_rms_rad=measured, model_rad=transfer.sigma_dphi(model, f, p),
        paper_measured_rad=paper.measured_rad, paper_model_rad=paper.model_rad,
        measured_no_range_rad=free, saturated_fraction=acc[0] / max(acc[1], 1),
        band_fraction=dist.band_fraction, shape=dist.shape, measure_s=measure,
        recording=None if record is None else str(record), measured_ci95_rad=measured_ci,
    )


def still_rms(design: Design, measure_s: float, *, model=None, seed: int = 0) -> float:
    """The RMS of Δφ over the window :func:`run_one` measures (``measure_s`` after the settling
    time) of a meter whose casing is still: the sensor-noise floor of the reading, rad.

    With the ``seed`` of a :func:`run_one` run (its experiment number by default) the sensors
    draw the same noise samples, so ``sqrt(measured² − still²)`` is that run's RMS without its
    sensor noise, up to the cross term between the two (which averages out over the window).
    """
    settle = settle_time_s(design)
    model = model if model is not None else _model(design)
    res, _ = run_experiment(design, settle + float(measure_s) + 0.02,
                            lambda meter: DelayedSource(None, 2**62, "ay"), model=model,
                            seed=int(seed), progress=False)
    return _window_rms(res.t_s, res.dphi_rad, settle, settle + float(measure_s))


def run_table1(design: Design, *, model=None, periods: int = DEFAULT_PERIODS,
               record_dir: Path | None = None, command: str = "", force: bool = False,
               progress: bool | None = None, experiments=(1, 2, 3, 4, 5)) -> list[Table1Result]:
    """All (or some) Table 1 experiments; recordings ``table1-expN.mcap`` in ``record_dir``."""
    model = model if model is not None else _model(design)
    chosen = [d for d in table1_disturbances() if d.experiment in experiments]
    # the multisines' phases, made on all cores before the runs (run_one finds them made)
    prepare_multisines(chosen, float(design.electronics.fs_hz),
                       transfer.actuation_frequency_hz(model))
    rows = []
    for dist in chosen:
        rec = None if record_dir is None else Path(record_dir) / table1_recording_name(dist.experiment)
        rows.append(run_one(design, dist, model=model, periods=periods, record=rec,
                            command=command, force=force, progress=progress))
    return rows


def table1_recording_name(experiment: int) -> str:
    """File name of experiment ``experiment``'s recording."""
    return f"table1-exp{experiment}.mcap"


def _model(design: Design):
    from vmeter.model.cache import cached_model

    return cached_model(design)  # (bit for bit a fresh build)
