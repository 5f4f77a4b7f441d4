"""The kernels' Gaussian noise source against scipy's normal distribution."""

import numpy as np
import scipy.stats

from dsp._kernels import normal_fill
from dsp.blocks import gaussian_state


def test_normals_are_standard_normal():
    x = np.empty(400_001)
    normal_fill(gaussian_state(5), x)
    assert abs(np.mean(x)) < 5 / np.sqrt(x.size)
    assert abs(np.var(x) - 1) < 5 * np.sqrt(2 / x.size)
    assert scipy.stats.kstest(x, "norm").pvalue > 1e-3
    # pairs are uncorrelated, neighbours too
    assert abs(np.corrcoef(x[:-1:2], x[1::2])[0, 1]) < 5 / np.sqrt(x.size / 2)
    assert abs(np.corrcoef(x[:-2], x[2:])[0, 1]) < 5 / np.sqrt(x.size)


def test_same_seed_same_stream_split_or_not():
    a = np.empty(1000)
    normal_fill(gaussian_state(1), a)
    s = gaussian_state(1)
    b1, b2 = np.empty(400), np.empty(600)
    normal_fill(s, b1)
    normal_fill(s, b2)
    assert np.array_equal(a, np.r_[b1, b2])
    c = np.empty(1000)
    normal_fill(gaussian_state(2), c)
    assert not np.array_equal(a, c)


def _reference_normals(state, n):
    """xoshiro256++ and Doornik's ZIGNOR written out in Python integers and floats, from their
    definitions (a slow, obviously-correct model of the kernels' sequence)."""
    import math

    from dsp._kernels import _ZIG_R, _ZIG_RTAIL, _ZIG_X

    m = (1 << 64) - 1
    s = [int(v) for v in state]

    def rotl(x, k):
        return ((x << k) | (x >> (64 - k))) & m

    def nxt():
        r = (rotl((s[0] + s[3]) & m, 23) + s[0]) & m
        t = (s[1] << 17) & m
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
        return r

    def u53(r):
        return (r >> 11) * 2.0**-53

    out = []
    while len(out) < n:
        while True:
            r = nxt()
            i = r & 0x7F
            u = 2.0 * u53(r) - 1.0
            if abs(u) < _ZIG_R[i]:
                out.append(u * _ZIG_X[i])
                break
            if i == 0:
                while True:
                    x = math.log((u53(nxt()) * 2.0**53 + 1.0) * 2.0**-53) / _ZIG_RTAIL
                    y = math.log((u53(nxt()) * 2.0**53 + 1.0) * 2.0**-53)
                    if -2.0 * y >= x * x:
                        out.append(x - _ZIG_RTAIL if u < 0 else _ZIG_RTAIL - x)
                        break
                break
            x = u * _ZIG_X[i]
            f0 = math.exp(-0.5 * (_ZIG_X[i] * _ZIG_X[i] - x * x))
            f1 = math.exp(-0.5 * (_ZIG_X[i + 1] * _ZIG_X[i + 1] - x * x))
            if f1 + u53(nxt()) * (f0 - f1) < 1.0:
                out.append(x)
                break
    return np.array(out), np.array(s, dtype=np.uint64)


def test_kernels_draw_the_reference_sequence():
    """normal_fill (state in registers, the ziggurat's rare cases out of line) and
    normal_pair in a kernel (state in its array) give the Python model's numbers bit for bit,
    tails and wedges included, and leave the state where the model does."""
    from numba import njit

    from dsp._kernels import normal_pair

    @njit
    def by_pairs(s, out):
        for k in range(0, out.shape[0], 2):
            out[k], out[k + 1] = normal_pair(s)

    n = 60_000
    ref, ref_state = _reference_normals(gaussian_state(11), n)
    assert np.sum(np.abs(ref) > 3.442619855899) > 10  # the tail was taken
    for fill in (normal_fill, by_pairs):
        s = gaussian_state(11)
        x = np.empty(n)
        fill(s, x)
        assert np.array_equal(x.view(np.uint64), ref.view(np.uint64)), fill
        assert np.array_equal(s, ref_state)
