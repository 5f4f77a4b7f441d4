"""A recording's casing acceleration read as a floor log: which axes it holds, what its
metadata says about them, and its :class:`~vmeter.assessment.floor_log.LogSpectrum` per axis.

A simulated run records all six axes of a0 (the unexcited ones are true zeros); an imported
file records only the axes it mapped (the others are 0 stand-ins, never used as data).
"""

from __future__ import annotations

from vmeter.assessment.findings import Finding
from vmeter.assessment.floor_log import FloorLogBuilder, LogSpectrum
from vmeter.errors import InputDataError, RecordingError
from vmeter.instrument.block import AXES

__all__ = ["recorded_axes", "log_findings", "read_floor_log"]


def _source(rec) -> dict | None:
    cfg = rec.config if isinstance(rec.config, dict) else {}
    src = cfg.get("source")
    return src if isinstance(src, dict) else None


def recorded_axes(rec) -> tuple[str, ...]:
    """The casing axes the recording holds as data (in :data:`AXES` order)."""
    if not rec.has_stream("accel"):
        return ()
    src = _source(rec) or {}
    mapping = src.get("mapping") if isinstance(src.get("mapping"), dict) else {}
    mapped = tuple(a for a in AXES if a in mapping)
    # ``vmeter import`` maps names (ax … rz, s1, …): the axes it mapped are the data; a
    # source that names no axis (a simulated run, another tool's copy) holds all six
    return mapped if mapped else AXES


def check_axis(rec, axis: str) -> str:
    """``axis`` if the recording holds it; else one line naming the axes it has."""
    have = recorded_axes(rec)
    if axis not in AXES:
        raise InputDataError(f"axis {axis!r}: not one of {', '.join(AXES)}")
    if axis not in have:
        raise InputDataError(
            f"{rec.path}: holds no {axis} acceleration (it has "
            f"{', '.join(have) if have else 'no casing acceleration'})")
    return axis


def log_findings(rec, axis: str) -> list[Finding]:
    """What the recording's metadata says about one axis: resampled times, units overridden."""
    src = _source(rec)
    out: list[Finding] = []
    if src is None:
        return out
    resampled = src.get("resampled")
    if isinstance(resampled, dict) and resampled.get(axis):
        out.append(Finding(
            "time_irregular",
            f"{axis}: the file's sample times were irregular or at another rate; the log was "
            "resampled by linear interpolation, which attenuates it near its Nyquist frequency"))
    overrides = src.get("unit_overrides")
    if isinstance(overrides, dict) and axis in overrides:
        o = overrides[axis]
        out.append(Finding("unit_override", f"{axis}: {o}" if isinstance(o, str) else
                           f"{axis}: the unit given overrides the one the file stores"))
    return out


def read_floor_log(rec, axes, nperseg: int, on_block=None) -> dict[str, LogSpectrum]:
    """Stream the casing acceleration of ``axes`` into one :class:`LogSpectrum` each.

    Parameters
    ----------
    rec : Recording
    axes : sequence of str
        Axes the recording holds (:func:`check_axis`).
    nperseg : int
        Welch segment (:func:`vmeter.assessment.floor_log.segment_samples`).
    on_block : callable, optional
        Called with each ``(t_ns, a0 (n, 6))`` block as it is read (one pass for other uses).
    """
    axes = tuple(axes)
    for a in axes:
        check_axis(rec, a)
    fs = rec.acceleration_rate_hz()
    cols = [AXES.index(a) for a in axes]
    b = FloorLogBuilder(fs, nperseg, axes)
    for t_ns, a0 in rec.iter_acceleration():
        if on_block is not None:
            on_block(t_ns, a0)
        if not (a0.size == 0 or bool(_finite(a0))):
            raise RecordingError(f"{rec.path}: casing acceleration holds NaN or Inf")
        b.update(a0[:, cols])
    if b.n_samples < 2:
        raise RecordingError(f"{rec.path}: fewer than 2 casing acceleration samples")
    return b.finish({a: log_findings(rec, a) for a in axes})


def _finite(a) -> bool:
    import numpy as np

    return np.all(np.isfinite(a))
