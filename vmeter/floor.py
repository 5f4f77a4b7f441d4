"""Floor-vibration spectra: the vibration criterion (VC) curves and the ISO building curves.

The generic criteria (Ungar & Gordon; IEST-RP-CC012; ASHRAE) are one-third-octave band RMS
*velocities*, flat from 8 to 80 Hz:

=====================  ==========  ==========================================================
curve                  µm/s RMS    below 8 Hz
=====================  ==========  ==========================================================
workshop (ISO)         800         constant acceleration (ISO 2631-2 base curve × 8)
office (ISO)           400         constant acceleration (× 4)
residential-day (ISO)  200         constant acceleration (× 2)
operating-theatre      100         constant acceleration (the ISO 2631-2 base curve,
(ISO)                              5 mm/s² RMS from 1 to 8 Hz)
VC-A                   50          constant acceleration (≈ 260 µg)
VC-B … VC-E            25, 12.5,   flat velocity down to 1 Hz
                       6.25, 3.12
=====================  ==========  ==========================================================

The criteria are defined from 1 to 80 Hz.  Following the paper (Fig 9: "VC curves extended with
a decreasing trend above 100 Hz") the curves here stay flat in velocity up to the 100 Hz band
and above it hold the **band RMS acceleration constant** (velocity falling as 1/f).  Why that
slope: it mirrors the constant-acceleration shape the criteria already use below 8 Hz, it is
continuous at 100 Hz, and the resulting acceleration PSD falls as 1/f — "decreasing" as in Fig 9
— while a steeper fall (PSD ∝ f⁻², constant velocity PSD) would credit the floor with less
energy near the 210 Hz Coriolis mode than measured floors usually have.  A real meter's
reading is only sensitive near its actuation frequency (≈ 88 Hz, Fig 6), which lies in the flat
part of every curve, so the choice above 100 Hz matters little for the default design.

A curve becomes an acceleration PSD in (m/s²)²/Hz that is **flat within each band** with the
band RMS ``a_b = 2π f_m v_b`` (f_m the exact band centre); for such a PSD the band-centre
conversion is exact (see :mod:`dsp.octave`), so :func:`psd_to_velocity_levels` of
:func:`floor_curve` gives back the criterion levels.
"""

from __future__ import annotations

import numpy as np

from dsp.octave import (
    Bands,
    as_bands,
    band_grid_hz,
    band_mean_square,
    band_rms_to_psd,
    bands_from_index,
    third_octave_bands,
    velocity_to_acceleration_band_rms,
)
from vmeter.errors import InputDataError

#: Criterion levels, one-third-octave band RMS velocity in m/s, loosest first.
LEVELS_M_S = {
    "workshop": 800e-6,
    "office": 400e-6,
    "residential-day": 200e-6,
    "operating-theatre": 100e-6,
    "VC-A": 50e-6,
    "VC-B": 25e-6,
    "VC-C": 12.5e-6,
    "VC-D": 6.25e-6,
    "VC-E": 3.12e-6,
}
#: Curve names, loosest to strictest.
CURVES = tuple(LEVELS_M_S)
#: Curves that are constant acceleration below 8 Hz (the others are flat velocity from 1 Hz).
CONSTANT_ACCELERATION_BELOW_8HZ = ("workshop", "office", "residential-day", "operating-theatre", "VC-A")

#: Exact centres of the break bands: 8 Hz (low knee) and 100 Hz (start of the extension).
F_LOW_KNEE_HZ = 1000.0 * 10.0 ** (-21 / 10)
F_HIGH_KNEE_HZ = 100.0
#: Default range of the curves: bands 1 Hz … 1 kHz (nominal).
F_MIN_HZ = 1.0
F_MAX_HZ = 1000.0


def curve_name(name: str) -> str:
    """The canonical name of a curve, case-insensitive (``"vc-c"`` → ``"VC-C"``)."""
    key = str(name).strip().lower().replace("_", "-").replace(" ", "-")
    for c in CURVES:
        if c.lower() == key or (c.startswith("VC-") and key == c.lower().replace("-", "")):
            return c
    raise InputDataError(f"unknown floor curve {name!r} (known: {', '.join(CURVES)})")


def curve_velocity_levels(name: str, centres=None) -> tuple[Bands, np.ndarray]:
    """One-third-octave band RMS velocity of a curve, m/s, with the >100 Hz extension.

    Parameters
    ----------
    name : str
        One of :data:`CURVES`.
    centres : array_like or Bands, optional
        Bands to evaluate (default: 1 Hz … 1 kHz).

    Returns
    -------
    bands : Bands
    v_rms_m_s : ndarray
    """
    c = curve_name(name)
    b = as_bands(centres) if centres is not None else third_octave_bands(F_MIN_HZ, F_MAX_HZ)
    fm = b.centre_hz
    v0 = LEVELS_M_S[c]
    v = np.full(fm.shape, v0)
    if c in CONSTANT_ACCELERATION_BELOW_8HZ:
        low = b.index < -21  # below the 8 Hz band: a = 2π·8 Hz·v0 held constant
        v[low] = v0 * F_LOW_KNEE_HZ / fm[low]
    high = b.index > -10  # above the 100 Hz band: constant acceleration, v ∝ 1/f
    v[high] = v0 * F_HIGH_KNEE_HZ / fm[high]
    return b, v


