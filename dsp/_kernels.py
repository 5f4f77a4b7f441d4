"""Numba kernels of :mod:`dsp` (private).

Everything here is small, float64 and stateless: the state lives in arrays owned by the thin
classes in :mod:`dsp.filters`, :mod:`dsp.demod` and :mod:`dsp.blocks`, and is passed in and
updated in place (or returned, for the scalar step functions).

The scalar step functions (:func:`nco_step`, :func:`pi_step`, :func:`onepole_step`,
:func:`sincos`, :func:`normal_pair`) are meant to be called per sample from other numba kernels (e.g. a fused
plant + drive-loop kernel), so they take and return plain floats / small arrays.  Those used
from the meter's kernel are ``inline="always"``: a caller compiled with ``fastmath`` then gets
its own inlined copy, instead of compiling (and leaving in the dispatcher) a fastmath overload
that later plain calls would pick up with different rounding.

Second-order sections use scipy's layout ``sos[s] = [b0, b1, b2, a0, a1, a2]`` with ``a0 == 1``
and the direct form II transposed recursion, in the same operation order as
``scipy.signal.sosfilt``.
"""

from __future__ import annotations

import math

import numpy as np

from dsp.jit import njit

TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------- scalar steps


@njit(cache=True)
def nco_step(phase, freq_hz, dt):
    """Advance a phase accumulator by ``2π·freq_hz·dt``; result wrapped to [0, 2π)."""
    p = phase + TWO_PI * freq_hz * dt
    if p >= TWO_PI or p < 0.0:
        p = p - TWO_PI * math.floor(p / TWO_PI)
        if p >= TWO_PI:  # rounding of a tiny negative p + 2π
            p = 0.0
    return p


@njit(cache=True, inline="always")
def pi_step(state, err, kp, ki, dt, lo, hi):
    """One step of a PI controller with clamping anti-windup.

    ``u = kp·err + I`` with ``I ← I + ki·err·dt``; the integration is skipped (the integrator
    held) when it would push an output that is already saturated further into saturation, and
    the output is clipped to ``[lo, hi]``.

    Returns
    -------
    (out, state)
    """
    inc = ki * err * dt
    i_new = state + inc
    u = kp * err + i_new
    if u > hi:
        if inc > 0.0:
            i_new = state
        u = hi
    elif u < lo:
        if inc < 0.0:
            i_new = state
        u = lo
    return u, i_new


@njit(cache=True, inline="always")
def onepole_step(y, x, alpha):
    """One-pole low-pass ``y ← y + α·(x − y)``."""
    return y + alpha * (x - y)


# --------------------------------------------------------------------------- block kernels


@njit(cache=True)
def sosfilt_chunk(sos, zi, x, y):
    """Filter ``x`` (n, n_channels) into ``y`` (n, n_channels); ``zi`` (n_channels, n_sections, 2)
    is updated in place."""
    n, nch = x.shape
    ns = sos.shape[0]
    for c in range(nch):
        z = zi[c]
        for k in range(n):
            v = x[k, c]
            for s in range(ns):
                w = sos[s, 0] * v + z[s, 0]
                z[s, 0] = sos[s, 1] * v - sos[s, 4] * w + z[s, 1]
                z[s, 1] = sos[s, 2] * v - sos[s, 5] * w
                v = w
            y[k, c] = v


# Fast sin/cos for the mixer: fdlibm's kernels (|r| <= π/4) after a Cody–Waite reduction by
# π/2 in three parts; branch-free, so LLVM vectorises the loop over samples.  Accurate to ~1 ulp
# for |θ| < 1e6 (the NCO phase is wrapped to [0, 2π)).  Pure IEEE arithmetic (no fastmath), so a
# sample gives the same bits whether it falls in the vector body or the scalar remainder.
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(cache=True)
def sincos_array(theta, sin_out, cos_out):
    """``sin_out[k], cos_out[k] = sin(θ_k), cos(θ_k)`` (vectorised; see the note above)."""
    for k in range(theta.shape[0]):
        s, c = sincos(theta[k])
        sin_out[k] = s
        cos_out[k] = c


@njit(cache=True, inline="always")
def sincos(x):
    """``(sin x, cos x)``: fdlibm's kernels after a Cody–Waite reduction (see the note above)."""
    q = math.floor(x * _INVPIO2 + 0.5)
    r = ((x - q * _PIO2_1) - q * _PIO2_2) - q * _PIO2_3
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    q4 = q - 4.0 * math.floor(q * 0.25)  # quadrant 0..3, exact in floating point
    odd = (q4 == 1.0) | (q4 == 3.0)
    s1 = c if odd else s
    c1 = s if odd else c
    s2 = -s1 if q4 >= 2.0 else s1
    c2 = -c1 if ((q4 == 1.0) | (q4 == 2.0)) else c1
    return s2, c2


