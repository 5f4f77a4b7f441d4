"""Streaming, seeded excitation generators: band-limited white noise, PSD-shaped Gaussian noise,
multisine, exponential sweep (Eq 15).

Every generator yields the same samples for any split of the request: ``g.generate(n1)`` then
``g.generate(n2)`` equals ``g.generate(n1 + n2)`` bit for bit, and ``reset()`` starts over.

PSD-shaped noise is made one of two ways (:class:`PsdNoise` ``method``):

- ``"spectral"`` (default): each block is a circular Gaussian process drawn directly in the
  frequency domain — independent complex normals (xoshiro256++ + ziggurat, in numba) scaled by
  sqrt(PSD) on the FFT bins, one inverse real FFT — and consecutive blocks are cross-faded with
  power-complementary sine/cosine ramps (w₁² + w₂² = 1), so the variance is the same at every
  sample.  One inverse FFT and normals only for the bins with power: about a third of the cost of
  filtering white noise.  Frequency resolution fs/N (N the block length, ≥ 32·fs/f_min); inside
  a cross-fade of L samples the correlation at lag τ is scaled by cos(πτ/2L), a smoothing of the
  spectrum by ≈ fs/(4L) (0.6 Hz at 10 kHz) for 1/8 of the time.  A PSD that ends well below
  fs/2 (a floor's, up to a few hundred Hz, at a meter's 10 kHz) is drawn so at fs/r, the
  largest power of two r with its top within 0.8 of fs/(2r), and brought to fs by a polyphase
  FIR (Kaiser-windowed sinc, 32 taps per phase, images ~100 dB down): at 10 kHz and 500 Hz,
  r = 8, a third of the cost of the full-rate blocks.
- ``"fir"``: white Gaussian noise (numpy ``Generator``, ``PCG64`` from the seed) drawn in fixed
  blocks and shaped by a long linear-phase FIR (designed with :func:`scipy.signal.firwin2` from
  the square root of the PSD) applied by overlap-save with carried history; the history is
  pre-filled with noise so that the output is strictly stationary from the first sample.
  Resolution ≈ 4·fs/numtaps.
"""

from __future__ import annotations

import math

import numpy as np

from dsp import _kernels
from dsp.blocks import gaussian_state
from dsp.spectra import interpolate_psd

__all__ = ["PsdNoise", "BandlimitedWhiteNoise", "Multisine", "tone_grid", "ExpSweep", "NormalStream",
           "crest_factor"]


class NormalStream:
    """Seeded standard normals (xoshiro256++ and a ziggurat), taken in pieces of any size.

    What :meth:`take` returns, concatenated, is one fixed sequence however it is cut: the same
    as ``normal_pair`` drawn in turn from ``gaussian_state(seed)`` by a kernel.  With an
    ``executor`` (e.g. a one-thread ``concurrent.futures.ThreadPoolExecutor``) the next block,
    of the size last taken, is drawn on it in the background while the caller works on the
    current one (the kernel releases the GIL); what is drawn ahead and not yet taken waits.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence
    executor : concurrent.futures.Executor, optional
    """

    def __init__(self, seed, executor=None):
        self.seed = seed
        #: Where the next block is drawn ahead (None: drawn when taken).  A block already
        #: being drawn when this is changed is kept for the next take.
        self.executor = executor
        self._pending = None
        self.reset()

    def reset(self) -> None:
        """Back to the start of the sequence (a block drawn ahead is waited for and dropped)."""
        if self._pending is not None:
            self._pending.result()
        self._state = gaussian_state(self.seed)
        self._buf = np.empty(0)
        self._pos = 0
        self._pending = None

    def prefetch(self, n: int) -> None:
        """Start drawing the next ``n`` numbers on the executor now (before the first
        :meth:`take` that needs them; the numbers are the same either way)."""
        n = int(n)
        if (self.executor is not None and self._pending is None and n > 0
                and self._pos == self._buf.shape[0]):
            self._buf, self._pos = np.empty(0), 0
            self._pending = self.executor.submit(self._draw, n)

    def _draw(self, n: int) -> np.ndarray:
        out = np.empty(n + n % 2)  # whole pairs: the sequence does not depend on the cuts
        _kernels.normal_fill(self._state, out)
        return out

    def _refill(self, need: int) -> None:
        if self._pending is not None:
            self._buf, self._pending = self._pending.result(), None
        else:
            self._buf = self._draw(need)
        self._pos = 0

    def take(self, n: int) -> np.ndarray:
        """The next ``n`` normals of the sequence (a new array, or a block drawn for it)."""
        n = int(n)
        if self._pos == self._buf.shape[0] and self._pending is not None:
            self._refill(n)
        if self._pos == 0 and self._buf.shape[0] == n:  # the usual case: a block of this size
            out, self._buf = self._buf, np.empty(0)
        else:
            out = np.empty(n)
            got = 0
            while got < n:
                if self._pos == self._buf.shape[0]:
                    self._refill(n - got)
                m = min(n - got, self._buf.shape[0] - self._pos)
                out[got:got + m] = self._buf[self._pos:self._pos + m]
                got += m
                self._pos += m
        if self.executor is not None and self._pending is None and n > 0:
            if self._pos == self._buf.shape[0]:
                self._buf, self._pos = np.empty(0), 0
                self._pending = self.executor.submit(self._draw, n)  # the next block, ahead
        return out


