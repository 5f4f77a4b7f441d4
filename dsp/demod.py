"""Phase demodulation of two channels against a reference phase (Eq 11 in phasor form).

Chain per input sample ``k``::

    X_a = 2·a[k]·e^{-iθ[k]},  X_b = 2·b[k]·e^{-iθ[k]}      (I/Q mixing: A·cos(θ+φ) → A·e^{iφ})
    A, B = LPF(X_a), LPF(X_b)                              (Butterworth SOS on Re and Im,
                                                            then the optional notches)
    every D-th sample: output A, B and Δφ = 2·Im(B / A)    (Eq 11)

Output ``j`` is produced after input sample ``(j+1)·D − 1`` overall (counting across chunks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsp import _kernels
from dsp.filters import chain_sos

__all__ = ["DemodResult", "PhaseDemodulator", "reference_chain", "sos_state_space",
           "decimating_blocks"]


@dataclass(frozen=True)
class DemodResult:
    """Decimated output of the demodulator.

    Attributes
    ----------
    a, b : ndarray of complex128, shape (m,)
        Phasors of the actuation channel ``a`` and the Coriolis channel ``b`` (input units).
    dphi : ndarray, shape (m,)
        ``2·Im(b/a)`` in rad (Eq 11).
    """

    a: np.ndarray
    b: np.ndarray
    dphi: np.ndarray

    def __len__(self) -> int:
        return int(self.dphi.shape[0])


def _check_inputs(a, b, theta):
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape or a.shape != theta.shape:
        raise ValueError(
            f"a, b and theta must be 1-D of equal length, got {a.shape}, {b.shape}, {theta.shape}"
        )
    return a, b, theta


class PhaseDemodulator:
    """Streaming I/Q demodulator + low-pass + decimator + Eq 11, one fused numba kernel per chunk.

    Parameters
    ----------
    fs_hz : float
        Input sample rate.
    cutoff_hz : float
        −3 dB frequency of the Butterworth low-pass (the paper uses 5 Hz).
    order : int
        Butterworth order.
    decimation : int
        Output every ``decimation``-th input sample.
    amp_floor : float
        While |A| is below this (a channel still building up), Δφ divides by the floor instead
        of |A|² so it stays bounded; 0 (default) is plain Eq 11.
    notches_hz : sequence of float
        Second-order notches after the low-pass, at these baseband frequencies (a disturbance
        at ``f₃ ± f`` is mixed to ``f``); none by default (:func:`dsp.filters.chain_sos`).
    notch_q : float
        Quality factor of every notch (bandwidth ``f/notch_q``).

    Notes
    -----
    State (filter state, the mixed samples of the unfinished output group and the decimation
    phase) is carried across :meth:`process` calls; any split of the input gives bit-identical
    output.  The mixer uses its own vectorised sin/cos (within ~1 ulp of libm) and the low-pass
    is evaluated in its state-space form once per output group (exact, dot products): the
    result matches :func:`reference_chain` to ~1e-12 relative, not bit for bit.
    """

    def __init__(self, fs_hz: float, cutoff_hz: float = 5.0, order: int = 4,
                 decimation: int = 100, amp_floor: float = 0.0, notches_hz=(),
                 notch_q: float = 10.0):
        if int(decimation) != decimation or decimation < 1:
            raise ValueError(f"decimation must be a positive integer, got {decimation}")
        self.fs_hz = float(fs_hz)
        self.cutoff_hz = float(cutoff_hz)
        self.order = int(order)
        self.decimation = int(decimation)
        if not amp_floor >= 0:
            raise ValueError(f"amp_floor must be >= 0, got {amp_floor}")
        self.amp_floor = float(amp_floor)
        self.notches_hz = tuple(float(f) for f in notches_hz)
        self.notch_q = float(notch_q)
        self.sos = chain_sos(cutoff_hz, order, fs_hz, self.notches_hz, self.notch_q)
        self._blocks = decimating_blocks(self.sos, self.decimation)
        n_state = self._blocks[3].shape[0]
        self._x = np.zeros((4, n_state))
        self._pend = np.zeros((4, self.decimation))
        # the kernel's scratch space (its contents do not carry over from one chunk to the next)
        self._scratch = (_aligned_empty((4, _kernels.demod_buffer_len(self.decimation))),
                         _aligned_empty((n_state,)), _aligned_empty((4,)))
        self._count = np.zeros(1, dtype=np.int64)
        self.n_in = 0

    @property
    def out_fs_hz(self) -> float:
        """Output sample rate."""
        return self.fs_hz / self.decimation

    def reset(self) -> None:
        """Zero the filter state and restart the decimation count."""
        self._x[...] = 0.0
        self._pend[...] = 0.0
        self._count[0] = 0
        self.n_in = 0

    def n_out_for(self, n: int) -> int:
        """Number of outputs the next ``n`` input samples will produce."""
        c = int(self._count[0])
        return (c + int(n)) // self.decimation

    def process(self, a, b, theta) -> DemodResult:
        """Demodulate the next chunk.

        Parameters
        ----------
        a, b : array_like, shape (n,)
            Actuation and Coriolis channel signals.
        theta : array_like, shape (n,)
            Reference phase in rad (any range; accuracy is best for |θ| < 1e6).

        Returns
        -------
        DemodResult
        """
        a, b, theta = _check_inputs(a, b, theta)
        m = self.n_out_for(a.shape[0])
        out_a = np.empty(m, np.complex128)
        out_b = np.empty(m, np.complex128)
        out_d = np.empty(m)
        got = _kernels.demod_chunk(a, b, theta, *self._blocks, self._x, self._pend, self._count,
                                   out_a, out_b, out_d, *self._scratch,
                                   self.amp_floor * self.amp_floor)
        assert got == m
        self.n_in += a.shape[0]
        return DemodResult(out_a, out_b, out_d)


def _aligned_empty(shape, align: int = 64) -> np.ndarray:
    """``np.empty(shape)`` whose data starts on an ``align``-byte boundary (numpy gives 16).

    The kernel's scratch buffers were once allocated inside it, 64-byte aligned; given from
    here at numpy's alignment the demodulation ran 2.5-5 % slower (its vector loads cross cache
    lines), aligned as fast as before (in-process, 15 interleaved)."""
    n = int(np.prod(shape))
    raw = np.empty(n + align // 8)
    off = (-raw.ctypes.data % align) // 8
    return raw[off:off + n].reshape(shape)


def sos_state_space(sos) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State space (A, B, C, D) of an SOS cascade whose state is the sections' DF-II-transposed
    state ``[z₀, z₁]`` per section, in order.

    A section ``y = b0·v + z₀``, ``z₀ ← b1·v − a1·y + z₁``, ``z₁ ← b2·v − a2·y`` is
    ``A_s = [[−a1, 1], [−a2, 0]]``, ``B_s = [b1 − a1·b0, b2 − a2·b0]``, ``C_s = [1, 0]``,
    ``D_s = b0``; a cascade feeds each section's output to the next.
    """
    sos = np.asarray(sos, dtype=float)
    ns = 2 * sos.shape[0]
    A = np.zeros((ns, ns))
    B = np.zeros(ns)
    C = np.zeros(ns)
    D = 1.0
    for s, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        i = 2 * s
        As = np.array([[-a1, 1.0], [-a2, 0.0]])
        Bs = np.array([b1 - a1 * b0, b2 - a2 * b0])
        # this section's input is the cascade's output so far: C·x + D·v
        A[i:i + 2, :i] = np.outer(Bs, C[:i])
        A[i:i + 2, i:i + 2] = As
        B[i:i + 2] = Bs * D
        C = b0 * C
        C[i] = 1.0
        D = b0 * D
    return A, B, C, D