@njit(cache=True, fastmath={"contract"})
def _mix_into(a, b, theta, k0, m, buf, c0):
    # X = 2·x·e^{-iθ} into buf[:, c0:c0+m], rows Re A, Im A, Re B, Im B.  IEEE arithmetic
    # with fused multiply-adds allowed (no reassociation): a sample gives the same bits in the
    # vector body and in the remainder, and the polynomials cost ~20 % less.
    # (Slices first: indices from range() are known non-negative, so the loop vectorises.)
    av, bv, tv = a[k0:k0 + m], b[k0:k0 + m], theta[k0:k0 + m]
    r0, r1, r2, r3 = buf[0, c0:c0 + m], buf[1, c0:c0 + m], buf[2, c0:c0 + m], buf[3, c0:c0 + m]
    for i in range(m):
        s, c = sincos(tv[i])
        xa = 2.0 * av[i]
        xb = 2.0 * bv[i]
        r0[i] = xa * c
        r1[i] = -(xa * s)
        r2[i] = xb * c
        r3[i] = -(xb * s)


@njit(cache=True, fastmath={"reassoc", "contract"}, inline="always")
def _dot(u, v, n):
    acc = 0.0
    for i in range(n):
        acc += u[i] * v[i]
    return acc


@njit(cache=True, fastmath={"reassoc", "contract"})
def _filter_group(hy, G, CA, AD, x, buf, off, xn, y):
    # one complete group of D mixed samples buf[:, off:off+D]: the low-pass output at its last
    # sample and the state after it, as dot products (always over the same D samples in the
    # same place of the same code, so the order of the sums never depends on chunk cuts)
    ns = AD.shape[0]
    D = hy.shape[0]
    for ch in range(4):
        v = buf[ch, off:off + D]
        xc = x[ch]
        if ns == 4:  # the paper's 4th-order low-pass: the five sums in one pass over v
            y[ch], xn[0], xn[1], xn[2], xn[3] = _dots5(hy, G[0], G[1], G[2], G[3], v, D)
            y[ch] += _dot(CA, xc, ns)
            for r in range(ns):
                xn[r] += _dot(AD[r], xc, ns)
        else:
            y[ch] = _dot(CA, xc, ns) + _dot(hy, v, D)
            for r in range(ns):
                xn[r] = _dot(AD[r], xc, ns) + _dot(G[r], v, D)
        for r in range(ns):
            xc[r] = xn[r]


@njit(cache=True, fastmath={"reassoc", "contract"}, inline="always")
def _dots5(u0, u1, u2, u3, u4, v, n):
    # five dot products with one vector: v is loaded once (faster than five separate sums)
    a0 = a1 = a2 = a3 = a4 = 0.0
    for i in range(n):
        vi = v[i]
        a0 += u0[i] * vi
        a1 += u1[i] * vi
        a2 += u2[i] * vi
        a3 += u3[i] * vi
        a4 += u4[i] * vi
    return a0, a1, a2, a3, a4


_DEMOD_BLOCK = 2048