def crest_factor(x) -> float:
    """max|x| / RMS(x)."""
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x)) / np.sqrt(np.mean(x * x)))


def _check_fs(fs_hz):
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise ValueError(f"fs_hz must be positive and finite, got {fs_hz}")
    return float(fs_hz)


class _FirNoise:
    """Gaussian white noise (unit variance) through FIR ``h``, streamed by overlap-save."""

    def __init__(self, h, seed, block=None):
        import scipy.fft as sfft

        self._fft = sfft
        self.h = np.asarray(h, dtype=float)
        self.seed = seed
        nt = self.h.shape[0]
        self.block = int(block or max(4 * nt, 1 << 16))
        self.nfft = sfft.next_fast_len(self.block + nt - 1, real=True)
        self._H = sfft.rfft(self.h, self.nfft)
        self.reset()

    def reset(self):
        self._rng = np.random.default_rng(self.seed)
        self._hist = self._rng.standard_normal(self.h.shape[0] - 1)
        self._buf = np.empty(0)

    def _next_block(self):
        w = self._rng.standard_normal(self.block)
        seg = np.concatenate([self._hist, w])
        y = self._fft.irfft(self._fft.rfft(seg, self.nfft) * self._H, self.nfft)
        nt1 = self.h.shape[0] - 1
        self._hist = seg[seg.shape[0] - nt1:] if nt1 else np.empty(0)
        return y[nt1:nt1 + self.block]

    def generate(self, n, out):
        """The next ``n`` samples into ``out`` (``n`` checked by :meth:`PsdNoise.generate`)."""
        parts = [self._buf]
        have = self._buf.shape[0]
        while have < n:
            blk = self._next_block()
            parts.append(blk)
            have += blk.shape[0]
        allv = np.concatenate(parts) if len(parts) > 1 else self._buf
        self._buf = allv[n:].copy()
        out[:] = allv[:n]
        return out


