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

#: Samples per block when the recording's own blocks are not used (fallback reader).
_FALLBACK_BLOCK = 1 << 16


def open_source(rec):
    """``rec`` if it is an open recording, else :func:`vmeter.io.open_recording` of it."""
    if hasattr(rec, "topics"):
        return rec
    from vmeter.io import open_recording

    return open_recording(rec)


# -- the adapter to the streaming reader ------------------------------------------------------
# ``Recording.iter_stream`` / ``Recording.has_stream`` come with the streaming reader (the
# "io" work); until then these fall back to slicing ``Recording.stream`` (which loads the
# stream).  Delete the fallbacks once the reader has them.

def has_stream(rec, name: str) -> bool:
    """Whether the recording holds stream ``name`` (``"accel"``, ``"sensors"``, …)."""
    if hasattr(rec, "has_stream"):
        return bool(rec.has_stream(name))
    return name in {t["stream"] for t in rec.topics().values()}


def iter_stream(rec, name: str, block_samples: int | None = None) -> Iterator[dict]:
    """Blocks of stream ``name`` in time order: dicts of ``t_ns`` and arrays named like the
    attributes of :class:`~vmeter.instrument.block.MeterBlock` (as ``Recording.stream``)."""
    if hasattr(rec, "iter_stream"):
        yield from rec.iter_stream(name, block_samples=block_samples)
        return
    d = rec.stream(name)  # fallback: the whole stream, sliced
    n = d["t_ns"].size
    step = int(block_samples or _FALLBACK_BLOCK)
    for a in range(0, n, step):
        yield {k: (v[a:a + step] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v)
               for k, v in d.items()}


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
                         "in its configuration); give one with --design")


def recorded_design_or(rec, fallback):
    """The recorded design, or ``fallback`` when the recording holds none."""
    try:
        return recorded_design(rec)
    except RecordingError:
        return fallback


def meter_model(design):
    """The reduced model a virtual meter of ``design`` runs (modes above 0.45·fs dropped)."""
    from threadpoolctl import threadpool_limits

    from vmeter.instrument.plant import check_nyquist
    from vmeter.model.modal import build_model

    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_nyquist(build_model(design), design.electronics.fs_hz)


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
