"""Show a recording (vmeter ``.mcap`` or Rerun ``.rrd``) with the vmeter blueprint."""

from __future__ import annotations

import dataclasses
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
    cal = None
    n = 0
    for block in rec.blocks():
        if block.density_kg_m3 is None and model is not None:
            # a recording from before the density topic: the density is a function of the
            # recorded drive frequency, with the recorded calibration or the design's own
            if cal is None:
                cal = _calibration(rec, model.design)
                _warn("the recording has no density topic; density derived from its drive "
                      f"frequency ({cal.method} calibration on air and water)")
            block = dataclasses.replace(block, density_kg_m3=cal.density_kg_m3(block.drive_freq_hz))
        sink.log_block(block)
        n += 1
    return n


def _calibration(rec, design):
    from vmeter.instrument.density import DensityCalibration, calibrate_density

    meter = rec.config.get("meter", {}) if isinstance(rec.config, dict) else {}
    got = meter.get("density_calibration") if isinstance(meter, dict) else None
    if isinstance(got, dict):  # untrusted: numbers, finite, two distinct positive frequencies
        keys = ("rho_lo_kg_m3", "rho_hi_kg_m3", "f_lo_hz", "f_hi_hz", "gain_lo_nm", "gain_hi_nm")
        vals = [got.get(k) for k in keys]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
               for v in vals) and vals[2] > 0 and vals[3] > 0 and vals[2] != vals[3]:
            return DensityCalibration(*map(float, vals), method=str(got.get("method", "recorded")))
    return calibrate_density(design)
