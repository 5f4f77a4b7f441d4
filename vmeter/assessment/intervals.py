"""95 % intervals of spectral and time-domain mean squares, from their degrees of freedom.

A mean square estimated from a Gaussian record is close to a scaled chi-square variable,
``m̂ ≈ m·χ²_ν/ν``, with ν = 2·E[m̂]²/Var(m̂) degrees of freedom; its interval is
``[ν·m̂/χ²_ν(1−α/2), ν·m̂/χ²_ν(α/2)]`` and that of an RMS the square root of it.

* σ²_Δφ of Eq 16 from a Welch PSD is a weighted sum ``Σ W_k·P̂_k`` of its bins.  For K segments
  of a window w with hop h, ``Cov(P̂_j, P̂_k) ≈ P_j·P_k·|ρ(j−k)|²/K_eff`` with ``ρ(m)`` the DFT of
  w² (normalised, the leakage between bins of one segment) and
  ``K_eff = K / (1 + 2·Σ_m (1 − m/K)·c(m)²)``, ``c(m)`` the window's overlap correlation
  m hops apart (Welch 1967); a Hann window with 50 % overlap gives ν ≈ 1.9·K per bin.
* The mean square of a record of length T whose one-sided PSD is G has
  ``ν = 2·T·(∫G)²/∫G²`` (= 2·B_eff·T).

The PSD in these formulas is the estimate itself (plugged in, its own scatter taken out).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["welch_overlap_factor", "bin_correlation_sq", "welch_sum_dof", "mean_square_dof",
           "mean_square_interval", "rms_interval", "rms_ratio_interval", "LEVEL"]

#: The confidence level of every interval vmeter reports.
LEVEL = 0.95


def welch_overlap_factor(window: np.ndarray, hop: int, n_segments: int) -> float:
    """``K / K_eff``: how much the overlap of K Welch segments inflates a bin's variance."""
    w = np.asarray(window, dtype=float)
    n = w.size
    k = int(n_segments)
    e = float(np.sum(w * w))
    s = 0.0
    m = 1
    while m < k and m * hop < n:
        c = float(np.sum(w[m * hop:] * w[: n - m * hop])) / e
        s += (1.0 - m / k) * c * c
        m += 1
    return 1.0 + 2.0 * s


def bin_correlation_sq(window: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """``|ρ(m)|²`` for m = 0, 1, …: the correlation of a segment's periodogram bins m apart."""
    w2 = np.asarray(window, dtype=float) ** 2
    r = np.abs(np.fft.fft(w2)) / np.sum(w2)
    r2 = r[: max(1, w2.size // 2)] ** 2
    keep = np.nonzero(r2 >= tol)[0]
    return r2[: int(keep[-1]) + 1] if keep.size else r2[:1]


def welch_sum_dof(weights, psd, n_segments: int, window, hop: int) -> float:
    """Degrees of freedom of ``Σ weights·psd`` for a Welch PSD of ``n_segments`` segments."""
    b = np.asarray(weights, dtype=float) * np.asarray(psd, dtype=float)
    total = float(np.sum(b))
    if not total > 0:
        return math.nan
    k_eff = n_segments / welch_overlap_factor(window, hop, n_segments)
    r2 = bin_correlation_sq(window)
    var = 0.0
    for m, rho2 in enumerate(r2):
        if m >= b.size:
            break
        prod = float(np.dot(b[: b.size - m], b[m:]))
        # E[b̂_j·b̂_k] = b_j·b_k·(1 + ρ²/K_eff): the plugged-in estimate's own scatter out
        term = rho2 * prod / (k_eff + rho2)
        var += term if m == 0 else 2.0 * term
    mean_sq = max(total * total - var, 0.25 * total * total)
    return 2.0 * mean_sq / var if var > 0 else math.inf


def mean_square_dof(f_hz, psd, duration_s: float, n_segments: int = 1) -> float:
    """Degrees of freedom ``2·T·(∫G)²/∫G²`` of a record's mean square; ``G`` a Welch PSD of
    ``n_segments`` segments (its ∫G² corrected for the estimate's own scatter)."""
    f = np.asarray(f_hz, dtype=float)
    g = np.asarray(psd, dtype=float)
    s1 = float(np.trapezoid(g, f))
    s2 = float(np.trapezoid(g * g, f)) / (1.0 + 1.0 / max(int(n_segments), 1))
    if not (s1 > 0 and s2 > 0 and duration_s > 0):
        return math.nan
    return 2.0 * duration_s * s1 * s1 / s2


def mean_square_interval(ms: float, dof: float, level: float = LEVEL) -> tuple[float, float]:
    """The ``level`` interval of a mean square estimated with ``dof`` degrees of freedom."""
    if not (math.isfinite(ms) and dof > 0):
        return (math.nan, math.nan)
    if math.isinf(dof):
        return (ms, ms)
    from scipy.stats import chi2

    a = 1.0 - level
    return (float(dof * ms / chi2.ppf(1 - a / 2, dof)), float(dof * ms / chi2.ppf(a / 2, dof)))


def rms_interval(rms: float, dof: float, level: float = LEVEL) -> tuple[float, float]:
    """The ``level`` interval of an RMS estimated with ``dof`` degrees of freedom."""
    lo, hi = mean_square_interval(rms * rms, dof, level)
    return (math.sqrt(lo), math.sqrt(hi)) if math.isfinite(lo) else (math.nan, math.nan)


def rms_ratio_interval(ratio: float, dof_num: float, dof_den: float,
                       level: float = LEVEL) -> tuple[float, float]:
    """The ``level`` interval of a ratio of two RMS estimates, taken as independent.

    ``(r̂/r)²`` is then F-distributed with (dof_num, dof_den) degrees of freedom.  Estimates from
    the same record are positively correlated, which makes this interval wider than it must be
    (it errs on the side of "agrees").
    """
    if not (math.isfinite(ratio) and dof_num > 0 and dof_den > 0):
        return (math.nan, math.nan)
    from scipy.stats import f as fdist

    a = 1.0 - level
    d1 = min(dof_num, 1e7)
    d2 = min(dof_den, 1e7)
    return (float(ratio / math.sqrt(fdist.ppf(1 - a / 2, d1, d2))),
            float(ratio / math.sqrt(fdist.ppf(a / 2, d1, d2))))
