"""Transmissibility estimates: along a sweep (Fig 8 of the paper, §3.2), and H1 from broadband
excitation.

Three sweep estimates, all for an output at its own (lower) rate and time axis (e.g. the
decimated reading of a demodulator):

* :func:`sweep_transmissibility` (the paper's): RMS of the output over RMS of the input in
  windows along the sweep, each window at the sweep frequency at its centre.  After a
  demodulation a disturbance at f shows at |f − f_c|, so within ~1/W of f_c a window of W
  seconds holds less than a cycle of it and the estimate is biased.
* :func:`sweep_estimate` (a lock-in, the one the analyses report): the output is fitted in
  Hann-weighted windows with the input itself shifted to baseband with the demodulation
  reference phase θ and delayed by the output's latency, ``y ≈ Re(c·u) + const``,
  ``u = analytic(x)(t − τ)·e^{−iθ(t)}``, |c| the estimate.  It holds at every frequency, also
  at f = f_c, and rejects what is not at the sweep frequency.  Beside it, H1 from Welch
  cross-spectra of u and a complex output z at baseband.
* The analytic signal at the output instants comes from a streaming FIR Hilbert transformer
  (:class:`AnalyticSampler`): the full-rate input is never held whole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dsp.filters import check_sos, sos_response

__all__ = ["SweepTransmissibility", "sweep_transmissibility", "WindowMoments",
           "H1Estimate", "h1_estimate", "noise_floor", "below_noise_floor",
           "dc_group_delay_s", "hilbert_fir", "AnalyticSampler", "window_length_s",
           "lockin_fit", "SweepEstimate", "sweep_estimate"]

#: Equivalent noise bandwidth of a Hann window, in bins.
HANN_ENBW = 1.5


@dataclass(frozen=True)
class SweepTransmissibility:
    """Result of :func:`sweep_transmissibility`; unpacks as ``freq_hz, magnitude``.

    Attributes
    ----------
    freq_hz : ndarray
        Sweep frequency at the centre of each window.
    magnitude : ndarray
        RMS(output) / RMS(input) in each window.
    t_s : ndarray
        Window centres (input time axis).
    rms_in, rms_out : ndarray
        The RMS of the input and of the output in each window.
    """

    freq_hz: np.ndarray
    magnitude: np.ndarray
    t_s: np.ndarray
    rms_in: np.ndarray
    rms_out: np.ndarray

    def __iter__(self):
        return iter((self.freq_hz, self.magnitude))


def _rms(v, detrend):
    if v.size == 0:
        return np.nan
    if detrend:
        v = v - v.mean()
    return float(np.sqrt(np.mean(v * v)))


def sweep_transmissibility(x, fs_hz: float, y, fs_y_hz: float, freq_of_t, *,
                           t0_y_s: float = 0.0, window_s: float | None = None,
                           n_windows: int = 200, hop_s: float | None = None,
                           detrend: bool = True) -> SweepTransmissibility:
    """|T(f)| from a sweep: RMS(output in a window) / RMS(input in the same window).

    Parameters
    ----------
    x : array_like, shape (n,)
        Input (e.g. casing acceleration), sample k at ``k / fs_hz``.
    fs_hz : float
    y : array_like, shape (m,)
        Output (e.g. the reading), sample j at ``t0_y_s + j / fs_y_hz``.  To compensate a known
        latency of the output, subtract it from ``t0_y_s``.
    fs_y_hz : float
    freq_of_t : callable
        The sweep law, t (s, array) → f (Hz), e.g. ``ExpSweep.instantaneous_frequency``.
    window_s : float, optional
        Window length; default: the common duration / ``n_windows``.
    hop_s : float, optional
        Step between windows; default ``window_s`` (adjacent windows).
    detrend : bool
        Remove the mean in each window (a steady reading is not a response).

    Returns
    -------
    SweepTransmissibility
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 1 or y.ndim != 1 or x.size < 2 or y.size < 2:
        raise ValueError("x and y must be 1-D with at least 2 samples")
    if not (fs_hz > 0 and fs_y_hz > 0):
        raise ValueError("sample rates must be positive")
    t_end = min(x.size / fs_hz, t0_y_s + y.size / fs_y_hz)
    t_start = max(0.0, t0_y_s)
    span = t_end - t_start
    if span <= 0:
        raise ValueError("input and output records do not overlap in time")
    if window_s is None:
        window_s = span / int(n_windows)
    if not window_s > 0:
        raise ValueError(f"window_s must be positive, got {window_s}")
    hop_s = window_s if hop_s is None else float(hop_s)
    if not hop_s > 0:
        raise ValueError(f"hop_s must be positive, got {hop_s}")
    n_win = int(np.floor((span - window_s) / hop_s + 1e-9)) + 1
    if n_win < 1:
        raise ValueError("window_s is longer than the common record")
    starts = t_start + hop_s * np.arange(n_win)
    rin = np.empty(n_win)
    rout = np.empty(n_win)
    for i, ta in enumerate(starts):
        tb = ta + window_s
        ka, kb = int(np.ceil(ta * fs_hz - 1e-9)), int(np.ceil(tb * fs_hz - 1e-9))
        ja = int(np.ceil((ta - t0_y_s) * fs_y_hz - 1e-9))
        jb = int(np.ceil((tb - t0_y_s) * fs_y_hz - 1e-9))
        rin[i] = _rms(x[ka:kb], detrend)
        rout[i] = _rms(y[max(ja, 0):jb], detrend)
    t_c = starts + window_s / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = rout / rin
    return SweepTransmissibility(np.asarray(freq_of_t(t_c), dtype=float), mag, t_c, rin, rout)