def decimating_blocks(sos, decimation: int):
    """The matrices of the low-pass evaluated once per ``decimation`` inputs (see
    :func:`dsp._kernels.demod_chunk`): ``h`` (D,), ``G`` (n_state, D), ``C·A^{D−1}``, ``A^D``."""
    # powers in extended precision (x87 long double where numpy has it), rounded once
    A, B, C, Dd = (np.asarray(m, dtype=np.longdouble) for m in sos_state_space(sos))
    D = int(decimation)
    ns = A.shape[0]
    powB = np.empty((D, ns), dtype=np.longdouble)  # A^j·B, j = 0 … D−1
    v = B.copy()
    for j in range(D):
        powB[j] = v
        v = A @ v
    G = powB[::-1].T  # column j: A^{D−1−j}·B
    h = np.empty(D, dtype=np.longdouble)
    h[:D - 1] = powB[D - 2::-1] @ C if D > 1 else h[:0]
    h[D - 1] = Dd
    CA = C.copy()
    AD = np.eye(ns, dtype=np.longdouble)
    for _ in range(D - 1):
        CA = CA @ A
        AD = AD @ A
    AD = AD @ A

    def f64(m):
        return np.ascontiguousarray(m, dtype=np.float64)

    return f64(h), f64(G), f64(CA), f64(AD)


def reference_chain(a, b, theta, fs_hz: float, cutoff_hz: float = 5.0, order: int = 4,
                    decimation: int = 100, notches_hz=(), notch_q: float = 10.0) -> DemodResult:
    """The demodulator in plain numpy + ``scipy.signal.sosfilt`` (one shot, zero initial state).

    Same chain as :class:`PhaseDemodulator`; used by tests and as the benchmark baseline.
    """
    import scipy.signal as ss

    a, b, theta = _check_inputs(a, b, theta)
    sos = chain_sos(cutoff_hz, order, fs_hz, notches_hz, notch_q)
    c = np.cos(theta)
    s = np.sin(theta)
    x = np.stack([2.0 * a * c, -2.0 * a * s, 2.0 * b * c, -2.0 * b * s])
    y = ss.sosfilt(sos, x, axis=-1)[:, decimation - 1::decimation]
    za = y[0] + 1j * y[1]
    zb = y[2] + 1j * y[3]
    return DemodResult(za, zb, 2.0 * (zb / za).imag)
