"""Replay: a recording's casing acceleration through a new virtual meter (the recorded design
or another one: "how would design B do on this floor?").

The acceleration streams from the recording into the meter block by block, resampled on the
way by a rational factor when the rates differ (:class:`dsp.resample.StreamingResampler`, the
same filter and alignment as ``scipy.signal.resample_poly`` on the whole record).  The true flow comes from the recording
(``/flow/true``, the configuration, else zero), the run goes through the one run-and-record
path (:func:`vmeter.io.record_run.record_run`), and only output-rate series are kept.  A recording
holding only the casing acceleration (an imported floor log) replays like any other.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from dsp.resample import StreamingResampler
from vmeter.errors import InputDataError, RecordingError
from vmeter.frequency import transfer
from vmeter.offline.loading import (
    has_stream,
    iter_stream,
    meter_model,
    open_source,
    recorded_design,
    recorded_design_or,
    stream_info,
)
from vmeter.offline.recording_analysis import error_stats, recorded_output, sweep_dict, to_json
from vmeter.offline.sweep_analysis import SweepCollector, lowpass_delay_s, sweep_from_config

__all__ = ["ReplayResult", "replay", "resample_accel"]

_STATS = ("rms_error_kg_s", "rms_error_g_h", "dphi_rms_rad", "mean_reading_kg_s")


@dataclass
class ReplayResult:
    """What :func:`replay` did and how the new reading compares with the recorded one."""

    source: str
    written: Path | None
    design: object
    design_name: str
    design_source: str
    fs_source_hz: float
    fs_hz: float
    resampled: bool
    duration_s: float
    settle_s: float
    original: dict
    replay: dict
    difference: dict
    sweep: object | None
    realtime_factor: float
    #: Findings (:class:`~vmeter.assessment.findings.Finding`): a recording whose casing
    #: acceleration ends below the design's error band cannot tell the replayed error.
    warnings: tuple = ()

    def as_dict(self) -> dict:
        """Plain-data form, JSON-ready (what ``vmeter replay --json`` prints)."""
        out = {k: getattr(self, k) for k in (
            "source", "design_name", "design_source", "fs_source_hz", "fs_hz", "resampled",
            "duration_s", "settle_s", "original", "replay", "difference", "realtime_factor")}
        out["warnings"] = [w.as_dict() for w in self.warnings]
        out["written"] = None if self.written is None else str(self.written)
        out["sweep"] = None if self.sweep is None else sweep_dict(self.sweep)
        return to_json(out)


def _drive_config(config: dict):
    from vmeter.instrument.drive_loop import DriveConfig

    raw = (config.get("meter") or {}).get("drive") if isinstance(config.get("meter"),
                                                                  dict) else None
    if not isinstance(raw, dict):
        return DriveConfig()
    names = {f.name for f in dataclasses.fields(DriveConfig)}
    try:
        return DriveConfig(**{k: v for k, v in raw.items() if k in names})
    except TypeError:
        return DriveConfig()


def resample_accel(a0: np.ndarray, fs_from_hz: float, fs_to_hz: float) -> np.ndarray:
    """Resample casing acceleration (n, 6) by a rational factor (scipy.signal.resample_poly)."""
    if abs(fs_from_hz - fs_to_hz) <= 1e-9 * fs_to_hz:
        return a0
    import scipy.signal as ss  # (slow to import: only a replay that resamples pays it)

    ratio = _ratio(fs_from_hz, fs_to_hz)
    return ss.resample_poly(a0, ratio.numerator, ratio.denominator, axis=0)


def _ratio(fs_from_hz: float, fs_to_hz: float) -> Fraction:
    ratio = Fraction(fs_to_hz / fs_from_hz).limit_denominator(10_000)
    if abs(float(ratio) - fs_to_hz / fs_from_hz) > 1e-9 * fs_to_hz / fs_from_hz:
        raise InputDataError(f"cannot resample {fs_from_hz:g} Hz to {fs_to_hz:g} Hz by a "
                             "rational factor with a denominator ≤ 10000")
    return ratio


class _StreamedCasing:
    """A casing source reading the recording's acceleration blocks as the meter asks
    (through ``resampler`` when given)."""

    def __init__(self, rec, resampler=None):
        self._it = iter_stream(rec, "accel")
        self._rs = resampler
        self._buf = np.zeros((0, 6))

    def next(self, n: int) -> np.ndarray:
        parts, have = [self._buf], self._buf.shape[0]
        while have < n:
            try:
                b = np.asarray(next(self._it)["a0"], dtype=float)
                if self._rs is not None:
                    b = self._rs.update(b)
            except StopIteration:
                if self._rs is not None:
                    b = self._rs.finish()
                    self._rs = None
                    parts.append(b)
                    have += b.shape[0]
                    continue
                parts.append(np.zeros((n - have, 6)))
                have = n
                break
            parts.append(b)
            have += b.shape[0]
        buf = np.concatenate(parts) if len(parts) > 1 else self._buf
        self._buf = buf[n:]
        return buf[:n]


class _RecordedFlow:
    """The recorded true flow at replay times (linear interpolation, walked once)."""

    def __init__(self, rec, t0_ns: int):
        self._it = iter_stream(rec, "flow_true")
        self._t0 = int(t0_ns)
        self._t = np.empty(0)
        self._v = np.empty(0)
        self._done = False

    def __call__(self, t_s):
        t = np.asarray(t_s, dtype=float) * 1e9 + self._t0
        while not self._done and (self._t.size == 0 or self._t[-1] < t[-1]):
            try:
                b = next(self._it)
            except StopIteration:
                self._done = True
                break
            self._t = np.concatenate([self._t, b["t_ns"].astype(float)])
            self._v = np.concatenate([self._v, b["flow_true_kg_s"]])
        out = np.interp(t, self._t, self._v)
        keep = max(0, int(np.searchsorted(self._t, t[0], side="right")) - 2)
        self._t, self._v = self._t[keep:], self._v[keep:]
        return out


def _constant_flow(rec):
    """The recorded true flow when it is one value throughout (one pass), else None."""
    first = None
    for b in iter_stream(rec, "flow_true"):
        v = b["flow_true_kg_s"]
        if v.size == 0:
            continue
        if first is None:
            first = float(v[0])
        if np.any(v != first):
            return None
    return first


def replay(source, *, design=None, design_source: str | None = None, realtime: bool = False,
           record=None, force: bool = False, command: str = "", progress: bool | None = None,
           window_s: float = 1.0) -> ReplayResult:
    """Feed a recording's casing acceleration into a new virtual meter.

    Parameters
    ----------
    source : path-like or Recording
    design : Design, optional
        The meter to replay through (default: the recorded design).
    design_source : str, optional
        Where ``design`` came from (for the report and the new recording's configuration).
    realtime : bool
        Pace the replay to the wall clock.
    record : path-like, None or False
        The new recording: a path, None for a new file under recordings/runs/, False for none.
    force : bool
        Overwrite ``record`` if it exists.

    Returns
    -------
    ReplayResult
        With the RMS reading error of the original and of the replay (after settling), the RMS
        of their difference over the common output instants, and for a sweep the Fig 8 analysis
        of the replay.

    Raises
    ------
    RecordingError
        The recording holds no casing acceleration (or no usable design when none is given).
    """
    from vmeter.instrument.meter import MeterConfig, VirtualMeter, kernel_target, settle_time_s
    from vmeter.io.record_run import record_run

    rec = open_source(source)
    info = stream_info(rec, "accel") if has_stream(rec, "accel") else None
    if info is None:
        raise RecordingError(f"{rec.path}: has no casing acceleration (topic /casing/accel): "
                             "nothing to replay")
    if not info["samples"] or not info["rate_hz"]:
        raise RecordingError(f"{rec.path}: no casing acceleration samples")
    fs_src = float(info["rate_hz"])
    n_src = int(info["samples"])
    t0_ns = int(info["t0_ns"])
    rec_design = None
    if design is None:
        design = rec_design = recorded_design(rec)
        design_source = "recorded"
    design_source = design_source or "given"
    cfg = rec.config if isinstance(rec.config, dict) else {}
    run_cfg = cfg.get("run") if isinstance(cfg.get("run"), dict) else {}
    try:
        seed = rec.seed if rec.seed is not None else int(run_cfg.get("seed", 0) or 0)
    except (TypeError, ValueError):
        seed = 0
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise RecordingError(f"{rec.path}: its seed {seed!r} is not an integer >= 0")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # modes above Nyquist: said by the meter's own model
        # the recorded run's vibration compensation (vmeter run --compensate), when the
        # replaying design has the accelerometer it needs
        from vmeter.instrument.compensation import KINDS, CompensationConfig

        comp = run_cfg.get("compensate", "off")
        comp = comp if comp in KINDS and design.accelerometer is not None else "off"
        meter = VirtualMeter(design, MeterConfig(drive=_drive_config(cfg), seed=seed,
                                                 compensation=CompensationConfig(comp)),
                             model=meter_model(design))
    fs = meter.fs_hz
    resampled = abs(fs_src - fs) > 1e-9 * fs
    if resampled:
        ratio = _ratio(fs_src, fs)
        rs = StreamingResampler(ratio.numerator, ratio.denominator, n_channels=6)
        n_in = rs.n_out(n_src)
        casing = _StreamedCasing(rec, rs)
    else:
        n_in = n_src
        casing = _StreamedCasing(rec)
    duration = n_in / fs
    t0_s = t0_ns * 1e-9
    # the recorded true flow, at the replay's sample times (recording time = t0 + t)
    try:
        flow: float | object = float(run_cfg.get("flow_kg_s", 0.0) or 0.0)
    except (TypeError, ValueError):
        flow = 0.0
    if has_stream(rec, "flow_true"):
        const = _constant_flow(rec)
        flow = const if const is not None else _RecordedFlow(rec, t0_ns)
    if not callable(flow) and flow != 0 and meter.model.fe.fluid_mass_per_m <= 0:
        raise InputDataError(f"the recorded flow {flow:g} kg/s needs a fluid in the tube; the "
                             f"design {design.name!r} has {design.fluid.name}")
    try:
        changes = tuple((float(t) - t0_s, str(f)) for t, f in run_cfg.get("fluid_changes", ())
                        if float(t) - t0_s >= 0)
    except (TypeError, ValueError):
        raise RecordingError(f"{rec.path}: configuration run.fluid_changes is not a list of "
                             "(time, fluid) pairs") from None
    # the sweep's inputs, gathered while the meter runs
    delay = lowpass_delay_s(design)
    law0 = sweep_from_config(cfg)
    D = meter.decimation
    coll = SweepCollector(fs, int(round(((D - 1) / fs - delay) * fs)), D, window_s=window_s,
                          f_min_hz=0.5 * law0.f_lo_hz if law0 is not None else 4.0,
                          axes=(law0.axis,) if law0 is not None else ("ax", "ay", "az"),
                          t_start_y_s=(D - 1) / fs - delay)
    collected: dict[str, list] = {k: [] for k in ("t", "d", "r", "ya", "yc", "fd", "ft")}

    def on_block(b):
        collected["t"].append(b.out_t_ns())
        collected["d"].append(b.dphi_rad)
        collected["r"].append(b.flow_reading_kg_s)
        collected["ya"].append(b.y_act)
        collected["yc"].append(b.y_cor)
        collected["fd"].append(b.drive_freq_hz)
        idx = np.minimum((b.out_t_ns() - b.t0_ns) // b.dt_ns, b.n_samples - 1).astype(int)
        collected["ft"].append(b.flow_true_kg_s[idx])
        coll.add_accel(b.a0)

    run = {**run_cfg, "duration_s": duration, "seed": seed, "realtime": realtime,
           "compensate": comp}
    extra = {"replay": {"source": str(rec.path), "source_complete": rec.complete,
                        "source_fs_hz": fs_src, "fs_hz": fs, "resampled": resampled,
                        "design": design_source, "source_t0_s": t0_s}}
    result, written = record_run(
        meter, duration, run=run, record=record, kind="replay", command=command, force=force,
        base=cfg, extra=extra, refuse=rec.path, flow_kg_s=flow, casing=casing,
        realtime=realtime, progress=progress, on_block=on_block, fluid_changes=changes)
    cat = {k: (np.concatenate(v) if v else np.empty(0)) for k, v in collected.items()}
    t_out = cat["t"] * 1e-9
    S_new = meter.sensitivity_rad_s_kg
    settle = max(settle_time_s(design), settle_time_s(rec_design) if rec_design else 0.0)
    rep = _stats(t_out, cat["d"], cat["r"], cat["ft"], S_new, settle)
    # the original reading, on the recording's own time axis shifted to start at 0
    orig, diff = {}, {}
    if has_stream(rec, "reading"):
        od = rec_design or recorded_design_or(rec, design)
        S_old = float((cfg.get("meter") or {}).get("sensitivity_rad_s_kg")
                      or transfer.sensitivity(meter_model(od)))
        o = recorded_output(rec, od, S_old)
        t_o = o.t_s - t0_s
        orig = _stats(t_o, o.dphi_rad, o.reading_kg_s, o.flow_true_kg_s, S_old, settle)
        diff = _difference(t_o, o.reading_kg_s, o.dphi_rad, t_out, cat["r"], cat["d"], settle)
        # bit-identity is expected only from the same numba on the same kind of CPU
        diff["recorded_kernel_target"] = rec.kernel_target
        diff["kernel_target"] = kernel_target()
    sweep = None
    law, src = coll.law(sweep_from_config(cfg))
    if law is not None and t_out.size >= 16:
        fo = fs / D
        fd = cat["fd"]
        sel = t_out >= settle
        f_drive = float(np.median(fd[sel])) if np.any(sel) else meter.f_drive0_hz
        with np.errstate(divide="ignore", invalid="ignore"):
            z = 2 * cat["yc"] / cat["ya"] - 1j * S_new * cat["ft"]
        axis = law.axis
        model = meter.model

        def model_of_f(f):
            return np.abs(transfer.transmissibility(model, np.asarray(f, float), axis, True,
                                                    f_drive_hz=f_drive))

        sweep = coll.estimate(law, src, t_out_s=t_out, y=cat["d"] - S_new * cat["ft"],
                              theta=2 * np.pi * np.cumsum(fd) / fo, n_out=t_out.size,
                              fs_out_hz=fo, f_centre_hz=f_drive, delay_s=delay, t0_s=t0_s, z=z,
                              model_of_f=model_of_f, settle_s=settle)
    found = _bandwidth_findings(rec, meter.model, fs_src)
    if found:  # the replayed error misses the band the recording cannot hold
        rep = {k: None for k in rep}
    return ReplayResult(
        source=str(rec.path), written=written, design=design, design_name=design.name,
        design_source=design_source, fs_source_hz=fs_src, fs_hz=fs, resampled=resampled,
        duration_s=duration, settle_s=settle, original=orig, replay=rep, difference=diff,
        sweep=sweep, realtime_factor=result.summary.realtime_factor, warnings=tuple(found))


def _bandwidth_findings(rec, model, fs_src_hz: float) -> list:
    """A ``bandwidth`` finding per recorded axis whose Nyquist frequency lies below the
    design's error band (:func:`vmeter.assessment.error_band.error_band`)."""
    from vmeter.assessment.error_band import error_band
    from vmeter.assessment.findings import Finding
    from vmeter.io.casing_log import recorded_axes

    out = []
    for ax in recorded_axes(rec):
        band = error_band(model, ax)
        if 0.5 * fs_src_hz < band.f_hi_hz:
            out.append(Finding(
                "bandwidth",
                f"{ax}: the recording holds nothing above its Nyquist frequency "
                f"{0.5 * fs_src_hz:.4g} Hz, but the error of {model.design.name} comes from "
                f"{band.text()}: the replayed reading lacks "
                f"{max(band.f_lo_hz, 0.5 * fs_src_hz):.4g}–{band.f_hi_hz:.4g} Hz",
                ("replay_error",)))
    return out


def _stats(t_s, dphi, reading, flow, S, settle) -> dict:
    er, _ = error_stats(t_s, dphi, reading, flow, S, settle)
    return {k: er[k] for k in _STATS}


def _difference(t_o, r_o, d_o, t_r, r_r, d_r, settle) -> dict:
    """Replay minus original over the common output instants after ``settle`` (the original
    linearly interpolated to the replay's instants when the output clocks differ)."""
    ns_o = np.round(t_o * 1e9).astype(np.int64)
    ns_r = np.round(t_r * 1e9).astype(np.int64)
    common = np.intersect1d(ns_o, ns_r)
    common = common[common >= settle * 1e9]
    if common.size:
        io, ir = np.searchsorted(ns_o, common), np.searchsorted(ns_r, common)
        dr, dd = r_r[ir] - r_o[io], d_r[ir] - d_o[io]
        out = {"interpolated": False, "identical": bool(np.array_equal(r_r[ir], r_o[io]))}
        d_sel = d_o[io]
    else:
        sel = (t_r >= settle) & (t_r >= t_o[0]) & (t_r <= t_o[-1]) if t_o.size else t_r < 0
        if not np.any(sel):
            return {"samples": 0}
        dr = r_r[sel] - np.interp(t_r[sel], t_o, r_o)
        dd = d_r[sel] - np.interp(t_r[sel], t_o, d_o)
        out = {"interpolated": True, "identical": False}
        d_sel = d_r[sel]
    rms, dphi_rms, d_std = np.sqrt(np.mean(dr**2)), np.sqrt(np.mean(dd**2)), np.std(d_sel)
    out.update(samples=int(dr.size), rms_kg_s=float(rms), rms_g_h=float(rms * 3.6e6),
               dphi_rms_rad=float(dphi_rms),
               # the difference against the recorded Δφ's own variation (its std)
               dphi_relative=float(dphi_rms / d_std) if d_std > 0 else float("nan"),
               max_abs_kg_s=float(np.max(np.abs(dr))))
    return out
