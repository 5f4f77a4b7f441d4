"""Show a recording (vmeter ``.mcap`` or Rerun ``.rrd``) with the vmeter blueprint."""

from __future__ import annotations

import itertools
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vmeter.errors import RecordingError
from vmeter.view.sink import ViewSink


@dataclass(frozen=True)
class ViewSource:
    """A recording opened for showing (:func:`open_for_view`): its path and what was read of
    it, the Rerun chunks of a ``.rrd`` or the :class:`~vmeter.io.Recording` of a ``.mcap``."""

    path: Path
    chunks: list | None = None
    recording: object = None


def open_for_view(path: str | Path) -> ViewSource:
    """Open a ``.mcap`` or ``.rrd`` file to be shown, before any viewer starts.

    Raises
    ------
    RecordingError
        When the file is missing, not a regular file, of another kind, or unreadable (one
        line naming it).
    """
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if not p.is_file():
        raise RecordingError(f"{p}: not a regular file")
    if p.suffix == ".rrd":
        return ViewSource(p, chunks=_read_rrd(p))
    if p.suffix == ".mcap":
        return ViewSource(p, recording=_open_mcap(p))
    raise RecordingError(f"{p}: expected a .mcap or .rrd file")


def show_recording(path, sink: ViewSink, model_view=None) -> int:
    """Log a recording into ``sink``, every sample at its own time.

    ``.mcap``: the vmeter recording reader rebuilds the blocks; ``model_view`` says what to show
    of the recording's model.  ``.rrd``: its chunks are forwarded as they are (the sink adds the
    vmeter blueprint).  The view computes nothing: the model and its spectra come from
    ``model_view``.

    Parameters
    ----------
    path : str, Path or ViewSource
        A ``.mcap`` or ``.rrd`` file, or one opened already by :func:`open_for_view` (so that a
        bad file is refused before a viewer starts).
    sink : ViewSink
        Where to log.
    model_view : callable, optional
        ``model_view(recording) -> (geometry, curves, notes)``: the tube geometry (or None),
        the keywords of :meth:`ViewSink.log_model` and warnings to print
        (:func:`vmeter.app.recording_model_view`).

    Returns
    -------
    int
        Number of blocks (``.mcap``) or chunks (``.rrd``) forwarded.
    """
    src = path if isinstance(path, ViewSource) else open_for_view(path)
    if src.chunks is not None:
        sink.send_chunks(src.chunks)
        return len(src.chunks)
    return _show_mcap(src.recording, sink, model_view)


def _read_rrd(p: Path) -> list:
    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            chunks = list(RrdReader(p).stream())
    except Exception as exc:  # the reader's errors are plain ValueError/OSError/IOError
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordingError(f"{p}: not a readable .rrd file ({msg})") from None
    if not chunks:
        raise RecordingError(f"{p}: no recording data in the file")
    for w in caught:  # the reader's warnings, in vmeter's words on one line each
        msg = str(w.message)
        if "no footer" in msg:  # a file whose writer stopped early: read to its last message
            _warn(f"{p}: the file has no footer (truncated?); showing it up to its last "
                  "complete message")
        else:
            _warn(f"{p}: {msg.splitlines()[0] if msg else w.category.__name__}")
    return chunks


def _warn(msg: str) -> None:
    print(f"vmeter view: warning: {msg}", file=sys.stderr)


def _open_mcap(p: Path):
    from vmeter.io import RecoveredRecordingWarning, open_recording

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecoveredRecordingWarning)
        rec = open_recording(p)
    for w in caught:
        _warn(str(w.message))
    return rec


def _show_mcap(rec, sink: ViewSink, model_view=None) -> int:
    geometry, curves = None, {}
    if model_view is not None:
        geometry, curves, notes = model_view(rec)
        for note in notes:
            _warn(note)
    run = rec.config.get("run", {}) if isinstance(rec.config, dict) else {}
    comp = isinstance(run, dict) and run.get("compensate", "off") not in ("off", None)
    sink.log_model(geometry, **curves, compensation=comp)  # the residual panel when recorded
    n = 0
    listed = {t["stream"] for t in rec.topics().values()}
    # streams with samples (a writer may list a topic it never wrote to)
    present = {t["stream"] for t in rec.topics().values() if t["samples"]}
    whole = listed >= _SAMPLED and present >= {"sensors", "drive", "accel", "flow_true"}
    blocks = rec.blocks() if whole else _partial_blocks(rec, present)
    for block in blocks:
        sink.log_block(block)
        n += 1
    return n


_SAMPLED = {"sensors", "drive", "drive_status", "accel", "demod", "reading", "flow_true",
            "modal"}


def _partial_blocks(rec, present: set):
    """Blocks of 1 s from a recording that holds only some streams (an imported log): what it
    lacks is NaN (nothing is drawn), the output-rate part only when it has a reading."""
    from vmeter.instrument.block import MeterBlock

    full = [s for s in ("sensors", "accel", "drive", "flow_true", "reading") if s in present]
    if not full:
        return
    first = next(rec.iter_stream(full[0], block_samples=2), None)
    if first is None or first["t_ns"].size == 0:
        return
    t01 = first["t_ns"]
    dt = int(t01[1] - t01[0]) if t01.size > 1 else 1
    step = max(1, round(1e9 / dt))
    iters = {s: rec.iter_stream(s, block_samples=step) for s in full}
    for seq in itertools.count():
        data = {}
        for s, it in list(iters.items()):
            d = next(it, None)
            if d is None:
                del iters[s]
            else:
                data[s] = d
        if full[0] not in data:
            return
        t = data[full[0]]["t_ns"]
        for s in list(data):
            if s != full[0] and not np.array_equal(data[s]["t_ns"], t):
                _warn(f"{s} is not on the time grid of {full[0]}: not shown")
                del data[s]
                iters.pop(s, None)
        n = t.size
        nan = np.full(n, np.nan)

        def get(s, f, shape=None, n=n, data=data):
            return data[s][f] if s in data else np.full(shape or n, np.nan)

        m = n if "reading" in data else 0
        yield MeterBlock(
            seq=seq, t0_ns=int(t[0]), dt_ns=dt, s1_m=get("sensors", "s1_m"),
            s2_m=get("sensors", "s2_m"), m_act_nm=get("drive", "m_act_nm"),
            a0=get("accel", "a0", (n, 6)), flow_true_kg_s=get("flow_true", "flow_true_kg_s"),
            out_t0_ns=int(t[0]), out_dt_ns=dt, drive_freq_hz=nan[:m], drive_gain_nm=nan[:m],
            locked=np.zeros(m, bool), y_act=nan[:m].astype(complex), y_cor=nan[:m].astype(complex),
            dphi_rad=get("reading", "dphi_rad")[:m],
            flow_reading_kg_s=get("reading", "flow_reading_kg_s")[:m],
            z_modal=np.empty((m, 0)), events=())
