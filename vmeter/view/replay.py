"""Show a recording (vmeter ``.mcap`` or Rerun ``.rrd``) with the vmeter blueprint."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

from vmeter.errors import RecordingError
from vmeter.instrument.block import AXES
from vmeter.view.geometry import TubeGeometry
from vmeter.view.sink import ViewSink


def model_from_design_toml(toml: str | None):
    """Rebuild the reduced model from a recording's design file (None without one)."""
    if not toml:
        return None
    from vmeter.model import build_model
    from vmeter.model.design import loads_design

    return build_model(loads_design(toml, source="<recording design.toml>"))


def geometry_from_design_toml(toml: str | None) -> TubeGeometry | None:
    """Rebuild the tube geometry from a recording's design file (None if it cannot be)."""
    model = model_from_design_toml(toml)
    return None if model is None else model.geometry()


def recorded_psd(rec, axis: str):
    """Welch PSD (about 1 Hz resolution) of a recording's casing acceleration along ``axis``.

    Returns
    -------
    (f_hz, psd) or None
        None when the recording has no casing acceleration or it is zero on that axis.
    """
    from dsp.spectra import welch_psd

    try:
        _, a0, fs_hz = rec.acceleration()
    except RecordingError:
        return None
    x = np.asarray(a0, dtype=float)[:, AXES.index(axis)]
    if x.size < 2 or not np.any(x):
        return None
    return welch_psd(x, fs_hz)


def show_recording(path: str | Path, sink: ViewSink, model_curves=None) -> int:
    """Log a recording into ``sink``, every sample at its own time.

    ``.mcap``: the vmeter recording reader rebuilds the blocks, the design file the model (the
    tube and, with ``model_curves``, the spectra).  ``.rrd``: its chunks are forwarded as they
    are (the sink adds the vmeter blueprint).

    Parameters
    ----------
    model_curves : callable, optional
        ``model_curves(model, psd, axis) -> dict`` of :meth:`ViewSink.log_model` keywords
        (:func:`vmeter.app.model_curves`); given the recording's Welch PSD of the casing
        acceleration along the run's axis (None if there is none).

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
        return _show_mcap(p, sink, model_curves)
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


def _first_line(exc: Exception) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _show_mcap(p: Path, sink: ViewSink, model_curves=None) -> int:
    from vmeter.io.recording import RecoveredRecordingWarning, open_recording

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecoveredRecordingWarning)
        rec = open_recording(p)
    for w in caught:
        _warn(str(w.message))
    model = geometry = None
    try:
        model = model_from_design_toml(rec.design_toml)
        geometry = None if model is None else model.geometry()
    except Exception as exc:  # a view without the tube is still a view
        _warn(f"no tube view or model spectra, the recording's design does not build "
              f"({_first_line(exc)})")
    curves = {}
    if model is not None and model_curves is not None:
        run = rec.config.get("run", {}) if isinstance(rec.config, dict) else {}
        axis = run.get("axis") if run.get("axis") in AXES else "ay"
        try:
            curves = model_curves(model, recorded_psd(rec, axis), axis)
        except Exception as exc:  # the time series are still worth showing
            _warn(f"no model spectra ({_first_line(exc)})")
    sink.log_model(geometry, **curves)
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
    data = {s: rec.stream(s) for s in full}
    t = data[full[0]]["t_ns"]
    for s in full[1:]:
        if not np.array_equal(data[s]["t_ns"], t):
            _warn(f"{s} is not on the time grid of {full[0]}: not shown")
            del data[s]
    if t.size == 0:
        return
    dt = int(t[1] - t[0]) if t.size > 1 else 1
    step = max(1, round(1e9 / dt))
    for seq, k in enumerate(range(0, t.size, step)):
        sl = slice(k, k + step)
        n = t[sl].size
        nan = np.full(n, np.nan)

        def get(s, f, shape=None, sl=sl, n=n):
            return data[s][f][sl] if s in data else np.full(shape or n, np.nan)

        m = n if "reading" in data else 0
        yield MeterBlock(
            seq=seq, t0_ns=int(t[k]), dt_ns=dt, s1_m=get("sensors", "s1_m"),
            s2_m=get("sensors", "s2_m"), m_act_nm=get("drive", "m_act_nm"),
            a0=get("accel", "a0", (n, 6)), flow_true_kg_s=get("flow_true", "flow_true_kg_s"),
            out_t0_ns=int(t[k]), out_dt_ns=dt, drive_freq_hz=nan[:m], drive_gain_nm=nan[:m],
            locked=np.zeros(m, bool), y_act=nan[:m].astype(complex), y_cor=nan[:m].astype(complex),
            dphi_rad=get("reading", "dphi_rad")[:m],
            flow_reading_kg_s=get("reading", "flow_reading_kg_s")[:m],
            z_modal=np.empty((m, 0)), events=())
