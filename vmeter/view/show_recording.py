"""Show a recording (vmeter ``.mcap`` or Rerun ``.rrd``) with the vmeter blueprint."""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

from vmeter.errors import RecordingError
from vmeter.view.sink import ViewSink


@dataclass(frozen=True)
class ViewSource:
    """A recording opened for showing (:func:`open_for_view`): its path and what was read of
    it, the Rerun chunks of a ``.rrd`` or the :class:`~vmeter.io.Recording` of a ``.mcap``
    with what ``model_view`` made of it (a :class:`~vmeter.view.floor_view.ModelView`), and the
    layout it gets (None: the simulated run's, :func:`vmeter.view.layout.default_blueprint`).
    """

    path: Path
    chunks: list | None = None
    recording: object = None
    model: object = None
    blueprint: object = None


def open_for_view(path: str | Path, model_view=None) -> ViewSource:
    """Open a ``.mcap`` or ``.rrd`` file to be shown, before any viewer starts, and choose its
    layout from what it holds.

    Parameters
    ----------
    path : str or Path
    model_view : callable, optional
        ``model_view(recording) ->`` :class:`~vmeter.view.floor_view.ModelView` for a
        ``.mcap`` (:func:`vmeter.app.recording_model_view`); its notes are printed as
        warnings.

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
        chunks = _read_rrd(p)
        return ViewSource(p, chunks=chunks, blueprint=_blueprint_for_entities(
            {str(c.entity_path) for c in chunks}))
    if p.suffix == ".mcap":
        from vmeter.view.floor_view import ModelView

        rec = _open_mcap(p)
        mv = ModelView() if model_view is None else model_view(rec)
        for note in mv.notes:
            _warn(note)
        return ViewSource(p, recording=rec, model=mv, blueprint=blueprint_for(rec, mv))
    raise RecordingError(f"{p}: expected a .mcap or .rrd file")


def show_recording(path, sink: ViewSink, model_view=None) -> int:
    """Log a recording into ``sink``, every sample at its own time.

    ``.mcap``: the layout follows what the recording holds (:func:`recording_kind`): a
    simulated run gets every meter panel (the blocks rebuilt by the recording reader); a floor
    log gets the floor layout (:func:`vmeter.view.layout.floor_blueprint`); a real meter's log
    the panels it can fill (:func:`vmeter.view.layout.meter_log_blueprint`).  ``.rrd``: its
    chunks are forwarded as they are, with the layout of the entities they hold.  The view
    computes nothing: the model, its spectra, a floor log's assessment and a meter log's
    demodulated output come from ``model_view``.

    Parameters
    ----------
    path : str, Path or ViewSource
        A ``.mcap`` or ``.rrd`` file, or one opened already by :func:`open_for_view` (so that a
        bad file is refused, and its layout known, before a viewer starts: open the sink with
        ``blueprint=source.blueprint``).
    sink : ViewSink
        Where to log.
    model_view : callable, optional
        As for :func:`open_for_view`, when ``path`` is not opened yet.

    Returns
    -------
    int
        Number of blocks (``.mcap``) or chunks (``.rrd``) forwarded.
    """
    src = path if isinstance(path, ViewSource) else open_for_view(path, model_view)
    if src.blueprint is not None and sink.blueprint is not src.blueprint:
        sink.use_blueprint(src.blueprint)
    if src.chunks is not None:
        sink.send_chunks(src.chunks)
        return len(src.chunks)
    return _show_mcap(src.recording, sink, src.model)


def _blueprint_for_entities(paths: set[str]):
    """The layout of a ``.rrd`` that holds ``paths``: the floor layout for a floor log's, the
    meter-log layout with the panels that have data for a meter log's, None (the simulated
    run's layout) otherwise."""
    from vmeter.view import layout as L

    def has(prefix):
        return any(p == "/" + prefix or p.startswith("/" + prefix + "/") for p in paths)

    if has(L.FLOOR):
        return L.floor_blueprint(cumulative=has(L.FLOOR_CUM))
    if has(L.DRIVE_FREQ):
        return None  # (a simulated run's: its drive loop's frequency)
    panels = {name for name, prefix in (
        ("raw", L.RAW_S1), ("demod", L.Y_ACT), (L.DPHI, L.DPHI), ("flow", L.FLOW_READING),
        (L.CASING_ABOUT_MEAN, L.CASING_ABOUT_MEAN), (L.EVENTS, L.EVENTS),
        (L.TRANSMISSIBILITY, L.TRANSMISSIBILITY), (L.PSD, L.PSD), (L.CUM_RMS, L.CUM_RMS))
        if has(prefix)}
    return L.meter_log_blueprint(panels)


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


def recording_kind(rec) -> str:
    """Which layout a recording gets: ``"run"`` (a simulated run: every meter stream),
    ``"floor"`` (casing acceleration and no meter streams: no sensor signals, no reading) or
    ``"meter_log"`` (a real meter's log: s1, s2 or a reading, maybe acceleration)."""
    listed = {t["stream"] for t in rec.topics().values()}
    # streams with samples (a writer may list a topic it never wrote to)
    present = {t["stream"] for t in rec.topics().values() if t["samples"]}
    if listed >= _SAMPLED and present >= {"sensors", "drive", "accel", "flow_true"}:
        return "run"
    if "accel" in present and not present & {"sensors", "reading", "demod"}:
        return "floor"
    return "meter_log"


def _show_mcap(rec, sink: ViewSink, mv) -> int:
    kind = recording_kind(rec)
    if kind == "floor":
        return _show_floor(rec, sink, mv)
    if kind == "meter_log":
        return _show_meter_log(rec, sink, mv)
    run = rec.config.get("run", {}) if isinstance(rec.config, dict) else {}
    comp = isinstance(run, dict) and run.get("compensate", "off") not in ("off", None)
    sink.log_model(mv.geometry, **mv.curves, compensation=comp)  # the residual panel when recorded
    n = 0
    for block in rec.blocks():
        sink.log_block(block)
        n += 1
    return n


