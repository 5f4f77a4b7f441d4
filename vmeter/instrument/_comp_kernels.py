"""Numba kernels of the vibration compensation (private).

State lives in arrays owned by :mod:`vmeter.instrument.compensation`; these functions update
them in place.  The compensation filter is the modal (complex-diagonal) ZOH form of the plant
restricted to the casing inputs (see :mod:`vmeter.instrument._kernels`): per mode a complex
state ``ξ_i`` driven by the measured casing acceleration, and per output channel (y_act, y_cor)
a real weight on ``Re ξ_i`` and one on ``Im ξ_i`` (both quadrature components).  With the
weights ``2·Re c``, ``−2·Im c`` of the model's output matrix this *is* the model's prediction
``y = 2·Re(C W ξ)``; the adaptive kind adapts the same weights online.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dsp._kernels import normal_pair, sos_step

# Adaptation parameter vector layout (float64, owned by the compensator).
A_MU = 0  # normalised step (0: a fixed filter)
A_LEAK = 1  # leakage toward the initial (model) weights, per sample
A_ALPHA = 2  # one-pole coefficient of the regressor power estimates
A_EPS = 3  # power floor, relative to the mean regressor power
A_DECIM = 4  # output decimation (weights written every A_DECIM samples)
A_WARM = 5  # samples of power estimation before the weights move
A_SIZE = 6

# Counter state layout (float64, owned by the compensator).
C_DEC = 0  # samples since the last output (decimation phase, as the meter's)
C_N = 1  # samples processed
C_SIZE = 2


@njit(cache=True, nogil=True)
def accel_chunk(a, gain, sos, zi, lowpass, rng, sigma, out):
    """The casing accelerometer: ``out = gain·LPF(a) + σ·n`` per axis (n white, seeded).

    Parameters
    ----------
    a : float (N, n_ax)   true casing acceleration of the measured axes
    gain : float          1 + gain error
    sos : float (n_sec, 6)   its low-pass (unused when ``lowpass`` is False)
    zi : float (n_ax, n_sec, 2)   low-pass state, updated in place
    rng : uint64 (4,)     noise generator state, updated in place
    sigma : float         noise standard deviation per sample
    out : float (N, n_ax)   written
    """
    N, n_ax = a.shape
    for k in range(N):
        for j in range(n_ax):
            v = gain * a[k, j]
            if lowpass:
                v = sos_step(sos, zi[j], v)
            out[k, j] = v
        if sigma > 0.0:
            for j in range(0, n_ax, 2):
                z1, z2 = normal_pair(rng)
                out[k, j] += sigma * z1
                if j + 1 < n_ax:
                    out[k, j + 1] += sigma * z2


@njit(cache=True, fastmath=True, nogil=True)
def compensate_chunk(lr, li, gr, gi, xr, xi, w, w0, active, acc, s1, s2, theta,
                     bp, zx, ze, pw, prm, cnt, adapt,
                     ya_out, yc_out, p1_out, p2_out, w_out):
    """Predict and subtract the vibration-induced part of s1, s2, sample by sample.

    Per sample k, with the regressors x = [Re ξ, Im ξ (per mode, interleaved), cos θ, sin θ]
    taken *before* the state update (as the plant: D = 0, Eq 10):

    * prediction ``ŷ_c = Σ_{j < 2n} w[c, j]·x_j`` for c = y_act, y_cor (the drive regressors
      cos θ, sin θ are not part of the prediction);
    * outputs: measured ``y_act = (s1 − s2)/2``, ``y_cor = (s1 + s2)/2`` (Eq 8–9) minus ŷ;
    * adaptation (``adapt`` and μ > 0): the regressors and the measured channels pass the same
      band-pass around f₃ (``bp``; only f₃ ± a few Hz reaches Δφ, Fig 6), the band error is
      ``e_c = BP(y_c) − Σ_j w[c, j]·BP(x_j)`` over *all* regressors (the drive's 70 µm at f₃ is
      absorbed by the cos θ / sin θ weights instead of jittering the modal ones), and
      ``w[c, j] += μ·e_c·BP(x_j) / (n_w·(P_j + ε·P̄)) − leak·(w[c, j] − w0[c, j])`` with P_j a
      running power of BP(x_j) (a power-normalised LMS: per regressor, so mode responses of
      very different size adapt at the same rate);
    * the ZOH state update ``ξ ← e^{λT}ξ + Σ_a γ_a·acc[k, a]``.

    Every ``prm[A_DECIM]`` samples the weights are written to the next row of ``w_out``.

    Returns
    -------
    int
        Rows of ``w_out`` written.
    """
    n = lr.shape[0]
    N = s1.shape[0]
    n_ax = gr.shape[0]
    nw = w.shape[1]
    nm2 = 2 * n
    mu = prm[A_MU]
    leak = prm[A_LEAK]
    alpha = prm[A_ALPHA]
    eps = prm[A_EPS]
    decim = int(prm[A_DECIM])
    dec = int(cnt[C_DEC])
    warm = prm[A_WARM]
    n_seen = cnt[C_N]
    do_adapt = adapt and mu > 0.0
    x = np.empty(nw)  # regressors
    xb = np.zeros(nw)  # band-passed regressors
    j_out = 0
    for k in range(N):
        for i in range(n):
            x[2 * i] = xr[i]
            x[2 * i + 1] = xi[i]
        c, s = math.cos(theta[k]), math.sin(theta[k])
        x[nm2] = c
        x[nm2 + 1] = s
        pa = 0.0
        pc = 0.0
        for j in range(nm2):
            pa += w[0, j] * x[j]
            pc += w[1, j] * x[j]
        ya = 0.5 * (s1[k] - s2[k])
        yc = 0.5 * (s1[k] + s2[k])
        ya_out[k] = ya - pa
        yc_out[k] = yc - pc
        p1_out[k] = pc + pa
        p2_out[k] = pc - pa
        if do_adapt:
            pbar = 0.0
            na = 0
            for j in range(nw):
                if not active[j]:
                    continue
                xb[j] = sos_step(bp, zx[j], x[j])
                pw[j] += alpha * (xb[j] * xb[j] - pw[j])
                if active[j]:
                    na += 1
                    if j < nm2:  # the modal regressors' mean power (not the drive's)
                        pbar += pw[j]
            pbar = pbar / max(na - 2, 1)
            ea = sos_step(bp, ze[0], ya)
            ec = sos_step(bp, ze[1], yc)
            for j in range(nw):
                if active[j]:
                    ea -= w[0, j] * xb[j]
                    ec -= w[1, j] * xb[j]
            n_seen += 1.0
            if n_seen <= warm:  # the power estimates are still building up
                na = 0
            for j in range(nw):
                if na > 0 and active[j]:
                    g = mu * xb[j] / (na * (pw[j] + eps * pbar) + 1e-300)
                    w[0, j] += g * ea - leak * (w[0, j] - w0[0, j])
                    w[1, j] += g * ec - leak * (w[1, j] - w0[1, j])
        for i in range(n):
            a_ = lr[i] * xr[i] - li[i] * xi[i]
            b_ = lr[i] * xi[i] + li[i] * xr[i]
            for jj in range(n_ax):
                u = acc[k, jj]
                a_ += gr[jj, i] * u
                b_ += gi[jj, i] * u
            xr[i] = a_
            xi[i] = b_
        dec += 1
        if dec >= decim:
            dec = 0
            if j_out < w_out.shape[0]:
                for j in range(nw):
                    w_out[j_out, j] = w[0, j]
                    w_out[j_out, nw + j] = w[1, j]
                j_out += 1
    cnt[C_DEC] = dec
    cnt[C_N] = n_seen
    return j_out
