"""Floor spectra for studies: criterion curves, PSD CSV files and recordings.

Every spectrum is a one-sided acceleration PSD in (m/s²)²/Hz along one casing axis.

* a curve name (``"VC-C"``, ``"office"``, …): :func:`vmeter.floor.floor_curve`;
* a CSV file with a header ``frequency_hz,psd`` and increasing frequencies;
* an ``.mcap`` recording: the casing acceleration ``a0`` of the chosen axis (an axis the
  recording holds), read as a floor log (:func:`vmeter.io.casing_log.read_floor_log`): Welch PSD
  (Hann, 50 % overlap, segments that resolve the designs' error bands, or the whole record if
  shorter), the mean removed; the spectrum keeps its :class:`LogSpectrum` for the intervals.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vmeter.assessment.floor_log import LogSpectrum, segment_samples
from vmeter.errors import InputDataError, RecordingError
from vmeter.floor import CURVES, curve_name, floor_curve
from vmeter.psdfile import read_psd_csv  # noqa: F401  (one reader for PSD files)


@dataclass(frozen=True)
class Spectrum:
    """An acceleration PSD with a name for tables and a source id for result keys."""

    name: str
    f_hz: np.ndarray
    psd: np.ndarray
    source_id: str
    #: The floor log behind a recording's spectrum (None for a curve or a PSD file).
    log: LogSpectrum | None = None

    @property
    def rms(self) -> float:
        """RMS acceleration: a log's RMS about its mean, else the PSD's (trapezoid)."""
        if self.log is not None:
            return self.log.rms_m_s2
        return float(np.sqrt(np.trapezoid(self.psd, self.f_hz)))


def is_curve(s: str) -> bool:
    """Whether ``s`` names a vibration criterion curve (e.g. ``VC-C``)."""
    try:
        curve_name(s)
        return True
    except InputDataError:
        return False


def load_spectrum(source: str, axis: str = "ay", models=()) -> Spectrum:
    """A spectrum from a curve name, a PSD CSV or an MCAP recording.

    ``models``: the designs' models the spectrum is for; a recording's Welch segments resolve
    each one's error band (:func:`vmeter.assessment.floor_log.segment_samples`; the default
    design's when none is given).
    """
    p = Path(source)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        f, psd = read_psd_csv(p)
        from vmeter.studies.spec import file_digest

        return Spectrum(p.stem, f, psd, f"csv:{file_digest(p)}")
    if suffix == ".mcap":
        log = recording_log(p, axis, models)
        from vmeter.studies.spec import file_digest

        return Spectrum(p.stem, log.f_hz, log.psd,
                        f"mcap:{axis}:{log.nperseg}:{file_digest(p)}", log)
    if is_curve(source):
        name = curve_name(source)
        f, psd = floor_curve(name)
        return Spectrum(name, f, psd, f"curve:{name}")
    raise InputDataError(
        f"{source}: not a floor curve ({', '.join(CURVES)}), a .csv PSD or a .mcap recording"
    )


def load_spectra(sources, axis: str = "ay", models=()) -> list[Spectrum]:
    """The floor spectra of ``sources`` (curves, PSD files, recordings), names unique."""
    out = [load_spectrum(s, axis, models) for s in sources]
    names = [s.name for s in out]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputDataError(f"spectra: two spectra are named {sorted(dup)[0]!r}; rename a file")
    return out


def recording_log(path: str | Path, axis: str = "ay", models=()) -> LogSpectrum:
    """One axis of a recording's casing acceleration as a floor log (its PSD and RMS)."""
    from vmeter.io import open_recording
    from vmeter.io.casing_log import check_axis, read_floor_log

    rec = open_recording(path)
    check_axis(rec, axis)
    fs = rec.acceleration_rate_hz()
    if not models:
        from vmeter.model import build_model, default_design

        models = (build_model(default_design()),)
    log = read_floor_log(rec, (axis,), segment_samples(fs, models))[axis]
    if log.n_samples < 16:
        raise RecordingError(f"{path}: only {log.n_samples} acceleration samples; need at "
                             "least 16 for a PSD")
    return log


def recording_psd(path: str | Path, axis: str = "ay", models=()) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of the casing acceleration of one axis in a recording (:func:`recording_log`)."""
    log = recording_log(path, axis, models)
    return log.f_hz, log.psd