def noise_floor(result: SweepTransmissibility, noise_rms: float) -> np.ndarray:
    """The smallest transmissibility a window can show above the output's own noise:
    ``noise_rms / rms_in`` (``noise_rms``: RMS of the output without excitation, detrended the
    same way, at the output rate)."""
    return float(noise_rms) / result.rms_in


def below_noise_floor(result: SweepTransmissibility, noise_rms: float,
                      margin: float = 2.0) -> np.ndarray:
    """Mask of the windows whose estimate is below ``margin`` × :func:`noise_floor` (there the
    estimate measures the output noise, not the transmissibility, cf. Fig 8 at low and high
    frequencies)."""
    return result.magnitude < margin * noise_floor(result, noise_rms)


@dataclass(frozen=True)
class H1Estimate:
    """``h = Pxy / Pxx`` with the magnitude-squared coherence, on ``freq_hz``."""

    freq_hz: np.ndarray
    h: np.ndarray
    coherence: np.ndarray

    def __iter__(self):
        return iter((self.freq_hz, self.h, self.coherence))


def h1_estimate(x, y, fs_hz: float, nperseg: int | None = None,
                window: str = "hann") -> H1Estimate:
    """H1 estimate of the transfer function from x to y (same rate), Welch-averaged.

    Parameters
    ----------
    x, y : array_like, shape (n,)
    fs_hz : float
    nperseg : int, optional
        Default ``min(n, 2**ceil(log2(fs_hz)))`` (≈ 1 Hz resolution).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"x and y must be 1-D of equal length, got {x.shape}, {y.shape}")
    if nperseg is None:
        nperseg = min(x.size, int(2 ** np.ceil(np.log2(max(fs_hz, 2.0)))))
    nperseg = int(min(nperseg, x.size))
    import scipy.signal as ss  # (slow to import: only the commands that estimate pay it)

    kw = dict(fs=fs_hz, window=window, nperseg=nperseg)
    f, pxx = ss.welch(x, **kw)
    _, pyy = ss.welch(y, **kw)
    _, pxy = ss.csd(x, y, **kw)  # scipy: E[conj(X)·Y]
    with np.errstate(divide="ignore", invalid="ignore"):
        h = pxy / pxx
        coh = np.abs(pxy) ** 2 / (pxx * pyy)
    return H1Estimate(f, h, coh)


# --------------------------------------------------------------------------- streaming pieces

class WindowMoments:
    """Per-window count, sum and sum of squares of a full-rate input, fed block by block: the
    input side of :func:`sweep_transmissibility` (same windows: window i holds the samples
    ``ceil((t_start + i·W)·fs) … ceil((t_start + (i+1)·W)·fs) − 1``, hop = W)."""

    def __init__(self, fs_hz: float, window_s: float, t_start_s: float = 0.0):
        self.fs_hz, self.window_s, self.t_start_s = float(fs_hz), float(window_s), float(t_start_s)
        self._k = 0
        self.n = np.zeros(0)
        self.s1 = np.zeros(0)
        self.s2 = np.zeros(0)

    def update(self, x) -> None:
        """Feed the next block of the full-rate input (1-D); windows grow as samples arrive."""
        x = np.asarray(x, dtype=float)
        k = self._k + np.arange(x.size)
        self._k += x.size
        i = np.floor((k - self.t_start_s * self.fs_hz + 1e-9) / (self.window_s * self.fs_hz))
        ok = i >= 0
        i = i[ok].astype(np.int64)
        if i.size == 0:
            return
        m = int(i[-1]) + 1
        pad = m - self.n.size
        if pad > 0:
            for name in ("n", "s1", "s2"):
                setattr(self, name, np.concatenate([getattr(self, name), np.zeros(pad)]))
        v = x[ok]
        self.n += np.bincount(i, minlength=self.n.size)
        self.s1 += np.bincount(i, weights=v, minlength=self.n.size)
        self.s2 += np.bincount(i, weights=v * v, minlength=self.n.size)

    def rms(self, detrend: bool = True) -> np.ndarray:
        """RMS of the input in each window.

        Parameters
        ----------
        detrend : bool
            Remove each window's mean first (the RMS of the fluctuation).

        Returns
        -------
        numpy.ndarray
            One RMS per window, in the input's unit (NaN for an empty window).
        """
        with np.errstate(divide="ignore", invalid="ignore"):
            ms = self.s2 / self.n
            if detrend:
                ms = ms - (self.s1 / self.n) ** 2
            return np.sqrt(np.maximum(ms, 0.0))

    def ratio(self, y, fs_y_hz: float, t0_y_s: float, freq_of_t,
              detrend: bool = True) -> SweepTransmissibility:
        """:func:`sweep_transmissibility` of the input fed so far against the output ``y``."""
        y = np.asarray(y, dtype=float)
        t_end = min(self._k / self.fs_hz, t0_y_s + y.size / fs_y_hz)
        w = self.window_s
        n_win = int(np.floor((t_end - self.t_start_s - w) / w + 1e-9)) + 1
        n_win = max(0, min(n_win, self.n.size))
        starts = self.t_start_s + w * np.arange(n_win)
        rin = self.rms(detrend)[:n_win]
        rout = np.empty(n_win)
        for i, ta in enumerate(starts):
            ja = int(np.ceil((ta - t0_y_s) * fs_y_hz - 1e-9))
            jb = int(np.ceil((ta + w - t0_y_s) * fs_y_hz - 1e-9))
            rout[i] = _rms(y[max(ja, 0):jb], detrend)
        t_c = starts + w / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            mag = rout / rin
        return SweepTransmissibility(np.asarray(freq_of_t(t_c), dtype=float), mag, t_c, rin,
                                     rout)


def dc_group_delay_s(sos, fs_hz: float) -> float:
    """Group delay near DC of a low-pass in SOS form (s): −dφ/dω from its response at two
    frequencies far below any pole (the latency of a demodulator's output).  numpy only (the
    sections' poles by ``np.roots``, as ``scipy.signal.sos2zpk`` finds them)."""
    sos = check_sos(sos)
    p = np.concatenate([np.roots(sec[3:]) for sec in sos])
    corner = np.min(np.abs(np.angle(p[np.abs(p) > 0]))) * fs_hz / (2 * np.pi) if p.size else 1.0
    df = 1e-3 * max(corner, 1e-6 * fs_hz)
    h = sos_response(sos, np.array([df, 2 * df]), fs_hz)
    return float(-np.angle(h[1] / h[0]) / (2 * np.pi * df))


def hilbert_fir(fs_hz: float, f_min_hz: float) -> np.ndarray:
    """Odd-length FIR Hilbert transformer (Kaiser-windowed ideal ``2/(πm)`` for odd m, type
    III) whose magnitude is within ~1e-4 of 1 from ``f_min_hz`` to ``fs/2 − f_min_hz``."""
    if not (0 < f_min_hz < fs_hz / 4):
        raise ValueError(f"f_min_hz must be in (0, fs/4), got {f_min_hz}")
    half = int(math.ceil(6.0 * fs_hz / f_min_hz / 2))
    m = np.arange(-half, half + 1)
    h = np.zeros(m.size)
    odd = (m % 2) != 0
    h[odd] = 2.0 / (np.pi * m[odd])
    return h * np.kaiser(m.size, 9.0)


class AnalyticSampler:
    """The analytic signal ``x + i·H{x}`` of a full-rate input, evaluated only at the sample
    indices ``first + j·step`` (j = 0, 1, …), fed block by block.

    The Hilbert part is a centred FIR (:func:`hilbert_fir`), so the value at index k is ready
    once sample ``k + half`` has come; :meth:`update` returns the values that became ready, in
    order, and :meth:`finish` the rest (the input taken as zero after its end and before its
    start).  Memory: one filter length of input.
    """

    def __init__(self, fs_hz: float, f_min_hz: float, first: int, step: int):
        self.h = hilbert_fir(fs_hz, f_min_hz)[::-1].copy()  # as a correlation kernel
        self.half = (self.h.size - 1) // 2
        self.first, self.step = int(first), int(step)
        if self.step < 1:
            raise ValueError("step must be >= 1")
        self._buf = np.zeros(0)
        self._buf0 = max(0, self.first - self.half)  # absolute index of _buf[0]
        self._have = 0  # input samples received (absolute end index)
        self._j = 0  # next output index

    def _ready_until(self, end: int) -> int:
        """Number of outputs j (from 0) whose window ends before absolute index ``end``."""
        # need k + half < end, k = first + j·step
        return max(0, (end - 1 - self.half - self.first) // self.step + 1)

    def _emit(self, j_end: int) -> np.ndarray:
        if j_end <= self._j:
            return np.empty(0, np.complex128)
        k = self.first + self.step * np.arange(self._j, j_end)
        lo = k[0] - self.half
        hi = k[-1] + self.half + 1
        seg = self._window(lo, hi)
        view = np.lib.stride_tricks.sliding_window_view(seg, self.h.size)[::self.step]
        imag = np.empty(k.size)
        rows = max(1, (1 << 20) // self.h.size)  # bounded temporaries (~8 MB)
        for a in range(0, k.size, rows):
            imag[a:a + rows] = view[a:a + rows] @ self.h
        real = seg[k - lo]
        self._j = j_end
        out = np.empty(k.size, np.complex128)
        out.real = real
        out.imag = imag
        # drop input no longer needed
        keep_from = self.first + self.step * self._j - self.half
        if keep_from > self._buf0:
            cut = min(keep_from - self._buf0, self._buf.size)
            self._buf = self._buf[cut:]
            self._buf0 += cut
        return out

    def _window(self, lo: int, hi: int) -> np.ndarray:
        """Input samples lo…hi−1 (absolute), zeros outside what has come."""
        out = np.zeros(hi - lo)
        a, b = max(lo, self._buf0), min(hi, self._buf0 + self._buf.size)
        if b > a:
            out[a - lo:b - lo] = self._buf[a - self._buf0:b - self._buf0]
        return out

    def update(self, x) -> np.ndarray:
        """Feed the next input block; returns the analytic values that became ready."""
        x = np.asarray(x, dtype=float)
        start = self._have
        self._have += x.size
        if start < self._buf0:  # input before the first window's start: not needed
            x = x[min(x.size, self._buf0 - start):]
            start = max(start, self._buf0)
        if start > self._buf0 + self._buf.size:  # (cannot happen: blocks are contiguous)
            raise RuntimeError("gap in the input")
        self._buf = np.concatenate([self._buf, x])
        return self._emit(self._ready_until(self._have))

    def finish(self, n_total: int) -> np.ndarray:
        """The values for all outputs j < ``n_total`` not yet returned (zeros after the end)."""
        return self._emit(max(n_total, self._j))


def window_length_s(f_hz, f_centre_hz: float, rate_hz_s, w_min_s: float = 0.3,
                    span_rel: float = 0.01) -> np.ndarray:
    """Lock-in window at each sweep frequency: the time the sweep takes to cover ``span_rel``
    of f, but at least ``w_min_s`` and long enough for the baseband phase to turn by a whole
    cycle (near the reference frequency the output is nearly DC: ``|ν|·W + rate·W²/8 ≥ 1``)."""
    f = np.asarray(f_hz, dtype=float)
    rate = np.asarray(rate_hz_s, dtype=float)
    nu = np.abs(f - f_centre_hz)
    q = rate / 8.0
    w_psi = (-nu + np.sqrt(nu**2 + 4.0 * q)) / (2.0 * q)  # a whole turn (Hann-weighted fit)
    return np.maximum.reduce([np.full(nu.shape, w_min_s), w_psi, span_rel * f / rate])


def lockin_fit(t_s, y, u, t_centre_s, window_s) -> tuple[np.ndarray, np.ndarray]:
    """Hann-weighted least squares ``y ≈ Re(c·u) + const`` in each window (centre, length);
    returns ``|c|`` and the mean ``|u|`` per window (NaN where the fit is not possible)."""
    mag = np.full(np.shape(t_centre_s), np.nan)
    amp = np.full(np.shape(t_centre_s), np.nan)
    for i, (tc, w) in enumerate(zip(t_centre_s, window_s)):
        a, b = np.searchsorted(t_s, [tc - w / 2, tc + w / 2])
        if b - a < 4:
            continue
        uu = u[a:b]
        scale = float(np.mean(np.abs(uu)))
        if scale == 0:
            continue
        # Hann-weighted: the strong low-frequency part of the output must not leak into a fit
        # at a far baseband frequency (a plain least-squares fit is a rectangular window)
        sw = np.sqrt(np.hanning(b - a + 2)[1:-1])
        X = np.column_stack([uu.real / scale, -uu.imag / scale, np.ones(b - a)]) * sw[:, None]
        coef, _, _, sv = np.linalg.lstsq(X, y[a:b] * sw, rcond=None)
        if sv[-1] < 0.1 * sv[0]:  # cos and sin not separable (e.g. at the output Nyquist rate)
            continue
        mag[i] = math.hypot(coef[0], coef[1]) / scale
        amp[i] = scale
    return mag, amp


def _alias(nu_hz, fs_hz: float) -> np.ndarray:
    """|ν| folded into [0, fs/2] (what a real signal at baseband ν is after sampling at fs)."""
    x = np.mod(np.abs(nu_hz), fs_hz)
    return np.minimum(x, fs_hz - x)


def _nan_like(x) -> np.ndarray:
    return np.full(np.shape(x), np.nan)


@dataclass(frozen=True)
class SweepEstimate:
    """Transmissibility from a sweep, three ways, beside a model (Fig 8).

    Attributes
    ----------
    freq_hz, magnitude, window_s : ndarray
        The lock-in estimate |c| at log-spaced sweep frequencies and its windows.
    model : ndarray
        The model at ``freq_hz`` (NaN without one).
    noise_floor, below_floor : ndarray
        RMS of the lock-in estimate from output noise alone (NaN when no noise PSD was given)
        and the estimates below twice it.
    h1_freq_hz, h1_magnitude, h1_coherence, h1_model : ndarray
        H1 from baseband cross-spectra of u and z, at f = f_centre + ν.
    rms : SweepTransmissibility or None
        The paper's RMS ratio in windows of ``rms_window_s`` (input time axis).
    rms_model : ndarray
        The model at ``rms.freq_hz``.
    f_centre_hz : float
        The demodulation (drive) frequency.
    delay_s : float
        The output latency compensated.
    amplitude : float
        Mean |u| over the estimates (the input amplitude).
    meta : dict
        What the caller wants said with it (axis, where the sweep law came from, …).
    """

    freq_hz: np.ndarray
    magnitude: np.ndarray
    window_s: np.ndarray
    model: np.ndarray
    noise_floor: np.ndarray
    below_floor: np.ndarray
    h1_freq_hz: np.ndarray
    h1_magnitude: np.ndarray
    h1_coherence: np.ndarray
    h1_model: np.ndarray
    rms: SweepTransmissibility | None
    rms_model: np.ndarray
    f_centre_hz: float
    delay_s: float
    amplitude: float
    meta: dict

    def error_db(self, band) -> tuple[np.ndarray, np.ndarray]:
        """Frequencies and 20·log10(estimate / model) of the lock-in estimate in a band."""
        sel = ((self.freq_hz >= band[0]) & (self.freq_hz <= band[1])
               & np.isfinite(self.magnitude) & np.isfinite(self.model))
        return self.freq_hz[sel], 20 * np.log10(self.magnitude[sel] / self.model[sel])

    def h1_error_db(self, band) -> tuple[np.ndarray, np.ndarray]:
        """Frequencies and 20·log10(H1 / model) in a band."""
        sel = (self.h1_freq_hz >= band[0]) & (self.h1_freq_hz <= band[1])
        return self.h1_freq_hz[sel], 20 * np.log10(self.h1_magnitude[sel] / self.h1_model[sel])

    def rms_error_db(self, band, exclude_hz: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Frequencies and 20·log10(RMS ratio / model) in a band, leaving out
        |f − f_centre| < ``exclude_hz`` (where the RMS ratio is biased)."""
        if self.rms is None:
            return np.empty(0), np.empty(0)
        f, m = self.rms.freq_hz, self.rms.magnitude
        sel = ((f >= band[0]) & (f <= band[1]) & (np.abs(f - self.f_centre_hz) >= exclude_hz)
               & np.isfinite(m) & (m > 0) & np.isfinite(self.rms_model))
        return f[sel], 20 * np.log10(m[sel] / self.rms_model[sel])

    def max_abs_error_db(self, band, estimate: str = "lockin", exclude_hz: float = 0.0) -> float:
        """Largest |error| in dB over ``band`` of one estimate (``lockin``, ``rms``, ``h1``);
        NaN when none falls in it."""
        e = {"lockin": lambda: self.error_db(band)[1],
             "h1": lambda: self.h1_error_db(band)[1],
             "rms": lambda: self.rms_error_db(band, exclude_hz)[1]}[estimate]()
        return float(np.max(np.abs(e))) if e.size else float("nan")

    def peak(self, lo_hz: float, hi_hz: float) -> tuple[float, float]:
        """Frequency of the largest lock-in estimate in [lo, hi] and its prominence: the peak
        over the larger of the medians in the 3 Hz at either end of the range."""
        f, m = self.freq_hz, self.magnitude
        sel = (f >= lo_hz) & (f <= hi_hz) & np.isfinite(m)
        if not np.any(sel):
            return float("nan"), float("nan")
        i = np.flatnonzero(sel)[np.argmax(m[sel])]
        left = m[(f >= lo_hz) & (f <= lo_hz + 3) & np.isfinite(m)]
        right = m[(f >= hi_hz - 3) & (f <= hi_hz) & np.isfinite(m)]
        ref = max(np.median(left) if left.size else 0.0, np.median(right) if right.size else 0.0)
        return float(f[i]), float(m[i] / ref) if ref > 0 else float("inf")

    def as_dict(self) -> dict:
        """JSON-ready arrays and scalars (NaN stays NaN: the caller cleans)."""
        out = {"f_centre_hz": self.f_centre_hz, "delay_s": self.delay_s,
               "amplitude": self.amplitude, **self.meta}
        for k in ("freq_hz", "magnitude", "window_s", "model", "noise_floor", "below_floor",
                  "h1_freq_hz", "h1_magnitude", "h1_coherence", "h1_model"):
            out[k] = np.asarray(getattr(self, k)).tolist()
        if self.rms is not None:
            out["rms"] = {"freq_hz": self.rms.freq_hz.tolist(),
                          "magnitude": self.rms.magnitude.tolist(),
                          "t_s": self.rms.t_s.tolist(), "rms_in": self.rms.rms_in.tolist(),
                          "model": np.asarray(self.rms_model).tolist()}
        return out


def sweep_estimate(t_out_s, y, theta, analytic_delayed, *, fs_out_hz: float, f_of_t, t_of_f,
                   f1_hz: float, f2_hz: float, t_start_s: float, duration_s: float,
                   f_centre_hz: float, delay_s: float, z=None, n_points: int = 400,
                   model_of_f=None, noise_psd=None, rms: SweepTransmissibility | None = None,
                   settle_s: float = 0.0, meta: dict | None = None) -> SweepEstimate:
    """The lock-in and H1 sweep estimates (see the module notes) from output-rate series.

    Parameters
    ----------
    t_out_s : ndarray (m,)
        Output instants, on the input's time axis.
    y : ndarray (m,)
        Real output (e.g. Δφ); NaN are taken as 0.
    theta : ndarray (m,)
        Demodulation reference phase at the output instants (rad; a constant offset does not
        matter).
    analytic_delayed : ndarray (m,) complex
        ``analytic(x)(t_out − delay_s)`` (:class:`AnalyticSampler`).
    f_of_t, t_of_f : callable
        The sweep law (input time axis, s ↔ Hz), increasing frequency.
    f1_hz, f2_hz, t_start_s, duration_s : float
        The sweep's range and time span (input axis).
    f_centre_hz : float
        The reference (drive) frequency.
    delay_s : float
        Output latency (e.g. :func:`dc_group_delay_s` of the demodulator's low-pass).
    z : ndarray (m,) complex, optional
        Complex output for H1 (e.g. 2·Y_cor/Y_act); H1 is empty without it.
    model_of_f : callable, optional
        f (Hz) → the model's |T| to compare with.
    noise_psd : (f_hz, psd), optional
        The output's PSD without excitation: gives the noise floor of the lock-in.
    rms : SweepTransmissibility, optional
        The paper's RMS-ratio estimate (e.g. :meth:`WindowMoments.ratio`) to carry along.
    settle_s : float
        Lock-in windows centred before this are left out.
    """
    import scipy.signal as ss

    t_out = np.asarray(t_out_s, dtype=float)
    y = np.where(np.isfinite(y), y, 0.0)
    theta = np.asarray(theta, dtype=float)
    u = np.asarray(analytic_delayed, dtype=np.complex128) * np.exp(-1j * theta)
    u[(t_out - delay_s) < 0] = 0.0
    model_of_f = model_of_f or _nan_like
    # lock-in along the sweep
    f_c = np.geomspace(f1_hz, f2_hz, int(n_points))
    t_sw = np.asarray(t_of_f(f_c), dtype=float) - t_start_s
    eps = 1e-4
    rate = f_c * eps / np.maximum(np.abs(np.asarray(t_of_f(f_c * (1 + eps)), dtype=float)
                                         - (t_sw + t_start_s)), 1e-12)
    w = window_length_s(f_c, f_centre_hz, rate)
    w = np.minimum(w, np.minimum(2 * t_sw, 2 * (duration_s - t_sw)))  # stay inside
    t_c = t_start_s + t_sw + delay_s
    mag, amp = lockin_fit(t_out, y, u, t_c, w)
    mag[t_c < settle_s] = np.nan
    if noise_psd is not None:
        fn, sn = noise_psd
        nu_alias = _alias(f_c - f_centre_hz, fs_out_hz)
        # RMS of |c| from noise alone: noise bandwidth of the Hann-weighted fit is 1.5 / W
        floor = np.sqrt(2.0 * HANN_ENBW * np.interp(nu_alias, fn, sn) / np.maximum(w, 1e-9)) / amp
        below = np.isfinite(mag) & (mag < 2.0 * floor)
    else:
        floor = _nan_like(f_c)
        below = np.zeros(f_c.shape, bool)
    # H1 at baseband over the sweep
    fh = h1 = coh = np.empty(0)
    if z is not None:
        uh = u.copy()
        # Gate u to the times when the sweep is within the output band around f_c: at other
        # times it would alias onto the same baseband frequencies.
        f_now = np.asarray(f_of_t(np.clip(t_out, t_start_s, t_start_s + duration_s)), float)
        uh[~(np.abs(f_now - f_centre_hz) <= 0.49 * fs_out_hz)] = 0.0
        span = (t_out >= t_start_s) & (t_out <= t_start_s + duration_s + 0.5)
        nper = int(min(1024, np.count_nonzero(span)))
        if nper >= 8:
            zz = np.asarray(z)[span]
            pad = np.zeros(nper)  # zeros at both ends: whole segments then cover the sweep
            zz = np.concatenate([pad, np.where(np.isfinite(zz), zz, 0.0), pad])
            uu = np.concatenate([pad, uh[span], pad])
            kw = dict(fs=fs_out_hz, nperseg=nper, return_onesided=False, detrend="constant")
            nu, puu = ss.welch(uu, **kw)
            _, pzz = ss.welch(zz, **kw)
            _, puz = ss.csd(uu, zz, **kw)  # E[conj(U)·Z]
            order = np.argsort(nu)
            nu, puu, pzz, puz = nu[order], puu[order].real, pzz[order].real, puz[order]
            fh = f_centre_hz + nu
            keep = (np.abs(nu) < 0.49 * fs_out_hz) & (fh >= f1_hz) & (fh <= f2_hz) & (puu > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                h1 = np.abs(puz[keep] / puu[keep])
                coh = np.abs(puz[keep]) ** 2 / (puu[keep] * pzz[keep])
            fh = fh[keep]
    rms_model = np.empty(0) if rms is None else np.asarray(model_of_f(rms.freq_hz), float)
    return SweepEstimate(
        freq_hz=f_c, magnitude=mag, window_s=w, model=np.asarray(model_of_f(f_c), float),
        noise_floor=floor, below_floor=below, h1_freq_hz=fh, h1_magnitude=h1,
        h1_coherence=coh, h1_model=np.asarray(model_of_f(fh), float) if fh.size else fh,
        rms=rms, rms_model=rms_model, f_centre_hz=float(f_centre_hz), delay_s=float(delay_s),
        amplitude=float(np.nanmean(amp)) if np.any(np.isfinite(amp)) else float("nan"),
        meta=dict(meta or {}))
