"""Show a recording (vmeter ``.mcap`` or Rerun ``.rrd``) with the vmeter blueprint."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from vmeter.errors import RecordingError
from vmeter.view.sink import ViewSink


def show_recording(path: str | Path, sink: ViewSink, model_view=None) -> int:
    """Log a recording into ``sink``, every sample at its own time.

    ``.mcap``: the vmeter recording reader rebuilds the blocks; ``model_view`` says what to show
    of the recording's model.  ``.rrd``: its chunks are forwarded as they are (the sink adds the
    vmeter blueprint).  The view computes nothing: the model and its spectra come from
    ``model_view``.

    Parameters
    ----------
    path : str or Path
        A ``.mcap`` or ``.rrd`` file.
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
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if not p.is_file():
        raise RecordingError(f"{p}: not a regular file")
    if p.suffix == ".rrd":
        return _show_rrd(p, sink)
    if p.suffix == ".mcap":
        return _show_mcap(p, sink, model_view)
    raise RecordingError(f"{p}: expected a .mcap or .rrd file")


def _show_rrd(p: Path, sink: ViewSink) -> int:
    from rerun.chunk import RrdReader

    try:
        chunks = list(RrdReader(p).stream())
    except Exception as exc:  # the reader's errors are plain ValueError/OSError/IOError
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordingError(f"{p}: not a readable .rrd file ({msg})") from None
    if not chunks:
        raise RecordingError(f"{p}: no recording data in the file")
    sink.send_chunks(chunks)
    return len(chunks)


def _warn(msg: str) -> None:
    print(f"vmeter view: warning: {msg}", file=sys.stderr)


def _show_mcap(p: Path, sink: ViewSink, model_view=None) -> int:
    from vmeter.io import RecoveredRecordingWarning, open_recording

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecoveredRecordingWarning)
        rec = open_recording(p)
    for w in caught:
        _warn(str(w.message))
    geometry, curves = None, {}
    if model_view is not None:
        geometry, curves, notes = model_view(rec)
        for note in notes:
            _warn(note)
    run = rec.config.get("run", {}) if isinstance(rec.config, dict) else {}
    comp = isinstance(run, dict) and run.get("compensate", "off") not in ("off", None)
    sink.log_model(geometry, **curves, compensation=comp)  # the residual panel when recorded
    n = 0
    for block in rec.blocks():
        sink.log_block(block)
        n += 1
    return n
