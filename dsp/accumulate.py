"""Streaming accumulators: Welch PSD / CSD, moments (mean, RMS, standard deviation) and the
cumulative RMS of a PSD, fed block by block.

Each accumulator is fed any split of a signal and gives the result of the one-shot function on
the concatenated signal: :class:`StreamingWelch` that of :func:`scipy.signal.welch` /
:func:`scipy.signal.csd` (Hann window, 50 % overlap, constant detrend, ``padded=False``,
``boundary=None``, mean average), :class:`RunningMoments` that of ``np.mean`` / ``np.std`` /
``sqrt(mean(x²))``.  Memory is bounded by one segment (Welch) or a few numbers per channel.
"""

from __future__ import annotations

import numpy as np

from dsp.spectra import cumulative_rms

__all__ = ["StreamingWelch", "RunningMoments"]


def get_window(window, n: int) -> np.ndarray:
    """``scipy.signal.get_window(window, n)``: the periodic window Welch uses.

    The Hann window is numpy's (:func:`numpy.hanning` of ``n + 1`` points, the last dropped:
    scipy's periodic Hann to rounding), so a recording's analysis need not import
    scipy.signal; any other window comes from scipy.

    Raises
    ------
    ValueError
        When ``n`` is not a whole number ≥ 1, for every window and every scipy version (scipy
        before 1.17 returns an empty window for ``n = 0``, 1.17 raises).
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"window length must be a whole number >= 1, got {n!r}")
    n = int(n)
    if isinstance(window, str) and window == "hann":
        return np.ones(1) if n == 1 else np.hanning(n + 1)[:-1]
    import scipy.signal as ss

    return ss.get_window(window, n)


class StreamingWelch:
    """Welch PSD (and cross-spectra) accumulated over blocks.

    Parameters
    ----------
    fs_hz : float
    nperseg : int
        Segment length.  When the whole signal turns out shorter, the result is that of
        ``scipy.signal.welch`` with ``nperseg`` = the signal's length (as
        :func:`dsp.spectra.welch_psd` clamps it).
    n_channels : int
        Channels of the input (``update`` takes shape ``(n_channels, n)``, or ``(n,)`` for one).
    cross : sequence of (i, j)
        Channel pairs whose cross-spectral density ``E[conj(X_i)·X_j]`` is also accumulated.
    onesided : bool
        One-sided spectra (real input only); two-sided in FFT order otherwise.
    window : str
        Any window :func:`scipy.signal.get_window` knows.
    noverlap : int, optional
        Default ``nperseg // 2``.

    Notes
    -----
    State: the samples after the last complete segment's hop (fewer than ``nperseg``), the sums
    of the segment periodograms and their count.
    """

    def __init__(self, fs_hz: float, nperseg: int, *, n_channels: int = 1, cross=(),
                 onesided: bool = True, window: str = "hann", noverlap: int | None = None):
        if not fs_hz > 0:
            raise ValueError(f"fs_hz must be positive, got {fs_hz}")
        self.fs_hz = float(fs_hz)
        self.nperseg = int(nperseg)
        if self.nperseg < 1:
            raise ValueError(f"nperseg must be >= 1, got {nperseg}")
        self.noverlap = self.nperseg // 2 if noverlap is None else int(noverlap)
        if not 0 <= self.noverlap < self.nperseg:
            raise ValueError("noverlap must be in [0, nperseg)")
        self.n_channels = int(n_channels)
        self.cross = tuple((int(i), int(j)) for i, j in cross)
        self.onesided = bool(onesided)
        self.window = window
        self._win = get_window(window, self.nperseg)
        self._buf = None  # (n_channels, m) samples from the next segment's start on
        self._all = []  # every sample while fewer than nperseg have come (short signals)
        self._n_total = 0
        self._sum = None
        self._sum_cross = None
        self._count = 0
        self._squeeze = None

    @property
    def step(self) -> int:
        """Hop between segment starts, samples (``nperseg − noverlap``)."""
        return self.nperseg - self.noverlap

    @property
    def n_samples(self) -> int:
        """Samples fed so far."""
        return self._n_total

    @property
    def segments(self) -> int:
        """Complete segments averaged so far (0 while fewer than ``nperseg`` samples came)."""
        return self._count

    def update(self, x) -> None:
        """Feed the next block, shape ``(n_channels, n)`` or ``(n,)``."""
        x = np.asarray(x)
        if self._squeeze is None:
            self._squeeze = x.ndim == 1
        x2 = x[None, :] if x.ndim == 1 else x
        if x2.ndim != 2 or x2.shape[0] != self.n_channels:
            raise ValueError(f"block of shape {x.shape} for {self.n_channels} channel(s)")
        if x2.shape[1] == 0:
            return
        if self.onesided and np.iscomplexobj(x2):
            raise ValueError("complex input needs onesided=False")
        if self._n_total < self.nperseg:
            self._all.append(x2.copy())
        self._n_total += x2.shape[1]
        buf = x2 if self._buf is None else np.concatenate([self._buf, x2], axis=1)
        m = buf.shape[1]
        if m >= self.nperseg:
            k = 1 + (m - self.nperseg) // self.step
            self._add_segments(buf, k)
            buf = buf[:, k * self.step:]
        self._buf = np.array(buf, copy=True)
        if self._n_total >= self.nperseg:
            self._all = []

    def _spectra(self, seg):
        seg = seg - seg.mean(axis=-1, keepdims=True)  # detrend="constant"
        seg = seg * self._win
        if self.onesided:
            return np.fft.rfft(seg, axis=-1)
        return np.fft.fft(seg, axis=-1)

    def _add_segments(self, buf, k: int) -> None:
        view = np.lib.stride_tricks.sliding_window_view(buf, self.nperseg, axis=1)
        seg = view[:, ::self.step][:, :k]  # (ch, k, nperseg)
        X = self._spectra(seg)
        p = np.sum((np.conj(X) * X).real, axis=1)
        self._sum = p if self._sum is None else self._sum + p
        if self.cross:
            c = np.stack([np.sum(np.conj(X[i]) * X[j], axis=0) for i, j in self.cross])
            self._sum_cross = c if self._sum_cross is None else self._sum_cross + c
        self._count += k

    def _scaled(self, s, nperseg: int, win):
        s = s / (self.fs_hz * np.sum(win**2))
        if self.onesided:
            s = s.copy()
            if nperseg % 2:
                s[..., 1:] *= 2
            else:
                s[..., 1:-1] *= 2
        return s

    def _freqs(self, nperseg: int):
        if self.onesided:
            return np.fft.rfftfreq(nperseg, 1.0 / self.fs_hz)
        return np.fft.fftfreq(nperseg, 1.0 / self.fs_hz)

    def _short(self):
        """The whole (short) signal's Welch estimate with nperseg = its length."""
        x = np.concatenate(self._all, axis=1)
        n = x.shape[1]
        if n < 2:
            raise ValueError("needs at least 2 samples")
        other = StreamingWelch(self.fs_hz, n, n_channels=self.n_channels, cross=self.cross,
                               onesided=self.onesided, window=self.window, noverlap=n // 2)
        other._squeeze = self._squeeze
        other.update(x if not self._squeeze else x[0])
        return other

    def psd(self):
        """``(f_hz, psd)``: psd shape ``(n_channels, nf)`` (``(nf,)`` for 1-D input)."""
        if self._count == 0:
            return self._short().psd()
        p = self._scaled(self._sum / self._count, self.nperseg, self._win)
        return self._freqs(self.nperseg), (p[0] if self._squeeze else p)

    def csd(self, i: int, j: int):
        """``(f_hz, Pij)`` for a pair given in ``cross`` (``scipy.signal.csd(x_i, x_j)``)."""
        if self._count == 0:
            return self._short().csd(i, j)
        k = self.cross.index((i, j))
        return self._freqs(self.nperseg), self._scaled(self._sum_cross[k] / self._count,
                                                       self.nperseg, self._win)

    def cumulative_rms(self):
        """``(f_hz, cumulative RMS)`` of the one-sided PSD (:func:`dsp.spectra.cumulative_rms`)."""
        f, p = self.psd()
        return f, cumulative_rms(f, p)


class RunningMoments:
    """Count, mean, RMS and standard deviation per channel, over blocks (Chan et al.'s
    pairwise update: no loss of precision from summing squares of large means).

    Parameters
    ----------
    n_channels : int
        ``update`` takes ``(n, n_channels)`` samples, or ``(n,)`` for one channel.
    """

    def __init__(self, n_channels: int = 1):
        self.n = 0
        self._mean = np.zeros(n_channels)
        self._m2 = np.zeros(n_channels)
        self._squeeze = None

    def update(self, x) -> None:
        """Feed the next block, shape ``(n, n_channels)`` or ``(n,)``."""
        x = np.asarray(x, dtype=float)
        if self._squeeze is None:
            self._squeeze = x.ndim == 1
        x2 = x[:, None] if x.ndim == 1 else x
        nb = x2.shape[0]
        if nb == 0:
            return
        mb = x2.mean(axis=0)
        m2b = np.sum((x2 - mb) ** 2, axis=0)
        n = self.n + nb
        d = mb - self._mean
        self._mean = self._mean + d * (nb / n)
        self._m2 = self._m2 + m2b + d * d * (self.n * nb / n)
        self.n = n

    def _out(self, v):
        v = np.asarray(v, dtype=float)
        return float(v[0]) if self._squeeze else v

    @property
    def mean(self):
        """Mean per channel (NaN before any sample)."""
        return self._out(self._mean if self.n else np.full_like(self._mean, np.nan))

    @property
    def std(self):
        """Population standard deviation (``np.std``)."""
        return self._out(np.sqrt(self._m2 / self.n) if self.n else np.full_like(self._m2, np.nan))

    @property
    def rms(self):
        """``sqrt(mean(x²))``."""
        if not self.n:
            return self._out(np.full_like(self._m2, np.nan))
        return self._out(np.sqrt(self._mean**2 + self._m2 / self.n))
