"""One-third-octave bands (base 10, IEC 61260-1) and conversions between band RMS and PSDs.

Band ``x`` (an integer, 0 at 1 kHz) has the exact mid-band frequency
``f_m = 1000 · 10**(x/10)`` Hz and the exact edges ``f_m · 10**(∓1/20)``, so
``f_lo · f_hi = f_m²`` and every band is 23.1 % of its centre wide.  The nominal centres are the
rounded preferred numbers 1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8 × 10^k.

PSD convention: one-sided, in units² per Hz, sampled on an increasing frequency grid and taken
as **piecewise linear** between the samples (the trapezoid rule) and as zero outside the grid.
Band integrals split the segments exactly at the band edges.

Velocity ↔ acceleration.  Two ways are offered and they answer different questions:

* :func:`band_mean_square` with ``weight_power=±2`` integrates ``S(f)·(2πf)^±2`` over each
  band in closed form: the exact conversion for any spectrum shape (``psd_velocity_to_acceleration``
  / ``psd_acceleration_to_velocity`` give the weighted PSD itself, sample by sample).
* :func:`velocity_to_acceleration_band_rms` / :func:`acceleration_to_velocity_band_rms` use
  ``a = 2π f_m · v`` at the exact band centre.  For a PSD of *acceleration* that is flat within
  each band this is exact, because ``∫ S/(2πf)² df = S (f_hi − f_lo)/((2π)² f_lo f_hi)`` and
  ``f_lo f_hi = f_m²``.  For a band-flat *velocity* PSD the exact mean-square acceleration is
  ``(10^0.1 + 1 + 10^-0.1)/3`` (≈ 1.018) times the centre rule's.  Criterion
  curves given as band levels are therefore turned into band-flat acceleration PSDs, for which
  both routes agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Half-band ratio: band edges are ``f_m / HALF_BAND`` and ``f_m * HALF_BAND``.
HALF_BAND = 10.0 ** (1.0 / 20.0)
#: Relative bandwidth (f_hi − f_lo) / f_m of every one-third-octave band.
RELATIVE_BANDWIDTH = HALF_BAND - 1.0 / HALF_BAND
#: Nominal mid-band mantissas of IEC 61260-1 (one decade).
NOMINAL_MANTISSAS = (1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3, 8.0)


@dataclass(frozen=True)
class Bands:
    """A run of one-third-octave bands.

    Attributes
    ----------
    index : ndarray of int
        Band numbers ``x`` (0 at 1 kHz).
    nominal_hz, centre_hz, lower_hz, upper_hz : ndarray
        Nominal centre, exact centre and exact edges.
    """

    index: np.ndarray
    nominal_hz: np.ndarray
    centre_hz: np.ndarray
    lower_hz: np.ndarray
    upper_hz: np.ndarray

    @property
    def bandwidth_hz(self) -> np.ndarray:
        """Exact band widths f_hi − f_lo, Hz."""
        return self.upper_hz - self.lower_hz

    def __len__(self) -> int:
        return int(self.index.shape[0])


def band_index(f_hz) -> np.ndarray:
    """Number of the band whose centre is nearest (on a log scale) to ``f_hz``.

    Works with nominal or exact centres: ``band_index(3.15) == band_index(10**0.5) == -25``.
    """
    f = np.asarray(f_hz, dtype=float)
    if np.any(~(f > 0)):
        raise ValueError("band frequencies must be > 0")
    return np.rint(10.0 * np.log10(f / 1000.0)).astype(int)


def exact_centre_hz(index) -> np.ndarray:
    """Exact mid-band frequency ``1000 · 10**(x/10)`` of band ``x``."""
    return 1000.0 * 10.0 ** (np.asarray(index, dtype=float) / 10.0)


def nominal_centre_hz(index) -> np.ndarray:
    """Nominal (preferred-number) mid-band frequency of band ``x``."""
    x = np.asarray(index, dtype=int)
    decade, k = np.divmod(x + 30, 10)  # x = -30 is 1 Hz
    return np.asarray(NOMINAL_MANTISSAS)[k] * 10.0 ** (decade.astype(float))


def bands_from_index(index) -> Bands:
    """The bands with band numbers ``index`` (0 at 1 kHz)."""
    x = np.atleast_1d(np.asarray(index, dtype=int))
    fm = exact_centre_hz(x)
    return Bands(index=x, nominal_hz=nominal_centre_hz(x), centre_hz=fm,
                 lower_hz=fm / HALF_BAND, upper_hz=fm * HALF_BAND)


def as_bands(centres) -> Bands:
    """A :class:`Bands` from a :class:`Bands` or from centre frequencies (nominal or exact)."""
    if isinstance(centres, Bands):
        return centres
    return bands_from_index(band_index(centres))


def third_octave_bands(f_lo_hz: float, f_hi_hz: float) -> Bands:
    """The bands from the one containing ``f_lo_hz`` to the one containing ``f_hi_hz``.

    ``third_octave_bands(1, 80)`` gives the 20 bands of the vibration criteria, nominal
    1 … 80 Hz.
    """
    if not (f_lo_hz > 0 and f_hi_hz >= f_lo_hz):
        raise ValueError(f"need 0 < f_lo_hz <= f_hi_hz, got {f_lo_hz!r}, {f_hi_hz!r}")
    # band x holds [f_m(x) / HALF_BAND, f_m(x) * HALF_BAND): x = floor(10 log10(f/1000) + 1/2)
    lo = int(np.floor(10.0 * np.log10(f_lo_hz / 1000.0) + 0.5 + 1e-9))
    hi = int(np.floor(10.0 * np.log10(f_hi_hz / 1000.0) + 0.5 + 1e-9))
    return bands_from_index(np.arange(lo, hi + 1))


def _segment_integrals(xa, xb, pa, slope, weight_power: int) -> np.ndarray:
    """∫_xa^xb p(f)·(2πf)^k df for p linear (p(xa) = pa, given slope), closed form per k."""
    d = xb - xa
    if weight_power == 0:
        return d * (pa + 0.5 * slope * d)
    w = (2.0 * np.pi) ** weight_power
    if weight_power == 2:  # cubic integrand: 2-point Gauss-Legendre is exact
        g = 0.5 / np.sqrt(3.0)
        x1, x2 = xa + (0.5 - g) * d, xa + (0.5 + g) * d
        p1, p2 = pa + slope * (x1 - xa), pa + slope * (x2 - xa)
        return w * 0.5 * d * (p1 * x1**2 + p2 * x2**2)
    if weight_power == -2:  # ∫ (pa + s(f − xa))/f² df, written without cancellation
        safe_a = np.where(xa > 0, xa, 1.0)
        safe_b = np.where(xb > 0, xb, 1.0)
        val = pa * d / (safe_a * safe_b) + slope * (np.log1p(d / safe_a) - d / safe_b)
        return w * np.where(d > 0, val, 0.0)
    raise ValueError(f"weight_power must be -2, 0 or 2, got {weight_power}")


def _check_psd(f_hz, psd) -> tuple[np.ndarray, np.ndarray]:
    f = np.asarray(f_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    if f.ndim != 1 or f.shape != p.shape or f.size < 2:
        raise ValueError("f_hz and psd must be 1-D arrays of the same length (>= 2)")
    if np.any(np.diff(f) <= 0):
        raise ValueError("f_hz must be strictly increasing")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError("psd must be finite and >= 0")
    return f, p


def band_mean_square(f_hz, psd, centres, weight_power: int = 0) -> np.ndarray:
    """Mean square in each band: the exact integral of ``psd(f)·(2πf)^weight_power`` between the
    band edges, ``psd`` piecewise linear between its samples and zero outside them.

    ``weight_power=-2`` turns an acceleration PSD into band mean-square velocity, ``2`` a
    velocity PSD into band mean-square acceleration (the exact route; see the module notes).
    """
    f, p = _check_psd(f_hz, psd)
    b = as_bands(centres)
    slope = np.diff(p) / np.diff(f)
    out = np.empty(len(b))
    for j, (lo, hi) in enumerate(zip(b.lower_hz, b.upper_hz, strict=True)):
        i0 = max(int(np.searchsorted(f, lo, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(f, hi, side="left")), f.size - 1)
        if i1 <= i0:
            out[j] = 0.0
            continue
        xa = np.clip(f[i0:i1], lo, hi)
        xb = np.clip(f[i0 + 1:i1 + 1], lo, hi)
        s = slope[i0:i1]
        pa = p[i0:i1] + s * (xa - f[i0:i1])
        out[j] = float(np.sum(_segment_integrals(xa, xb, pa, s, weight_power)))
    return np.maximum(out, 0.0)


def psd_to_band_rms(f_hz, psd, centres) -> np.ndarray:
    """RMS in each one-third-octave band of a one-sided PSD.

    Parameters
    ----------
    f_hz, psd : array_like
        Strictly increasing frequencies and the PSD (units²/Hz) there, piecewise linear between.
    centres : array_like or Bands
        Band centres, nominal or exact.

    Returns
    -------
    ndarray
        ``sqrt(∫_band psd df)`` per band (parts of a band outside the grid count as zero).
    """
    return np.sqrt(band_mean_square(f_hz, psd, centres))


def band_rms_to_psd(centres, band_rms, f_hz) -> np.ndarray:
    """The PSD that is flat within each band and has the given band RMS, sampled at ``f_hz``.

    Inside band ``b`` the PSD is ``band_rms[b]² / bandwidth[b]``; bands are half-open
    ``[f_lo, f_hi)``; outside all bands it is 0.  :func:`psd_to_band_rms` returns ``band_rms``
    exactly when the grid has a sample at each band edge from both sides (see
    :func:`band_grid_hz`); on other grids the step at each edge is smeared over one grid cell.
    """
    b = as_bands(centres)
    r = np.asarray(band_rms, dtype=float)
    if r.shape != (len(b),):
        raise ValueError(f"band_rms has shape {r.shape}, expected ({len(b)},)")
    f = np.asarray(f_hz, dtype=float)
    level = r**2 / b.bandwidth_hz
    # band x holds [f_m/H, f_m·H): index from the log frequency
    with np.errstate(divide="ignore"):
        x = np.floor(10.0 * np.log10(np.where(f > 0, f, np.nan) / 1000.0) + 0.5 + 1e-12)
    out = np.zeros_like(f)
    pos = {int(k): i for i, k in enumerate(b.index)}
    for k, i in pos.items():
        out[x == k] = level[i]
    return out


def band_grid_hz(centres, points_per_band: int = 64, rel_gap: float = 1e-9) -> np.ndarray:
    """A strictly increasing grid on which band-flat PSDs integrate exactly.

    Each band gets ``points_per_band`` equally spaced points from just above its lower edge to
    just below its upper edge (``rel_gap`` relative), so the step between two bands is confined
    to a cell ``2·rel_gap`` wide.
    """
    b = as_bands(centres)
    if points_per_band < 2:
        raise ValueError("points_per_band must be >= 2")
    t = np.linspace(0.0, 1.0, points_per_band)
    lo = b.lower_hz * (1.0 + rel_gap)
    hi = b.upper_hz * (1.0 - rel_gap)
    return (lo[:, None] + (hi - lo)[:, None] * t[None, :]).ravel()


def psd_velocity_to_acceleration(f_hz, psd_velocity) -> np.ndarray:
    """Acceleration PSD ``(2πf)² S_v`` from a velocity PSD, at every frequency."""
    f = np.asarray(f_hz, dtype=float)
    return (2.0 * np.pi * f) ** 2 * np.asarray(psd_velocity, dtype=float)


def psd_acceleration_to_velocity(f_hz, psd_acceleration) -> np.ndarray:
    """Velocity PSD ``S_a / (2πf)²`` from an acceleration PSD (0 where f = 0)."""
    f = np.asarray(f_hz, dtype=float)
    w2 = (2.0 * np.pi * f) ** 2
    s = np.asarray(psd_acceleration, dtype=float)
    return np.divide(s, w2, out=np.zeros_like(s * w2), where=w2 > 0)


def velocity_to_acceleration_band_rms(centres, velocity_rms) -> np.ndarray:
    """Band RMS acceleration ``2π f_m v`` at the exact centre (exact for band-flat acceleration PSDs)."""
    b = as_bands(centres)
    return 2.0 * np.pi * b.centre_hz * np.asarray(velocity_rms, dtype=float)


def acceleration_to_velocity_band_rms(centres, acceleration_rms) -> np.ndarray:
    """Band RMS velocity ``a / (2π f_m)`` at the exact centre (inverse of the above)."""
    b = as_bands(centres)
    return np.asarray(acceleration_rms, dtype=float) / (2.0 * np.pi * b.centre_hz)