class _SpectralNoise:
    """Blocks of circular Gaussian noise drawn in the frequency domain, cross-faded.

    ``amp`` (N/2 + 1,) is the standard deviation of Re and Im of each bin; block ``b`` is
    ``irfft(amp·(z₁ + i·z₂))``, windowed by ``w`` (sine ramp up over the first ``L`` samples,
    cosine ramp down over the last ``L``), and overlap-added with hop ``N − L``.
    """

    def __init__(self, amp, nfft, overlap, seed):
        import scipy.fft as sfft

        self._irfft = sfft.irfft
        self.nfft = int(nfft)
        self.overlap = int(overlap)
        self.hop = self.nfft - self.overlap
        self._idx = np.flatnonzero(amp > 0)
        self._amp = np.ascontiguousarray(amp[self._idx])
        t = (np.arange(self.overlap) + 0.5) / self.overlap
        self._up = np.sin(0.5 * np.pi * t)
        self._down = self._up[::-1].copy()  # = cos ramp: up² + down² = 1 sample by sample
        self.seed = seed
        self.reset()

    def reset(self):
        self._rng = gaussian_state(self.seed)
        self._spec = np.zeros(self.nfft // 2 + 1, np.complex128)
        self._tail = self._block()[self.hop:]  # an earlier block's fade-out: stationary at once
        self._buf = np.empty(0)
        self._pos = 0

    def _block(self):
        _kernels.random_spectrum(self._rng, self._amp, self._idx, self._spec)
        g = self._irfft(self._spec, self.nfft)
        L = self.overlap
        g[:L] *= self._up
        g[self.hop:] *= self._down
        return g

    def _next(self):
        g = self._block()
        L = self.overlap
        g[:L] += self._tail
        self._tail = g[self.hop:]
        return g[:self.hop]

    def generate(self, n, out):
        """The next ``n`` samples into ``out`` (``n`` checked by :meth:`PsdNoise.generate`)."""
        k = 0
        while k < n:
            if self._pos >= self._buf.shape[0]:
                self._buf = self._next()
                self._pos = 0
            m = min(n - k, self._buf.shape[0] - self._pos)
            out[k:k + m] = self._buf[self._pos:self._pos + m]
            self._pos += m
            k += m
        return out


#: Taps per phase of the interpolator (:func:`_interpolator_taps`): with the band edge at 0.8 of
#: the low rate's Nyquist frequency, the images are attenuated by about 100 dB.
INTERP_TAPS_PER_PHASE = 32
#: The band a low-rate block may fill, as a fraction of its Nyquist frequency.
INTERP_BAND = 0.8


def _interpolator_taps(r: int, t_len: int = INTERP_TAPS_PER_PHASE) -> np.ndarray:
    """Polyphase taps (r, t_len) of a Kaiser-windowed sinc low-pass for interpolation by ``r``.

    The prototype has ``r·t_len`` taps, cut-off at the low rate's Nyquist frequency, DC gain
    ``r`` (each phase sums to ~1) and a Kaiser window of β = 10.06 (Kaiser's formula for
    100 dB): the pass band reaches 0.8 and the stop band starts at 1.2 of that Nyquist
    frequency, a transition of 0.2·fs/r.  Row ``p``, column ``t`` is the prototype's tap
    ``r·(t_len − 1 − t) + p`` (reversed: :func:`dsp._kernels.interpolate_fill` runs forward).
    """
    n = r * t_len
    j = np.arange(n) - (n - 1) / 2.0
    h = np.sinc(j / r) * np.kaiser(n, 0.1102 * (100.0 - 8.7))
    h *= r / h.sum()
    return np.ascontiguousarray(h.reshape(t_len, r)[::-1].T)


def _f_top(f, p) -> float:
    """The highest frequency where the PSD (as :func:`dsp.spectra.interpolate_psd` reads it)
    is not zero: the point after the last non-zero one (the PSD falls linearly to it)."""
    last = int(np.flatnonzero(p > 0)[-1])
    return float(f[min(last + 1, f.shape[0] - 1)])


def _interpolation_factor(fs_hz: float, f_top_hz: float, r_max: int = 64) -> int:
    """The largest power of two ``r`` ≤ ``r_max`` whose rate fs/r carries ``f_top_hz`` within
    :data:`INTERP_BAND` of its Nyquist frequency; 1 when even r = 2 does not."""
    r = 1
    while 2 * r <= r_max and f_top_hz <= INTERP_BAND * fs_hz / (4 * r):
        r *= 2
    return r


def _interpolator_gain2(taps: np.ndarray, nfft: int) -> np.ndarray:
    """``|H(f_k)/r|²`` of the interpolator of ``taps`` (:func:`_interpolator_taps`, r rows) at
    the ``nfft//2 + 1`` bins of a low-rate block."""
    r = taps.shape[0]
    h = taps[:, ::-1].T.reshape(-1)  # the prototype, in order
    return np.abs(np.fft.rfft(h, nfft * r)[:nfft // 2 + 1] / r) ** 2


class _Interpolated:
    """A low-rate noise stream (any generator with ``generate``/``reset``) interpolated by
    ``r``: band-limited noise is drawn at fs/r and brought to fs by a polyphase FIR
    of ``taps`` (:func:`_interpolator_taps`).  The filter's history is filled from the stream at reset, so
    the output is stationary from the first sample."""

    def __init__(self, low, taps: np.ndarray):
        self._low = low
        self._taps = taps
        self.r = taps.shape[0]
        self.reset()

    def reset(self):
        self._low.reset()
        t_len = self._taps.shape[1]
        self._hist = self._low.generate(t_len - 1, np.empty(t_len - 1))
        self._left = np.empty(0)  # outputs of the last partial group not yet handed out
        self._pos = 0

    def generate(self, n, out):
        """The next ``n`` samples into ``out`` (``n`` checked by :meth:`PsdNoise.generate`)."""
        k = min(n, self._left.shape[0] - self._pos)
        out[:k] = self._left[self._pos:self._pos + k]
        self._pos += k
        rest = n - k
        if rest == 0:
            return out
        r = self.r
        groups = -(-rest // r)  # low-rate samples consumed
        h = self._hist.shape[0]
        buf = np.empty(h + groups)  # the filter's history, then the new low-rate samples
        buf[:h] = self._hist
        self._low.generate(groups, buf[h:])
        whole = rest // r
        _kernels.interpolate_fill(buf, self._taps, out[k:k + whole * r])
        if whole < groups:  # a partial group: made whole, the rest kept for the next call
            self._left = np.empty(r)
            _kernels.interpolate_fill(buf[whole:], self._taps, self._left)
            self._pos = rest - whole * r
            out[k + whole * r:] = self._left[:self._pos]
        else:
            self._left, self._pos = np.empty(0), 0
        self._hist = buf[groups:]
        return out


def _default_numtaps(fs_hz, f_feature_hz):
    # frequency resolution of a Hann/Hamming-windowed FIR ≈ 4·fs/numtaps: resolve f_feature/2
    nt = int(8.0 * fs_hz / max(f_feature_hz, 1e-9))
    nt = min(max(nt, 255), 2**16 + 1)
    return nt | 1  # odd: type-I linear phase


class PsdNoise:
    """Gaussian noise with a given one-sided PSD.

    Parameters
    ----------
    freq_hz, psd : array_like
        One-sided PSD in units²/Hz (increasing frequencies); interpolated log-log
        (:func:`dsp.spectra.interpolate_psd`), zero outside the given range and above fs/2.
    fs_hz : float
    seed : int or numpy.random.SeedSequence
    numtaps : int, optional
        FIR length (odd).  Default ≈ 8·fs / f_min (f_min the lowest frequency with non-zero
        PSD), clipped to [255, 65537].
    normalize : bool
        Scale so that the output variance equals ∫ psd df exactly (for the FIR: compensates
        the smoothing of the window at sharp edges).
    method : {"spectral", "fir"}
        How the noise is made (see the module notes): cross-faded frequency-domain blocks
        (default, fast) or white noise through an FIR by overlap-save (strictly stationary).
    nfft : int, optional
        Block length of the spectral method at fs (a power of two; the cross-fades are nfft/8
        long).  Default: the PSD is drawn at fs/r (``interpolation``, see the module notes)
        in blocks of the smallest power of two ≥ 32·(fs/r)/f_min, at least 4096/r.

    Attributes
    ----------
    interpolation : int
        The spectral method's r: its blocks are drawn at fs/r and interpolated (1: at fs).

    Notes
    -----
    FIR: unit-variance white noise at fs has PSD 2/fs; the FIR magnitude is sqrt(psd·fs/2).
    Spectral: a bin k of an N-sample block carries variance psd(f_k)·fs/N; with ``irfft``'s
    scaling each of Re, Im of its coefficient then has standard deviation (N/2)·sqrt(psd·fs/N).
    Interpolated, the bins' variances are those at fs/r, and ``normalize`` counts the
    interpolator's gain at each bin (within 1e-5 of 1 in the band).
    """

    def __init__(self, freq_hz, psd, fs_hz: float, seed=0, numtaps: int | None = None,
                 normalize: bool = True, method: str = "spectral", nfft: int | None = None):
        self.fs_hz = _check_fs(fs_hz)
        f = np.asarray(freq_hz, dtype=float)
        p = np.asarray(psd, dtype=float)
        if f.ndim != 1 or f.shape != p.shape or f.shape[0] < 2:
            raise ValueError("freq_hz and psd must be 1-D of equal length >= 2")
        if np.any(~np.isfinite(p)) or np.any(p < 0):
            raise ValueError("psd must be finite and non-negative")
        if np.any(np.diff(f) < 0):
            raise ValueError("freq_hz must be increasing")
        nyq = self.fs_hz / 2
        pos = f[(p > 0)]
        if pos.size == 0 or pos[0] >= nyq:
            raise ValueError("psd is zero everywhere below fs/2")
        f_min = max(pos[0], f[1] - f[0] if f[0] <= 0 else pos[0], self.fs_hz / 2**16)
        if method not in ("spectral", "fir"):
            raise ValueError(f"method must be 'spectral' or 'fir', got {method!r}")
        self.method = method
        self.freq_hz = f
        self.psd = p
        self.interpolation = 1
        if method == "spectral":
            self._init_spectral(f, p, f_min, seed, normalize, nfft)
        else:
            self._init_fir(f, p, f_min, seed, normalize, numtaps)

    def _init_spectral(self, f, p, f_min, seed, normalize, nfft):
        # a band-limited PSD is drawn at fs/r and interpolated (see _Interpolated): r = 1
        # when the PSD reaches above 0.8 of fs/4, or when the block length is given
        r = 1 if nfft is not None else _interpolation_factor(self.fs_hz, _f_top(f, p))
        fs_gen = self.fs_hz / r
        self.interpolation = r
        if nfft is None:
            nfft = max(4096 // r, 1 << int(np.ceil(np.log2(32.0 * fs_gen / f_min))))
            nfft = min(nfft, 1 << 20)
        nfft = int(nfft)
        if nfft < 64 or nfft & (nfft - 1):
            raise ValueError(f"nfft must be a power of two >= 64, got {nfft}")
        self.nfft = nfft
        grid = np.arange(nfft // 2 + 1) * (fs_gen / nfft)
        target = self._on_grid(f, p, grid)
        target[0] = target[-1] = 0.0  # no DC, no Nyquist bin
        if not np.any(target > 0):
            raise ValueError("psd is zero on every FFT bin; give a larger nfft")
        self.target_variance = float(np.trapezoid(self._on_grid(f, p, grid), grid))
        var_bins = target * (fs_gen / nfft)  # variance each bin carries
        # what the interpolator passes of each bin's power (≈ 1 in the band; 1 when r = 1)
        taps = _interpolator_taps(r) if r > 1 else None
        gain2 = _interpolator_gain2(taps, nfft) if r > 1 else 1.0
        if normalize:
            var_bins *= self.target_variance / float(np.sum(var_bins * gain2))
        self._variance = float(np.sum(var_bins * gain2))
        # Re, Im of bin k each with std σ_k: the irfft term (2/N)·Re(X_k e^{iω_k t}) has
        # variance 4σ_k²/N², so σ_k = (N/2)·sqrt(var_k)
        amp = 0.5 * nfft * np.sqrt(var_bins)
        self._gen = _SpectralNoise(amp, nfft, nfft // 8, seed)
        if r > 1:
            self._gen = _Interpolated(self._gen, taps)

    def _init_fir(self, f, p, f_min, seed, normalize, numtaps):
        nyq = self.fs_hz / 2
        self.numtaps = int(numtaps) if numtaps is not None else _default_numtaps(self.fs_hz, f_min)
        if self.numtaps < 3 or self.numtaps % 2 == 0:
            raise ValueError(f"numtaps must be odd and >= 3, got {self.numtaps}")
        nfreqs = 1 + 2 ** int(np.ceil(np.log2(self.numtaps)) + 1)
        grid = np.linspace(0.0, nyq, nfreqs)
        target = self._on_grid(f, p, grid)
        gain = np.sqrt(target * self.fs_hz / 2.0)
        import scipy.signal as ss

        h = ss.firwin2(self.numtaps, grid, gain, nfreqs=nfreqs, fs=self.fs_hz)
        self.target_variance = float(np.trapezoid(target, grid))
        if normalize:
            h *= math.sqrt(self.target_variance / float(np.sum(h * h)))
        self.h = h
        self._variance = float(np.sum(h * h))
        self._gen = _FirNoise(h, seed)

    @staticmethod
    def _on_grid(f, p, grid):
        return interpolate_psd(f, p, grid)

    @property
    def rms(self) -> float:
        """RMS of the output (expected value)."""
        return math.sqrt(self._variance)

    def generate(self, n: int, out: np.ndarray | None = None) -> np.ndarray:
        """The next ``n`` samples (written into ``out``, shape (n,), when given)."""
        n = int(n)
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        return self._gen.generate(n, np.empty(n) if out is None else out)

    process = generate  # the blocks' shape: process(n) → next chunk, reset() → start over

    def reset(self) -> None:
        """Start over: the same seed gives the same samples again."""
        self._gen.reset()


class BandlimitedWhiteNoise(PsdNoise):
    """Gaussian noise with a flat PSD between ``f_lo_hz`` and ``f_hi_hz`` and the given RMS.

    PSD level ``rms² / (f_hi − f_lo)``; see :class:`PsdNoise` for the other parameters.  As a
    test signal it defaults to the strictly stationary FIR method (band edges ≈ 4·fs/numtaps
    wide); ``method="spectral"`` gives edges within fs/nfft.
    """

    def __init__(self, f_lo_hz: float, f_hi_hz: float, rms: float, fs_hz: float, seed=0,
                 numtaps: int | None = None, method: str = "fir"):
        fs_hz = _check_fs(fs_hz)
        if not (0 <= f_lo_hz < f_hi_hz <= fs_hz / 2):
            raise ValueError(f"need 0 <= f_lo_hz < f_hi_hz <= fs_hz/2, got {f_lo_hz}, {f_hi_hz}")
        if not (np.isfinite(rms) and rms >= 0):
            raise ValueError(f"rms must be non-negative, got {rms}")
        self.f_lo_hz, self.f_hi_hz, self.rms_target = float(f_lo_hz), float(f_hi_hz), float(rms)
        level = rms**2 / (f_hi_hz - f_lo_hz)
        f_feature = f_lo_hz if f_lo_hz > 0 else f_hi_hz
        if numtaps is None:
            numtaps = _default_numtaps(fs_hz, min(f_feature, f_hi_hz - f_lo_hz))
        self._band = (float(f_lo_hz), float(f_hi_hz), level)
        super().__init__(np.array([f_lo_hz, f_hi_hz]), np.array([level, level]), fs_hz, seed,
                         numtaps=numtaps, method=method)

    def _on_grid(self, f, p, grid):
        lo, hi, level = self._band
        return np.where((grid >= lo) & (grid <= hi), level, 0.0)


def tone_grid(f_lo_hz: float, f_hi_hz: float, fs_hz: float, df_hz: float):
    """A multisine's tone grid: (period in samples, the spacing it gives exactly, the FFT bins
    of the tones in [f_lo, f_hi])."""
    period = int(round(fs_hz / df_hz))
    df = fs_hz / period
    k = np.arange(int(np.ceil(f_lo_hz / df - 1e-9)), int(np.floor(f_hi_hz / df + 1e-9)) + 1)
    return period, df, k


class Multisine:
    """Periodic multisine: tones at multiples of ``df_hz`` in [f_lo, f_hi], random phases
    improved for a low crest factor, flat (or PSD-shaped) amplitudes, given RMS.

    Parameters
    ----------
    f_lo_hz, f_hi_hz : float
        Band (tones at ``k·df`` inside it).
    rms : float
    fs_hz : float
    seed : int
        Seeds the initial random phases.
    df_hz : float
        Tone spacing; adjusted so that the period ``fs/df`` is an integer number of samples.
    psd : (freq_hz, psd) tuple, optional
        Shape of the amplitude spectrum (tone power ∝ psd(f_k)·df); default flat.
    phases : {"random", "schroeder"} or array_like
        Initial phases: random, Schroeder's, or given (one per tone, rad; e.g. the
        :attr:`phases` of a multisine made before with the same tones: with
        ``crest_iterations=0`` it is made again, bit for bit, without its iterations).
    crest_iterations : int
        Clipping/projection iterations (Van der Ouderaa) to lower the crest factor (random
        phases: ≈5 → ≈1.75 with 40 for a 10–500 Hz band); 0 keeps the initial phases.

    Notes
    -----
    One period is computed once by an inverse FFT (each tone on an exact FFT bin); the output
    repeats it, so ``generate`` is split-invariant and cheap.
    """

    def __init__(self, f_lo_hz: float, f_hi_hz: float, rms: float, fs_hz: float, seed=0,
                 df_hz: float = 0.1, psd=None, phases="random",
                 crest_iterations: int = 40):
        self.fs_hz = _check_fs(fs_hz)
        if not (0 < f_lo_hz <= f_hi_hz < self.fs_hz / 2):
            raise ValueError(f"need 0 < f_lo_hz <= f_hi_hz < fs_hz/2, got {f_lo_hz}, {f_hi_hz}")
        if not (df_hz > 0):
            raise ValueError(f"df_hz must be positive, got {df_hz}")
        if not (np.isfinite(rms) and rms >= 0):
            raise ValueError(f"rms must be non-negative, got {rms}")
        self.period_samples, self.df_hz, k = tone_grid(f_lo_hz, f_hi_hz, self.fs_hz, df_hz)
        if k.size == 0:
            raise ValueError("no tone inside the band; use a smaller df_hz")
        self.freqs_hz = k * self.df_hz
        if psd is None:
            power = np.ones(k.size)
        else:
            power = interpolate_psd(psd[0], psd[1], self.freqs_hz)
            if not np.any(power > 0):
                raise ValueError("psd is zero at every tone")
        self.amplitudes = np.sqrt(2.0 * power / power.sum()) * rms  # Σ A²/2 = rms²
        if not isinstance(phases, str):
            ph = np.array(phases, dtype=float)
            if ph.shape != k.shape or not np.all(np.isfinite(ph)):
                raise ValueError(f"given phases must be {k.size} finite numbers (one per tone), "
                                 f"got shape {ph.shape}")
        elif phases == "random":
            ph = np.random.default_rng(seed).uniform(0, 2 * np.pi, k.size)
        elif phases == "schroeder":
            i = np.arange(1, k.size + 1)
            ph = -np.pi * i * (i - 1) / k.size
        else:
            raise ValueError(f"phases must be 'random', 'schroeder' or an array, got {phases!r}")
        self._k = k
        self.phases = self._lower_crest(ph, int(crest_iterations))
        self._period = self._synth(self.phases)
        self._pos = 0

    def _synth(self, ph):
        import scipy.fft as sfft

        N = self.period_samples
        spec = np.zeros(N // 2 + 1, complex)
        spec[self._k] = self.amplitudes * np.exp(1j * ph) * (N / 2.0)
        return sfft.irfft(spec, N)  # Σ A_k cos(2π f_k t + φ_k)

    def _lower_crest(self, ph, iters):
        # Van der Ouderaa et al. (1988): clip the peaks at 1.4·RMS, keep only the phases of the
        # clipped signal at the tone bins (amplitudes restored), repeat; keep the best.
        if iters <= 0 or self.amplitudes.size < 2:
            return ph
        import scipy.fft as sfft

        x = self._synth(ph)
        lim = 1.4 * np.sqrt(np.mean(x * x))
        best, best_cf = ph, crest_factor(x)
        for _ in range(iters):
            ph = np.angle(sfft.rfft(np.clip(x, -lim, lim))[self._k])
            x = self._synth(ph)
            cf = crest_factor(x)
            if cf < best_cf:
                best, best_cf = ph, cf
        return best

    @property
    def period(self) -> np.ndarray:
        """One period of the signal (copy)."""
        return self._period.copy()

    def generate(self, n: int) -> np.ndarray:
        """The next ``n`` samples, continuing the period where the last call stopped."""
        n = int(n)
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        idx = (self._pos + np.arange(n)) % self.period_samples
        self._pos = (self._pos + n) % self.period_samples
        return self._period[idx]

    def reset(self) -> None:
        """Restart at the first sample of the period."""
        self._pos = 0


class ExpSweep:
    """Exponential sine sweep, Eq 15: ``f(t) = f1·(f2/f1)^(t/T)``,
    ``x(t) = amplitude·sin(φ(t))`` with ``φ(t) = 2π·f1·T/ln(f2/f1)·((f2/f1)^(t/T) − 1)``.

    Parameters
    ----------
    f1_hz, f2_hz : float
        Start and end frequencies (f2 < f1 sweeps down).
    duration_s : float
        T.
    amplitude : float
    fs_hz : float
    hold : {"zero", "continue"}
        After T: output zeros (default) or keep sweeping by the same law.

    Notes
    -----
    Sample k is at ``t = k / fs`` and is computed from k directly, so any split is identical.
    """

    def __init__(self, f1_hz: float, f2_hz: float, duration_s: float, amplitude: float,
                 fs_hz: float, hold: str = "zero"):
        self.fs_hz = _check_fs(fs_hz)
        if not (f1_hz > 0 and f2_hz > 0 and f1_hz != f2_hz):
            raise ValueError(f"need positive, different f1_hz and f2_hz, got {f1_hz}, {f2_hz}")
        if not (duration_s > 0):
            raise ValueError(f"duration_s must be positive, got {duration_s}")
        if hold not in ("zero", "continue"):
            raise ValueError(f"hold must be 'zero' or 'continue', got {hold!r}")
        self.f1_hz, self.f2_hz = float(f1_hz), float(f2_hz)
        self.duration_s, self.amplitude, self.hold = float(duration_s), float(amplitude), hold
        self._L = math.log(self.f2_hz / self.f1_hz)
        self._k = 0

    @property
    def n_samples(self) -> int:
        """Samples in the sweep (``ceil(T·fs)``)."""
        return int(math.ceil(self.duration_s * self.fs_hz))

    def instantaneous_frequency(self, t_s) -> np.ndarray:
        """f(t) of Eq 15 (Hz)."""
        t = np.asarray(t_s, dtype=float)
        return self.f1_hz * np.exp(self._L * t / self.duration_s)

    def phase(self, t_s) -> np.ndarray:
        """φ(t) (rad), so that dφ/dt = 2π·f(t)."""
        t = np.asarray(t_s, dtype=float)
        T = self.duration_s
        return 2 * np.pi * self.f1_hz * T / self._L * np.expm1(self._L * t / T)

    def time_of_frequency(self, f_hz) -> np.ndarray:
        """Inverse of Eq 15: t at which the sweep passes f."""
        return self.duration_s * np.log(np.asarray(f_hz, dtype=float) / self.f1_hz) / self._L

    def generate(self, n: int) -> np.ndarray:
        """The next ``n`` samples of the sweep (Eq 15), continuing where the last call stopped.

        After ``duration_s`` the output is zero (``hold="zero"``) or keeps sweeping by the same law.
        """
        n = int(n)
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        k = self._k + np.arange(n, dtype=np.int64)
        self._k += n
        t = k / self.fs_hz
        x = self.amplitude * np.sin(self.phase(t))
        if self.hold == "zero":
            x[t >= self.duration_s] = 0.0
        return x

    def reset(self) -> None:
        """Restart the sweep at t = 0."""
        self._k = 0
