"""Floor spectra for studies: criterion curves, PSD CSV files and recordings.

Every spectrum is a one-sided acceleration PSD in (m/s²)²/Hz along one casing axis.

* a curve name (``"VC-C"``, ``"office"``, …): :func:`vmeter.floor.floor_curve`;
* a CSV file with a header ``frequency_hz,psd`` and increasing frequencies;
* an ``.mcap`` recording: the casing acceleration ``a0`` of the chosen axis, Welch PSD
  (Hann, 50 % overlap, segments of ~4 s or the whole record if shorter).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.signal

from vmeter.errors import InputDataError, RecordingError
from vmeter.floor import CURVES, curve_name, floor_curve
from vmeter.model.modal import AXES
from vmeter.psdfile import read_psd_csv  # noqa: F401  (one reader for PSD files)

#: Segment length of the Welch estimate of a recording, seconds.
WELCH_SEGMENT_S = 4.0


@dataclass(frozen=True)
class Spectrum:
    """An acceleration PSD with a name for tables and a source id for result keys."""

    name: str
    f_hz: np.ndarray
    psd: np.ndarray
    source_id: str

    @property
    def rms(self) -> float:
        """RMS acceleration (trapezoid over the grid)."""
        return float(np.sqrt(np.trapezoid(self.psd, self.f_hz)))


def is_curve(s: str) -> bool:
    """Whether ``s`` names a vibration criterion curve (e.g. ``VC-C``)."""
    try:
        curve_name(s)
        return True
    except InputDataError:
        return False


def load_spectrum(source: str, axis: str = "ay") -> Spectrum:
    """A spectrum from a curve name, a PSD CSV or an MCAP recording."""
    p = Path(source)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        f, psd = read_psd_csv(p)
        from vmeter.studies.spec import file_digest

        return Spectrum(p.stem, f, psd, f"csv:{file_digest(p)}")
    if suffix == ".mcap":
        f, psd = recording_psd(p, axis)
        from vmeter.studies.spec import file_digest

        return Spectrum(p.stem, f, psd, f"mcap:{axis}:{file_digest(p)}")
    if is_curve(source):
        name = curve_name(source)
        f, psd = floor_curve(name)
        return Spectrum(name, f, psd, f"curve:{name}")
    raise InputDataError(
        f"{source}: not a floor curve ({', '.join(CURVES)}), a .csv PSD or a .mcap recording"
    )


def load_spectra(sources, axis: str = "ay") -> list[Spectrum]:
    """The floor spectra of ``sources`` (curves, PSD files, recordings), names unique."""
    out = [load_spectrum(s, axis) for s in sources]
    names = [s.name for s in out]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputDataError(f"spectra: two spectra are named {sorted(dup)[0]!r}; rename a file")
    return out


def recording_psd(path: str | Path, axis: str = "ay") -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of the casing acceleration of one axis in a recording."""
    from vmeter.io import open_recording

    rec = open_recording(path)
    t_ns, a0, fs = rec.acceleration()  # (t_ns, a0 (n, 6), fs_hz)
    a = np.asarray(a0, dtype=float)
    if a.ndim == 2:
        a = a[:, AXES.index(axis)]
    if a.size < 16:
        raise RecordingError(f"{path}: only {a.size} acceleration samples; need at least 16 for a PSD")
    if not (np.isfinite(fs) and fs > 0):
        raise RecordingError(f"{path}: casing acceleration has no valid sample rate")
    nper = int(min(a.size, max(16, round(WELCH_SEGMENT_S * fs))))
    f, psd = scipy.signal.welch(a - np.mean(a), fs=fs, nperseg=nper, window="hann")
    return f, psd