def demod_buffer_len(decimation: int) -> int:
    """Length of the rows of :func:`demod_chunk`'s ``buf``: whole output groups of about
    ``_DEMOD_BLOCK`` samples, +8 so that its rows are not 4 KiB apart."""
    return max(1, _DEMOD_BLOCK // decimation) * decimation + 8


@njit(cache=True, nogil=True)
def demod_chunk(a, b, theta, hy, G, CA, AD, x, pend, count, out_a, out_b, out_dphi, buf, xn,
                y, amp_floor2=0.0):
    """Fused I/Q mix + low-pass (4 real channels) + decimation + Eq 11.

    Mixing: ``X = 2·x·e^{-iθ}`` so that ``A·cos(θ + φ)`` becomes ``A·e^{iφ}`` after the low-pass.
    The low-pass is the state space (A, B, C, D) of the SOS cascade (its state is the sections'
    DF-II-transposed state), evaluated only where an output is due: with the input samples
    v_0 … v_{D−1} of one output group, ``y = C·A^{D−1}·x + Σ_j h_j·v_j`` (``h_j = C·A^{D−2−j}·B``,
    ``h_{D−1} = D``) and ``x ← A^D·x + Σ_j A^{D−1−j}·B·v_j`` — exact, and plain dot products
    instead of a recursion at the full rate.  The mixed samples of an unfinished group wait in
    ``pend`` (4, D) with their number in ``count[0]``, so any split of the input gives the same
    bits.  ``Δφ = 2·Im(B/A)`` (Eq 11 in phasor form); while |A|² < ``amp_floor2`` (a channel that
    has not built up yet) the division uses the floor instead of |A|², so Δφ stays bounded.

    Internally the chunk is mixed a block of whole groups at a time (mix, then the groups'
    dot products), which keeps both loops tight.  ``buf`` (4, :func:`demod_buffer_len`),
    ``xn`` (n_state,) and ``y`` (4,) are scratch space, given by the caller (the kernel
    allocates nothing per chunk).

    Returns
    -------
    m : int
        Number of outputs written.
    """
    n = a.shape[0]
    D = hy.shape[0]
    groups = (buf.shape[1] - 8) // D  # whole groups (demod_buffer_len)
    c = count[0]
    for ch in range(4):
        for i in range(c):
            buf[ch, i] = pend[ch, i]
    j = 0
    k = 0
    while k < n:
        m = min(groups * D - c, n - k)
        _mix_into(a, b, theta, k, m, buf, c)
        k += m
        c += m
        g = 0
        while (g + 1) * D <= c:
            _filter_group(hy, G, CA, AD, x, buf, g * D, xn, y)
            za = complex(y[0], y[1])
            zb = complex(y[2], y[3])
            out_a[j] = za
            out_b[j] = zb
            a2 = za.real * za.real + za.imag * za.imag
            if a2 >= amp_floor2:
                out_dphi[j] = 2.0 * (zb / za).imag
            else:  # |A| below the floor (start-up): 2·Im(B·Ā)/floor², continuous at it
                out_dphi[j] = 2.0 * (zb * za.conjugate()).imag / amp_floor2
            j += 1
            g += 1
        rest = c - g * D  # an unfinished group moves to the front
        if g > 0:
            for ch in range(4):
                for i in range(rest):
                    buf[ch, i] = buf[ch, g * D + i]
        c = rest
    for ch in range(4):
        for i in range(c):
            pend[ch, i] = buf[ch, i]
    count[0] = c
    return j


@njit(cache=True)
def onepole_chunk(y0, x, alpha, y):
    """Run :func:`onepole_step` over ``x``; returns the last output."""
    v = y0
    for k in range(x.shape[0]):
        v = onepole_step(v, x[k], alpha)
        y[k] = v
    return v


@njit(cache=True)
def nco_chunk(phase0, freq_hz, dt, out):
    """Phases of an NCO: ``out[k]`` is the phase used at sample k; returns the next phase."""
    p = phase0
    for k in range(freq_hz.shape[0]):
        out[k] = p
        p = nco_step(p, freq_hz[k], dt)
    return p


@njit(cache=True)
def pi_chunk(state, err, kp, ki, dt, lo, hi, out):
    """Run :func:`pi_step` over ``err``; returns the final integrator state."""
    st = state
    for k in range(err.shape[0]):
        u, st = pi_step(st, err[k], kp, ki, dt, lo, hi)
        out[k] = u
    return st


# --------------------------------------------------------------------------- Gaussian noise
# xoshiro256++ (Blackman & Vigna) for uniforms and a ziggurat (Doornik's ZIGNOR) for normals: explicit
# state (4 × uint64) that a kernel carries, so noise drawn sample by sample inside another
# kernel is the same for any split of a run into chunks.

_U53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, inline="always")
def _xoshiro(s0, s1, s2, s3):
    """xoshiro256++ on a state held in four variables: (64-bit output, next state)."""
    result = _rotl(s0 + s3, 23) + s0
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return result, s0, s1, s2, s3


@njit(cache=True, inline="always")
def xoshiro_next(s):
    """Next 64-bit output of xoshiro256++; ``s`` (uint64[4]) is updated in place."""
    r, s[0], s[1], s[2], s[3] = _xoshiro(s[0], s[1], s[2], s[3])
    return r


@njit(cache=True, inline="always")
def _u53(r):
    """The high 53 bits of a draw as a float in [0, 1) (through int64: one conversion
    instruction, where a uint64 one takes a branchy sequence on x86-64 without AVX-512)."""
    return float(np.int64(r >> np.uint64(11))) * _U53


