"""The few scipy functions vmeter computes itself, because importing their scipy module would
cost more than the commands that call them.

Each is held to the scipy function it replaces by ``tests/test_scipy_subset.py`` (hypothesis
over orders, cut-offs, rates, lengths and brackets); everything else in vmeter calls scipy.

Why: none of these scipy modules is imported on those commands' paths otherwise, and each
would cost more than the command itself (``python -X importtime`` and the commands' wall
times; the measurement is in docs/design/architecture.md).

* :func:`butter_lowpass_sos` — ``scipy.signal.butter(N, fc, fs=fs, output="sos")``: the
  demodulator's low-pass, designed at every meter start (``vmeter run``).
* :func:`iirnotch_sos` — ``scipy.signal.iirnotch(f0, Q, fs=fs)`` as one second-order section:
  the notches of the demodulation chain, designed with its low-pass.
* :func:`bisect` — ``scipy.optimize.bisect``: the drive frequency ω₃ (Eq 12) at every meter
  start.
* :func:`sosfreqz` — ``scipy.signal.sosfreqz(sos, worN=f, fs=fs)``: the low-pass response in
  Eq 16's transmissibility (``vmeter estimate``, ``response``).
* :func:`cumulative_trapezoid` — ``scipy.integrate.cumulative_trapezoid(y, x, initial=0)``:
  Eq 16's running σ (``vmeter estimate``) and the cumulative RMS of a PSD (``vmeter analyze``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["butter_lowpass_sos", "iirnotch_sos", "bisect", "sosfreqz", "cumulative_trapezoid"]


def butter_lowpass_sos(order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    """Digital Butterworth low-pass as second-order sections, as ``scipy.signal.butter(order,
    cutoff_hz, fs=fs_hz, output="sos")`` gives it.

    The bilinear transform with pre-warping: analog poles ``ω_w·e^{iπ(2k+N+1)/(2N)}``
    (``ω_w = 2·fs·tan(π·fc/fs)``) mapped by ``z = (2fs + s)/(2fs − s)``; all N zeros at
    z = −1; unity gain at DC.  Sections: a real pole (odd N) first, then the conjugate pairs
    from the farthest from the unit circle to the nearest, the gain in the first section —
    scipy's layout for fc < fs/4 (above, scipy may pair the single zero differently: the same
    filter).

    Parameters
    ----------
    order : int
        N ≥ 1.
    cutoff_hz : float
        −3 dB frequency, in (0, fs/2).
    fs_hz : float
        Sample rate.

    Returns
    -------
    sos : ndarray, shape (ceil(N/2), 6)
        ``[b0, b1, b2, 1, a1, a2]`` per section.
    """
    n = int(order)
    fc, fs = float(cutoff_hz), float(fs_hz)
    k = np.arange(n)
    warped = 2.0 * fs * np.tan(np.pi * fc / fs)
    p = warped * np.exp(1j * np.pi * (2 * k + n + 1) / (2 * n))  # left half plane
    fs2 = 2.0 * fs
    pz = (fs2 + p) / (fs2 - p)
    gain = float(np.real(warped**n / np.prod(fs2 - p)))
    pairs = pz[:n // 2]  # upper half plane: one of each conjugate pair
    pairs = pairs[np.argsort(np.abs(1.0 - np.abs(pairs)))[::-1]]
    secs = []
    if n % 2:
        secs.append([1.0, 2.0, 1.0, 1.0, -pz[n // 2].real, 0.0])
    for q in pairs:
        secs.append([1.0, 2.0, 1.0, 1.0, -2.0 * q.real, abs(q) ** 2])
    sos = np.array(secs)
    if n % 2:  # N zeros: the last section gets one
        sos[-1, :3] = [1.0, 1.0, 0.0]
    sos[0, :3] *= gain
    return sos


def iirnotch_sos(f0_hz: float, q: float, fs_hz: float) -> np.ndarray:
    """Second-order IIR notch as one section, ``scipy.signal.iirnotch(f0_hz, q, fs=fs_hz)``'s
    ``b, a`` in the layout ``[b0, b1, b2, 1, a1, a2]``.

    With ``w₀ = 2π·f0/fs`` and ``g = 1/(1 + tan(w₀/(2q)))``: ``b = g·[1, −2cos w₀, 1]``,
    ``a = [1, −2g·cos w₀, 2g − 1]`` — zeros on the unit circle at ±w₀, unity gain at DC and at
    fs/2, −3 dB bandwidth ``f0/q``.

    Returns
    -------
    sos : ndarray, shape (1, 6)
    """
    w0 = 2.0 * np.pi * float(f0_hz) / float(fs_hz)
    g = 1.0 / (1.0 + np.tan(w0 / float(q) / 2.0))
    c = np.cos(w0)
    return np.array([[g, -2.0 * g * c, g, 1.0, -2.0 * g * c, 2.0 * g - 1.0]])


def sosfreqz(sos, f_hz, fs_hz: float) -> np.ndarray:
    """Complex frequency response of second-order sections at ``f_hz``, as
    ``scipy.signal.sosfreqz(sos, worN=f_hz, fs=fs_hz)[1]`` gives it for ``f_hz ≥ 0``.

    The product over the sections of ``B(z)/A(z)`` at ``z = e^{i·2πf/fs}``.  ``f_hz`` may have
    any shape; a negative frequency gives the conjugate (the response of a real filter is
    Hermitian).  ``sos`` must have ``a0 == 1`` (:func:`dsp.filters.check_sos`).
    """
    f = np.asarray(f_hz, dtype=float)
    zi = np.exp(-2j * np.pi * np.abs(f) / fs_hz)  # z⁻¹
    h = np.ones(f.shape, dtype=complex)
    for b0, b1, b2, a0, a1, a2 in np.asarray(sos, dtype=float):
        h *= (b0 + zi * (b1 + zi * b2)) / (a0 + zi * (a1 + zi * a2))
    return np.where(f < 0, np.conj(h), h)


def cumulative_trapezoid(y, x) -> np.ndarray:
    """``scipy.integrate.cumulative_trapezoid(y, x, axis=-1, initial=0)``, term for term (the
    same bits): the running trapezoid integral of ``y`` over ``x`` along the last axis, starting
    at 0, the shape of ``y``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    steps = np.cumsum(np.diff(x) * (y[..., 1:] + y[..., :-1]) / 2.0, axis=-1)
    return np.concatenate([np.zeros(y.shape[:-1] + (1,)), steps], axis=-1)


def bisect(fun: Callable[[float], float], lo: float, hi: float, xtol: float) -> float | None:
    """A root of ``fun`` in ``[lo, hi]`` by bisection, as ``scipy.optimize.bisect(fun, lo, hi,
    xtol=xtol)`` finds it; None when ``fun(lo)`` and ``fun(hi)`` have the same sign (where
    scipy raises).

    Halves the bracket until it is at most ``xtol`` wide (or no float lies between its ends)
    and returns its midpoint; an end or a midpoint where ``fun`` is exactly 0 is returned as is.
    """
    f_lo, f_hi = fun(lo), fun(hi)
    if f_lo == 0:
        return float(lo)
    if f_hi == 0:
        return float(hi)
    if not (np.sign(f_lo) * np.sign(f_hi) < 0):
        return None
    while hi - lo > xtol:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        f_mid = fun(mid)
        if f_mid == 0:
            return float(mid)
        if np.sign(f_mid) == np.sign(f_lo):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return float(0.5 * (lo + hi))
