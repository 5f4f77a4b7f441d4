"""Streaming rational resampling: :func:`scipy.signal.resample_poly` fed block by block.

:class:`StreamingResampler` uses the same filter (``firwin(2·10·max(up, down) + 1, 1/max,
window=("kaiser", 5))·up``), the same zero padding at both ends and the same output alignment
as ``resample_poly(x, up, down)`` on the whole signal, so the outputs agree to rounding; memory
is one filter length of input.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["StreamingResampler"]


class StreamingResampler:
    """Resample by ``up / down`` (reduced by their gcd) along the first axis, block by block.

    Parameters
    ----------
    up, down : int
    n_channels : int
        Columns of the input (``update`` takes ``(n, n_channels)``, or ``(n,)`` for one).
    """

    def __init__(self, up: int, down: int, n_channels: int = 1, window=("kaiser", 5.0)):
        up, down = int(up), int(down)
        if up < 1 or down < 1:
            raise ValueError("up and down must be positive integers")
        g = math.gcd(up, down)
        self.up, self.down = up // g, down // g
        import scipy.signal as ss  # (slow to import: only a run that resamples pays it)

        max_rate = max(self.up, self.down)
        half_len = 10 * max_rate
        h = ss.firwin(2 * half_len + 1, 1.0 / max_rate, window=window) * self.up
        n_pre_pad = self.down - half_len % self.down
        self.h = np.concatenate([np.zeros(n_pre_pad), h])
        self._pre = (half_len + n_pre_pad) // self.down
        self.n_channels = int(n_channels)
        self._buf = np.zeros((0, self.n_channels))
        self._buf0 = 0  # input index of _buf[0]
        self._n_in = 0
        self._m = 0  # next output index
        self._squeeze = None

    def _k_hi(self, m):
        return ((m + self._pre) * self.down) // self.up

    def _k_lo(self, m: int) -> int:
        """First input index output ``m`` needs, floored to a multiple of ``down`` (then the
        output grid of ``upfirdn`` over the input from there lines up with ours)."""
        k = max(0, -(-((m + self._pre) * self.down - self.h.size + 1) // self.up))
        return (k // self.down) * self.down

    def _compute(self, m_end: int, n_known: int) -> np.ndarray:
        n = m_end - self._m
        if n > 0:
            k0 = max(self._k_lo(self._m), self._buf0)
            seg = self._buf[k0 - self._buf0:n_known - self._buf0]
            # upfirdn over the input from k0: its output i is ours i + k0·up/down − pre
            i0 = self._m + self._pre - k0 * self.up // self.down
            if seg.shape[0]:
                import scipy.signal as ss  # (imported by __init__ already)

                y = ss.upfirdn(self.h, seg, self.up, self.down, axis=0)
            else:
                y = np.zeros((0, self.n_channels))
            out = np.zeros((n, self.n_channels))
            got = y[i0:i0 + n]
            out[:got.shape[0]] = got
        else:
            out = np.zeros((0, self.n_channels))
        self._m = m_end
        # keep the input the next output can need
        k_lo = self._k_lo(self._m)
        if k_lo > self._buf0:
            cut = min(k_lo - self._buf0, self._buf.shape[0])
            self._buf = self._buf[cut:]
            self._buf0 += cut
        return out[:, 0] if self._squeeze else out

    def update(self, x) -> np.ndarray:
        """Feed the next block; returns the output samples that became ready."""
        x = np.asarray(x, dtype=float)
        if self._squeeze is None:
            self._squeeze = x.ndim == 1
        x2 = x[:, None] if x.ndim == 1 else x
        self._buf = np.concatenate([self._buf, x2])
        self._n_in += x2.shape[0]
        # output m is ready once its last input, k_hi(m), has come
        m_end = max(self._m, (self._n_in * self.up - 1) // self.down - self._pre + 1)
        m_end = max(self._m, min(m_end, self.n_out(self._n_in)))
        while m_end > self._m and self._k_hi(m_end - 1) >= self._n_in:
            m_end -= 1
        return self._compute(m_end, self._n_in)

    def n_out(self, n_in: int) -> int:
        """Output length of ``resample_poly`` for ``n_in`` input samples."""
        n = n_in * self.up
        return n // self.down + bool(n % self.down)

    def finish(self) -> np.ndarray:
        """The remaining outputs (the input taken as zero after its end)."""
        return self._compute(self.n_out(self._n_in), self._n_in)
