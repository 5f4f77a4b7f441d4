"""Acceleration PSDs as CSV files: ``frequency_hz,psd``.

One header line, exactly ``frequency_hz,psd``, then one row per frequency: the frequency in Hz
(strictly increasing, ≥ 0) and the one-sided acceleration PSD in (m/s²)²/Hz (finite, ≥ 0).
At least two rows.  Anything else is an :class:`~vmeter.errors.InputDataError` whose one-line
message names the file and the row.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from dsp.spectra import rms_from_psd
from vmeter.errors import MAX_ACCEL_M_S2, InputDataError
from vmeter.files import write_text_atomic  # noqa: F401  (re-exported)

#: The header line of a PSD file.
HEADER = ("frequency_hz", "psd")


def read_psd_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read an acceleration PSD from a CSV file.

    Parameters
    ----------
    path : str or Path
        File with the header ``frequency_hz,psd``.

    Returns
    -------
    f_hz, psd : ndarray
        Frequencies (Hz, strictly increasing) and PSD values ((m/s²)²/Hz).

    Raises
    ------
    InputDataError
        Missing or unreadable file, wrong header, a malformed row, a negative, NaN or infinite
        value, frequencies not increasing, fewer than two rows.
    """
    p = Path(path)
    if not p.exists():
        raise InputDataError(f"{p}: no such PSD file")
    if not p.is_file():
        raise InputDataError(f"{p}: not a file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputDataError(f"{p}: cannot read as a text CSV ({type(exc).__name__})") from None
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise InputDataError(f"{p}: malformed CSV ({exc})") from None
    if not rows:
        raise InputDataError(f"{p}: empty file (expected the header frequency_hz,psd)")
    header = tuple(c.strip() for c in rows[0])
    if header != HEADER:
        raise InputDataError(f"{p}: row 1: header must be exactly frequency_hz,psd, got {','.join(rows[0])!r}")
    f: list[float] = []
    s: list[float] = []
    for n, r in enumerate(rows[1:], start=2):
        if not r or all(not c.strip() for c in r):
            continue  # blank line (e.g. at the end)
        if len(r) != 2:
            raise InputDataError(f"{p}: row {n}: expected 2 columns (frequency_hz,psd), got {len(r)}")
        try:
            fv, sv = float(r[0]), float(r[1])
        except ValueError:
            raise InputDataError(f"{p}: row {n}: not two numbers ({','.join(r)!r})") from None
        if not math.isfinite(fv):
            raise InputDataError(f"{p}: row {n}: frequency_hz must be finite, got {r[0].strip()}")
        if not math.isfinite(sv):
            raise InputDataError(f"{p}: row {n}: psd must be finite, got {r[1].strip()}")
        if fv < 0:
            raise InputDataError(f"{p}: row {n}: frequency_hz must be >= 0, got {fv:g}")
        if sv < 0:
            raise InputDataError(f"{p}: row {n}: psd must be >= 0, got {sv:g}")
        if f and fv <= f[-1]:
            raise InputDataError(
                f"{p}: row {n}: frequencies must be strictly increasing ({fv:g} after {f[-1]:g})"
            )
        f.append(fv)
        s.append(sv)
    if len(f) < 2:
        raise InputDataError(f"{p}: needs at least 2 data rows of frequency_hz,psd, got {len(f)}")
    f_hz, psd = np.asarray(f), np.asarray(s)
    with np.errstate(over="ignore"):  # an overflow is an infinite RMS, refused here
        rms = float(rms_from_psd(f_hz, psd))
    if not rms <= MAX_ACCEL_M_S2:
        raise InputDataError(f"{p}: an RMS acceleration of {rms:g} m/s2, more than "
                             f"{MAX_ACCEL_M_S2:g} m/s2 (1000 g): not a floor or shaker spectrum")
    return f_hz, psd


def write_psd_csv(path: str | Path, f_hz, psd) -> Path:
    """Write an acceleration PSD as ``frequency_hz,psd`` (round-trips exactly).

    The data are checked first, then written to a temporary file that replaces ``path``, so a
    failure never leaves a half-written or clobbered file.

    Raises
    ------
    InputDataError
        Data that :func:`read_psd_csv` would refuse, or a directory that does not exist.
    """
    p = Path(path)
    f = np.asarray(f_hz, dtype=float)
    s = np.asarray(psd, dtype=float)
    if f.ndim != 1 or f.shape != s.shape:
        raise InputDataError(f"{p}: frequency and psd must be 1-D arrays of the same length")
    if f.size < 2:
        raise InputDataError(f"{p}: needs at least 2 rows, got {f.size}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(s))):
        raise InputDataError(f"{p}: frequency and psd must be finite")
    if np.any(f < 0) or np.any(s < 0):
        raise InputDataError(f"{p}: frequency and psd must be >= 0")
    if np.any(np.diff(f) <= 0):
        raise InputDataError(f"{p}: frequencies must be strictly increasing")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputDataError(f"{p}: directory {parent} does not exist")
    lines = [",".join(HEADER)] + [f"{a!r},{b!r}" for a, b in zip(f.tolist(), s.tolist())]
    write_text_atomic(p, "\n".join(lines) + "\n")
    return p