def velocity_levels_to_psd(centres, v_rms_m_s, f_hz=None) -> tuple[np.ndarray, np.ndarray]:
    """Band-flat acceleration PSD, (m/s²)²/Hz, whose bands have the given RMS velocities.

    ``f_hz`` defaults to :func:`dsp.octave.band_grid_hz` over the bands (on which the PSD
    integrates back exactly).
    """
    b = as_bands(centres)
    a_rms = velocity_to_acceleration_band_rms(b, v_rms_m_s)
    f = band_grid_hz(b, points_per_band=64) if f_hz is None else np.asarray(f_hz, dtype=float)
    return f, band_rms_to_psd(b, a_rms, f)


def psd_to_velocity_levels(f_hz, psd_accel, centres=None) -> tuple[Bands, np.ndarray]:
    """One-third-octave band RMS velocity, m/s, of an acceleration PSD (exact integration of
    ``S_a / (2πf)²`` over each band)."""
    b = as_bands(centres) if centres is not None else third_octave_bands(F_MIN_HZ, F_MAX_HZ)
    return b, np.sqrt(band_mean_square(f_hz, psd_accel, b, weight_power=-2))


def floor_curve(name: str, f_hz=None, f_min_hz: float = F_MIN_HZ,
                f_max_hz: float = F_MAX_HZ) -> tuple[np.ndarray, np.ndarray]:
    """A criterion curve as an acceleration PSD.

    Parameters
    ----------
    name : str
        One of :data:`CURVES` (case-insensitive).
    f_hz : array_like, optional
        Frequencies to sample the PSD at.  Default: 64 points per band on
        :func:`dsp.octave.band_grid_hz`, bands ``f_min_hz`` … ``f_max_hz``.

    Returns
    -------
    f_hz, psd : ndarray
        PSD in (m/s²)²/Hz, flat within each band, zero outside the bands.
    """
    b, v = curve_velocity_levels(name, third_octave_bands(f_min_hz, f_max_hz))
    return velocity_levels_to_psd(b, v, f_hz)


def classify_psd(f_hz, psd_accel, f_lo_hz: float = 1.0, f_hi_hz: float = 80.0,
                 curves=CURVES) -> tuple[str, float]:
    """The strictest curve a measured acceleration PSD stays below in every band.

    Only bands that lie wholly inside the measured range and inside ``f_lo_hz … f_hi_hz``
    (default: the criteria's 1–80 Hz) count.

    Returns
    -------
    class_name : str
        The strictest curve met, or ``"none"`` when even the loosest is exceeded.
    margin : float
        ``min over bands of (curve level / measured level)`` for that curve: ≥ 1 when met
        (headroom factor), < 1 for ``"none"`` (how far above the loosest curve).
    """
    f = np.asarray(f_hz, dtype=float)
    if f.ndim != 1 or f.size < 2:
        raise InputDataError("classify_psd: need a PSD with at least two frequencies")
    no_band = InputDataError(
        f"classify_psd: the spectrum ({f[0]:g}-{f[-1]:g} Hz) covers no whole band in {f_lo_hz:g}-{f_hi_hz:g} Hz"
    )
    lo = max(f_lo_hz, f[f > 0].min() if np.any(f > 0) else f_lo_hz)
    if lo > f_hi_hz:  # the spectrum starts above the criteria's range
        raise no_band
    b = third_octave_bands(lo, f_hi_hz)
    inside = (b.lower_hz >= f[0] * (1 - 1e-9)) & (b.upper_hz <= f[-1] * (1 + 1e-9))
    if not np.any(inside):
        raise no_band
    b = bands_from_index(b.index[inside])
    _, measured = psd_to_velocity_levels(f, psd_accel, b)
    best, best_margin = "none", None
    for c in curves:
        _, limit = curve_velocity_levels(c, b)
        with np.errstate(divide="ignore"):
            ratio = np.where(measured > 0, limit / np.where(measured > 0, measured, 1.0), np.inf)
        margin = float(np.min(ratio))
        if best_margin is None and margin < 1.0 - 1e-6:
            best_margin = margin  # how far above the loosest curve, if nothing is met
        if margin < 1.0 - 1e-6:  # (a spectrum on the curve meets it)
            break  # the curves are nested: a stricter one cannot be met either
        best, best_margin = c, margin
    if best_margin is None:
        best_margin = float("inf")
    return best, best_margin