def _zig_tables(c=128, r=3.442619855899, v=9.91256303526217e-3):
    """Layer tables of Doornik's ZIGNOR ziggurat (128 layers)."""
    x = np.zeros(c + 1)
    f = math.exp(-0.5 * r * r)
    x[0] = v / f
    x[1] = r
    for i in range(2, c):
        x[i] = math.sqrt(-2.0 * math.log(v / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    return x, x[1:] / x[:-1]


_ZIG_X, _ZIG_R = _zig_tables()
_ZIG_RTAIL = 3.442619855899


@njit(cache=True, inline="always")
def _zig_layer(r):
    """A draw's layer (low 7 bits) and abscissa in (−1, 1) (high 53 bits)."""
    return int(r & np.uint64(0x7F)), 2.0 * _u53(r) - 1.0


@njit(cache=True, nogil=True, inline="never")
def _zig_rest(i, u, s0, s1, s2, s3):
    """The ziggurat after a draw ``(i, u)`` missed its layer's rectangle (~1 % of draws):
    the tail or the wedge test, then new draws until one is accepted.  Out of line, so the
    callers' loop is the rectangle test alone.  Returns (normal, next state)."""
    while True:
        if i == 0:  # tail beyond R (Marsaglia)
            while True:
                a, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
                b, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
                x = math.log((float(np.int64(a >> np.uint64(11))) + 1.0) * _U53) / _ZIG_RTAIL
                y = math.log((float(np.int64(b >> np.uint64(11))) + 1.0) * _U53)
                if -2.0 * y >= x * x:
                    return (x - _ZIG_RTAIL if u < 0 else _ZIG_RTAIL - x), s0, s1, s2, s3
        x = u * _ZIG_X[i]
        f0 = math.exp(-0.5 * (_ZIG_X[i] * _ZIG_X[i] - x * x))
        f1 = math.exp(-0.5 * (_ZIG_X[i + 1] * _ZIG_X[i + 1] - x * x))
        c, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
        if f1 + _u53(c) * (f0 - f1) < 1.0:
            return x, s0, s1, s2, s3
        r, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
        i, u = _zig_layer(r)
        if abs(u) < _ZIG_R[i]:
            return u * _ZIG_X[i], s0, s1, s2, s3


@njit(cache=True, inline="always")
def _normal(s0, s1, s2, s3):
    """One standard normal and the next state (the state in variables: see :func:`normal`)."""
    r, s0, s1, s2, s3 = _xoshiro(s0, s1, s2, s3)
    i, u = _zig_layer(r)
    if abs(u) < _ZIG_R[i]:
        return u * _ZIG_X[i], s0, s1, s2, s3
    return _zig_rest(i, u, s0, s1, s2, s3)


@njit(cache=True, inline="always")
def normal(s):
    """One standard normal variate: Doornik's ZIGNOR ziggurat on xoshiro256++ output.

    The layer comes from the low 7 bits and the abscissa from the high 53 bits of one 64-bit
    draw (independent bits); the rare wedge and tail cases draw more uniforms.
    """
    x, s[0], s[1], s[2], s[3] = _normal(s[0], s[1], s[2], s[3])
    return x


@njit(cache=True, inline="always")
def normal_pair(s):
    """Two independent standard normal variates from the state ``s``."""
    return normal(s), normal(s)


@njit(cache=True, nogil=True)
def normal_fill(s, out):
    """Fill ``out`` (1-D, any length) with standard normals from ``s``: the numbers
    :func:`normal` gives in turn.  The state stays in registers through the loop (stored
    back once), faster than a loop through ``s``."""
    s0, s1, s2, s3 = s[0], s[1], s[2], s[3]
    for k in range(out.shape[0]):
        x, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
        out[k] = x
    s[0] = s0
    s[1] = s1
    s[2] = s2
    s[3] = s3


@njit(cache=True, nogil=True)
def random_spectrum(s, amp, idx, spec):
    """``spec[idx[j]] = amp[j]·(z₁ + i·z₂)`` with fresh standard normals from the state ``s``
    (the bins of a circular Gaussian process; the other bins of ``spec`` are left as they are)."""
    s0, s1, s2, s3 = s[0], s[1], s[2], s[3]  # (in registers, as in normal_fill)
    for j in range(idx.shape[0]):
        a, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
        b, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
        spec[idx[j]] = complex(amp[j] * a, amp[j] * b)
    s[0] = s0
    s[1] = s1
    s[2] = s2
    s[3] = s3


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def interpolate_fill(x, taps, out):
    """Polyphase interpolation by ``R``: ``out[R·m + p] = Σ_t taps[p, t]·x[m + t]`` for the
    ``len(out)`` outputs, a multiple of R (``taps`` (R, T); ``x`` needs ``len(out)/R + T − 1``
    samples).

    Each output is one dot product of length T in the same order wherever it falls, so a
    stream cut anywhere gives the same bits."""
    r = taps.shape[0]
    t_len = taps.shape[1]
    for m in range(out.shape[0] // r):
        for p in range(r):
            acc = 0.0
            for t in range(t_len):
                acc += taps[p, t] * x[m + t]
            out[m * r + p] = acc
