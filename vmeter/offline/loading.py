"""Reading what offline analysis needs from a recording, block by block.

The one place the offline analysis touches a :class:`~vmeter.io.Recording`: which streams it
holds (:func:`has_stream`), their blocks in time order (:func:`iter_stream`), the design it was
made with (:func:`recorded_design`) and the model a meter of that design runs
(:func:`meter_model`).  Nothing here holds a whole stream in memory.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import numpy as np

from vmeter.errors import RecordingError

__all__ = ["open_source", "has_stream", "iter_stream", "stream_info", "recorded_design",
           "recorded_design_or", "meter_model", "FlowAtInstants"]

def open_source(rec):
    """``rec`` if it is an open recording, else :func:`vmeter.io.open_recording` of it."""
    if hasattr(rec, "topics"):
        return rec
    from vmeter.io import open_recording

    return open_recording(rec)


# -- thin access to the streaming reader -------------------------------------------------------

def has_stream(rec, name: str) -> bool:
    """Whether the recording holds stream ``name`` (``"accel"``, ``"sensors"``, …)."""
    return bool(rec.has_stream(name))


def iter_stream(rec, name: str, block_samples: int | None = None) -> Iterator[dict]:
    """Blocks of stream ``name`` in time order (:meth:`vmeter.io.Recording.iter_stream`)."""
    return rec.iter_stream(name, block_samples=block_samples)


def stream_info(rec, name: str) -> dict | None:
    """``Recording.topics()`` entry of a stream (samples, rate_hz, t0_ns, …), or None."""
    for t in rec.topics().values():
        if t["stream"] == name:
            return t
    return None


# -- design and model --------------------------------------------------------------------------

def recorded_design(rec):
    """The design a recording was made with: its ``design.toml`` attachment, else the design in
    its configuration.  Raises RecordingError when it has neither."""
    from vmeter.errors import DesignError
    from vmeter.model.design import dumps_toml, loads_design

    cfg = rec.config if isinstance(rec.config, dict) else {}
    try:
        if rec.design_toml:
            return loads_design(rec.design_toml, source=f"{rec.path} (design.toml attachment)")
        if isinstance(cfg.get("design"), dict):
            return loads_design(dumps_toml(cfg["design"]), source=f"{rec.path} (config design)")
    except DesignError as exc:
        raise RecordingError(str(exc)) from None
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{rec.path}: the recorded design does not load ({exc})") from None
    raise RecordingError(f"{rec.path}: holds no design (no design.toml attachment, no design "
                         "in its configuration); give one with `design`")


def recorded_design_or(rec, fallback):
    """The recorded design, or ``fallback`` when the recording holds none."""
    try:
        return recorded_design(rec)
    except RecordingError:
        return fallback


def design_for(rec, design, notes: list[str]):
    """``design`` when given, else the recording's, else the default design with a note
    appended to ``notes`` (the figures are then for a design the recording did not run)."""
    if design is not None:
        return design
    design = recorded_design_or(rec, None)
    if design is None:
        from vmeter.model.design import default_design

        design = default_design()
        notes.append("the recording holds no design: its figures are for the default design "
                     "(give `design`)")
    return design


def meter_model(design):
    """The reduced model a virtual meter of ``design`` runs (modes above 0.45·fs dropped):
    from the model cache when it holds the design (what a run of the meter uses; the same
    arrays as a fresh build), else built (and cached)."""
    from threadpoolctl import threadpool_limits

    from vmeter.instrument.plant import check_nyquist
    from vmeter.model.cache import cached_model

    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_nyquist(cached_model(design), design.electronics.fs_hz)


class FlowAtInstants:
    """The last true-flow sample at or before each of a sorted array of instants, walking the
    ``flow_true`` stream once (a step-wise held value, as the meter saw it)."""

    def __init__(self, rec):
        self._it = iter_stream(rec, "flow_true")
        self._t = np.empty(0, np.int64)
        self._v = np.empty(0)
        self._done = False

    def at(self, t_ns: np.ndarray) -> np.ndarray:
        """Values at ``t_ns`` (increasing, and after every earlier call's instants); before
        the first sample, the first value; NaN when the stream is empty."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        n = t_ns.size
        out = np.empty(n)
        j = 0
        while j < n:
            if self._t.size and (self._done or self._t[-1] >= t_ns[j]):
                hi = n if self._done else int(np.searchsorted(t_ns, self._t[-1], side="right"))
                i = np.clip(np.searchsorted(self._t, t_ns[j:hi], side="right") - 1, 0,
                            self._t.size - 1)
                out[j:hi] = self._v[i]
                j = hi
                continue
            try:
                b = next(self._it)
            except StopIteration:
                self._done = True
                if not self._t.size:
                    out[j:] = np.nan
                    break
                continue
            # the previous block's last sample holds until this block's first
            self._t = np.concatenate([self._t[-1:], np.asarray(b["t_ns"], np.int64)])
            self._v = np.concatenate([self._v[-1:], np.asarray(b["flow_true_kg_s"], float)])
        return out
