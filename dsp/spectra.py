"""Spectra: Welch PSD, RMS and band integrals of a PSD, log-log interpolation of a PSD.

One-third-octave bands live in :mod:`dsp.octave` (the one implementation).

All PSDs are one-sided, units²/Hz, on an increasing frequency axis in Hz.  Integrals treat the
PSD as piecewise linear between its points (trapezoid rule); a repeated frequency marks a jump
(so a band-flat PSD can be written exactly with its band edges repeated).
"""

from __future__ import annotations

import numpy as np

from dsp.scipy_subset import cumulative_trapezoid

__all__ = [
    "welch_psd", "band_integral", "rms_from_psd", "cumulative_rms", "interpolate_psd",
]


def welch_psd(x, fs_hz: float, nperseg: int | None = None, window: str = "hann",
              detrend: str | bool = "constant", axis: int = -1):
    """One-sided Welch PSD (:func:`scipy.signal.welch`'s, 50 % overlap).

    With the default constant detrend it is computed by :class:`dsp.accumulate.StreamingWelch`
    (the same estimate to rounding, tested against scipy's; a recording's analysis streams its
    signals through it, and scipy.signal is not imported); other detrends go to
    scipy.signal.welch itself.

    Parameters
    ----------
    x : array_like
    fs_hz : float
    nperseg : int, optional
        Segment length; default ``min(len(x), 2**ceil(log2(fs_hz)))`` (≈ 1 Hz resolution).

    Returns
    -------
    f_hz, psd : ndarray
        psd in units²/Hz.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[axis]
    if n < 2:
        raise ValueError("x needs at least 2 samples")
    if nperseg is None:
        nperseg = min(n, int(2 ** np.ceil(np.log2(max(fs_hz, 2.0)))))
    nperseg = int(min(nperseg, n))
    if isinstance(detrend, str) and detrend == "constant":
        from dsp.accumulate import StreamingWelch

        xm = np.moveaxis(x, axis, -1)
        rows = xm.reshape(-1, n)
        w = StreamingWelch(fs_hz, nperseg, n_channels=rows.shape[0], window=window)
        w.update(rows)
        f, p = w.psd()
        return f, np.moveaxis(p.reshape(*xm.shape[:-1], -1), -1, axis)
    import scipy.signal as ss

    return ss.welch(x, fs=fs_hz, window=window, nperseg=nperseg, detrend=detrend,
                    scaling="density", return_onesided=True, axis=axis)


def _check_fp(f, psd):
    f = np.asarray(f, dtype=float)
    psd = np.asarray(psd, dtype=float)
    if f.ndim != 1 or f.shape[0] != psd.shape[-1] or f.shape[0] < 1:
        raise ValueError(f"f ({f.shape}) and psd ({psd.shape}) must match along the last axis")
    if np.any(np.diff(f) < 0):
        raise ValueError("f must be non-decreasing")
    return f, psd


def _segment_integrals(f, psd, lo, hi):
    """Exact integral over [lo, hi] (arrays, shape (nb,)) of the piecewise-linear PSD."""
    f0, f1 = f[:-1], f[1:]
    p0, p1 = psd[..., :-1], psd[..., 1:]
    width = f1 - f0
    ok = width > 0
    slope = np.where(ok, (p1 - p0) / np.where(ok, width, 1.0), 0.0)
    a = np.clip(lo[:, None], f0, f1)  # (nb, nseg)
    b = np.clip(hi[:, None], f0, f1)
    # ∫_a^b p0 + slope·(x − f0) dx
    da = a - f0
    db = b - f0
    seg = p0[..., None, :] * (db - da) + 0.5 * slope[..., None, :] * (db * db - da * da)
    seg = np.where(ok & (b > a), seg, 0.0)
    return seg.sum(axis=-1)


def band_integral(f, psd, f_lo: float | None = None, f_hi: float | None = None):
    """∫ psd df over [f_lo, f_hi] (default: the whole axis), PSD piecewise linear.

    ``psd`` may be (..., n) to integrate several spectra at once.
    """
    f, psd = _check_fp(f, psd)
    lo = f[0] if f_lo is None else float(f_lo)
    hi = f[-1] if f_hi is None else float(f_hi)
    if hi < lo:
        raise ValueError(f"f_hi ({hi}) < f_lo ({lo})")
    if f.shape[0] < 2:
        return np.zeros(psd.shape[:-1]) if psd.ndim > 1 else 0.0
    out = _segment_integrals(f, psd, np.array([lo]), np.array([hi]))[..., 0]
    return float(out) if np.ndim(out) == 0 else out


def rms_from_psd(f, psd, f_lo: float | None = None, f_hi: float | None = None):
    """RMS = sqrt(∫ psd df) over [f_lo, f_hi] (trapezoid)."""
    return np.sqrt(band_integral(f, psd, f_lo, f_hi))


def cumulative_rms(f, psd) -> np.ndarray:
    """sqrt of the cumulative integral of psd from f[0] to each f (trapezoid,
    :func:`dsp.scipy_subset.cumulative_trapezoid`), shape of psd."""
    f, psd = _check_fp(f, psd)
    return np.sqrt(np.maximum(cumulative_trapezoid(psd, f), 0.0))


# --------------------------------------------------------------------------- interpolation


def interpolate_psd(f_src, psd_src, f_dst) -> np.ndarray:
    """Interpolate a PSD log-log (straight lines on a log-log plot); zero outside
    [f_src[0], f_src[-1]].

    Segments with a zero frequency or a zero PSD at one end are interpolated linearly instead.
    """
    f_src, psd_src = _check_fp(f_src, psd_src)
    if psd_src.ndim != 1:
        raise ValueError("psd_src must be 1-D")
    if np.any(psd_src < 0):
        raise ValueError("psd_src must be non-negative")
    f_dst = np.asarray(f_dst, dtype=float)
    out = np.zeros(f_dst.shape)
    if f_src.shape[0] == 1:
        out[f_dst == f_src[0]] = psd_src[0]
        return out
    inside = (f_dst >= f_src[0]) & (f_dst <= f_src[-1])
    x = f_dst[inside]
    j = np.clip(np.searchsorted(f_src, x, side="right") - 1, 0, f_src.shape[0] - 2)
    fa, fb = f_src[j], f_src[j + 1]
    pa, pb = psd_src[j], psd_src[j + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        w_lin = np.where(fb > fa, (x - fa) / (fb - fa), 1.0)
        lin = pa + w_lin * (pb - pa)
        loglog_ok = (fa > 0) & (pa > 0) & (pb > 0) & (fb > fa)
        w_log = np.log(x / fa) / np.log(fb / fa)
        lg = np.exp(np.log(pa) + w_log * (np.log(pb) - np.log(pa)))
    val = np.where(loglog_ok, lg, lin)
    val = np.where(x == fa, pa, np.where(x == fb, pb, val))
    out[inside] = val
    return out