def _present(rec) -> set[str]:
    """The streams with samples (a writer may list a topic it never wrote to)."""
    return {t["stream"] for t in rec.topics().values() if t["samples"]}


def _meter_log_panels(rec, mv) -> set[str]:
    """The panels of :func:`vmeter.view.layout.meter_log_blueprint` a meter's log fills."""
    from vmeter.view import layout as L

    present = _present(rec)
    panels = set()
    if mv.curves.get("freq_hz") is not None:
        panels.add(L.TRANSMISSIBILITY)
        if mv.curves.get("psd") is not None:
            panels.add(L.PSD)
        if mv.curves.get("cum_rms") is not None:
            panels.add(L.CUM_RMS)
    if "sensors" in present:
        panels.add("raw")
    out = mv.output
    if out is not None and out.t_ns.size:
        panels |= {L.DPHI, "flow"}
        if out.y_act is not None:
            panels.add("demod")
    if "accel" in present:
        panels.add(L.CASING_ABOUT_MEAN)
    if _meter_log_findings(mv):
        panels.add(L.EVENTS)
    return panels


def _meter_log_findings(mv) -> list:
    return list(mv.findings) + (mv.floor.findings() if mv.floor is not None else [])


def blueprint_for(rec, mv):
    """The layout of a recording (None: a simulated run's, the default one), from what it
    holds (:func:`recording_kind`) and what ``mv`` (a
    :class:`~vmeter.view.floor_view.ModelView`) made of it.

    Raises
    ------
    RecordingError
        A recording with nothing to show.
    """
    from vmeter.view import layout as L

    kind = recording_kind(rec)
    if kind == "run":
        return None
    if kind == "floor":
        if mv.floor is not None:
            return L.floor_blueprint(cumulative=mv.floor.has_sigma())
        return L.meter_log_blueprint({L.CASING_ABOUT_MEAN})  # (the samples alone)
    panels = _meter_log_panels(rec, mv)
    if not panels:
        raise RecordingError(f"{rec.path}: nothing to show (no sensor signals, reading or "
                             "casing acceleration)")
    return L.meter_log_blueprint(panels, mv.curves.get("raw_amplitude_m"))


def _casing_means(rec, mv) -> dict[str, float]:
    """The recorded axes and the mean each is shown about (none known: shown as recorded)."""
    from vmeter.io.casing_log import recorded_axes

    if mv.floor is not None:
        return mv.floor.means_m_s2
    return {a: 0.0 for a in recorded_axes(rec)}


def _log_casing(rec, sink: ViewSink, mv) -> int:
    """Stream the recorded axes of the casing acceleration, each about its mean (as recorded
    when the floor assessment could not be made)."""
    means = _casing_means(rec, mv)
    known = mv.floor is not None
    sink.each_view(lambda v: v.log_casing_styles(means if known else None, tuple(means)))
    n = 0
    for t_ns, a0 in rec.iter_acceleration():
        if t_ns.size == 0:
            continue
        dt_s = (int(t_ns[1] - t_ns[0]) if t_ns.size > 1 else 0) * 1e-9
        sink.each_view(lambda v, t=t_ns, a=a0: v.log_casing_about_mean(t, a, means),
                       data_s=max(dt_s * t_ns.size, 1e-9), t0_ns=int(t_ns[0]))
        n += 1
    return n


def _t0_ns(rec, stream: str) -> int:
    for t in rec.topics().values():
        if t["stream"] == stream and t["t0_ns"] is not None:
            return int(t["t0_ns"])
    return 0


def _show_floor(rec, sink: ViewSink, mv) -> int:
    """A floor log: the acceleration about its mean, the figures, the PSD over the VC curves,
    the design's cumulative σ_Δφ and the warnings (:func:`vmeter.view.layout.floor_blueprint`)."""
    if mv.floor is not None:
        t0 = _t0_ns(rec, "accel")
        sink.each_view(lambda v: v.log_floor(mv.floor, t0))
    return _log_casing(rec, sink, mv)


def _show_meter_log(rec, sink: ViewSink, mv) -> int:
    """A real meter's log: the panels it can fill (:func:`vmeter.view.layout.meter_log_blueprint`)."""
    from vmeter.view import layout as L

    present = _present(rec)
    panels = _meter_log_panels(rec, mv)
    curves = {k: v for k, v in mv.curves.items() if k != "raw_amplitude_m"}
    if L.TRANSMISSIBILITY in panels:
        sink.log_model(None, **curves)
    findings = _meter_log_findings(mv)
    if findings:
        t0 = min((int(t["t0_ns"]) for t in rec.topics().values()
                  if t["samples"] and t["t0_ns"] is not None), default=0)
        sink.each_view(lambda v: v.log_warnings(findings, t0))
    n = 0
    if "sensors" in present:
        for b in rec.iter_stream("sensors"):
            t = b["t_ns"]
            if t.size == 0:
                continue
            dt_s = (int(t[1] - t[0]) if t.size > 1 else 0) * 1e-9
            sink.each_view(lambda v, b=b: v.log_sensors(b["t_ns"], b["s1_m"], b["s2_m"]),
                           data_s=max(dt_s * t.size, 1e-9), t0_ns=int(t[0]))
            n += 1
    out = mv.output
    if out is not None and out.t_ns.size:
        sink.each_view(lambda v: v.log_output(out))
    if "accel" in present:
        n += _log_casing(rec, sink, mv)
    return n


_SAMPLED = {"sensors", "drive", "drive_status", "accel", "demod", "reading", "flow_true",
            "modal"}
