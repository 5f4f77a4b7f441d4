"""Numba kernels of the vibration compensation (private).

State lives in arrays owned by :mod:`vmeter.instrument.compensation`; these functions update
them in place.  The compensation filter is the modal (complex-diagonal) ZOH form of the plant
restricted to the casing inputs (see :mod:`vmeter.instrument._meter_kernels`): per mode a complex
state ``ξ_i`` driven by the measured casing acceleration, and per output channel (y_act, y_cor)
a real weight on ``Re ξ_i`` and one on ``Im ξ_i`` (both quadrature components).  With the
weights ``2·Re c``, ``−2·Im c`` of the model's output matrix this *is* the model's prediction
``y = 2·Re(C W ξ)``; the adaptive kind adapts the same weights online.
"""

from __future__ import annotations

import numpy as np

from dsp.jit import njit

# Adaptation parameter vector layout (float64, owned by the compensator).
A_MU = 0  # normalised step (0: a fixed filter)
A_LEAK = 1  # leakage toward the initial (model) weights, per sample
A_ALPHA = 2  # one-pole coefficient of the regressor power estimates
A_EPS = 3  # power floor, relative to the mean regressor power
A_DECIM = 4  # output decimation (weights written every A_DECIM samples)
A_WARM = 5  # samples of power estimation before the weights move
A_RANGE = 6  # the displacement sensors' range, m: a clipped sample is no linear data
A_HOLD = 7  # samples the weights stay put after a clipped sample (the band-pass's memory)
A_TRACK = 8  # step of the fundamental trackers that repair clipped samples (0: no repair)
A_REF = 9  # 1: the clip repair's vibration estimate is the initial (model) weights', 0: current
A_SIZE = 10

#: Samples between refreshes of the normalised steps (a power of two).
_NORM = 32

# Counter state layout (float64, owned by the compensator).
C_DEC = 0  # samples since the last output (decimation phase, as the meter's)
C_N = 1  # samples processed
C_HOLD = 2  # samples left before the weights may move again (after a clipped sample)
C_SIZE = 3

# Fundamental tracker state layout (float64, owned by the compensator): the compensated s1, s2
# near the drive frequency as ``a·cos θ + b·sin θ`` (i.e. Re(Y·e^{iθ}) with Y = a − i·b, the
# demodulator's convention), learnt from the unclipped samples.
T_A1 = 0
T_B1 = 1
T_A2 = 2
T_B2 = 3
T_SIZE = 4


@njit(cache=True, inline="always")
def _bp_step(sos, z, j, x):
    """One sample of channel ``j`` through second-order sections (DF-II transposed, scipy's
    layout; ``z`` is (channels, sections, 2))."""
    for q in range(sos.shape[0]):
        y = sos[q, 0] * x + z[j, q, 0]
        z[j, q, 0] = sos[q, 1] * x - sos[q, 4] * y + z[j, q, 1]
        z[j, q, 1] = sos[q, 2] * x - sos[q, 5] * y
        x = y
    return x


@njit(cache=True, nogil=True)
def accel_chunk(a, gain, sos, zi, lowpass, noise, sigma, out, hit):
    """The casing accelerometer: ``out = gain·LPF(a) + σ·noise`` per axis; ``hit[j]`` is set
    when axis j's output is not all zero in this chunk (still axes cost the filter nothing).

    Parameters
    ----------
    a : float (N, n_ax)   true casing acceleration of the measured axes
    gain : float          1 + gain error
    sos : float (n_sec, 6)   its low-pass (unused when ``lowpass`` is False)
    zi : float (n_ax, n_sec, 2)   low-pass state, updated in place
    noise : float (N, n_ax)   standard normal samples (unused when ``sigma`` is 0)
    sigma : float         noise standard deviation per sample
    out : float (N, n_ax)   written
    hit : bool (n_ax,)   written
    """
    N, n_ax = a.shape
    for j in range(n_ax):
        hit[j] = False
    for k in range(N):
        for j in range(n_ax):
            v = gain * a[k, j]
            if lowpass:
                v = _bp_step(sos, zi, j, v)
            if sigma > 0.0:
                v += sigma * noise[k, j]
            out[k, j] = v
            if v != 0.0:
                hit[j] = True


@njit(cache=True, fastmath=True, nogil=True)
def compensate_chunk(lr, li, gr, gi, xr, xi, w, w0, wd, active, acc, s1, s2, cos_t, sin_t,
                     bp, zx, zd, ze, pw, pd, prm, cnt, trk, adapt,
                     ya_out, yc_out, p1_out, p2_out, w_out):
    """Predict and subtract the vibration-induced part of s1, s2, sample by sample.

    Per sample k, with the modal regressors Re ξ_i, Im ξ_i taken *before* the state update (as
    the plant: D = 0, Eq 10) and the weights ``w`` rows [y_act·Re, y_act·Im, y_cor·Re, y_cor·Im]:

    * prediction ``ŷ_c = Σ_i w[2c, i]·Re ξ_i + w[2c+1, i]·Im ξ_i`` for c = y_act, y_cor;
    * outputs: measured ``y_act = (s1 − s2)/2``, ``y_cor = (s1 + s2)/2`` (Eq 8–9) minus ŷ;
    * adaptation (``adapt`` and μ > 0): the regressors of the ``active`` modes, the drive
      reference cos θ, sin θ and the measured channels pass the same band-pass around f₃
      (``bp``; only f₃ ± the low-pass reaches Δφ, Fig 6); the band error is
      ``e_c = BP(y_c) − Σ w·BP(x)`` over all regressors (the drive's 70 µm at f₃ is absorbed by
      the drive weights ``wd`` instead of jittering the modal ones; they are not part of the
      prediction), and ``w += μ·e_c·BP(x) / (n_a·(P + ε·P̄)) − leak·(w − w0)``, with P a
      running power of each band-passed regressor and P̄ their mean over the active modes (a
      power-normalised LMS: mode responses of very different size adapt at the same rate);
    * no weight moves while a sensor is at its range ``prm[A_RANGE]`` or within
      ``prm[A_HOLD]`` samples after (a clipped sample is not a linear function of a0);
    * clip repair (``prm[A_TRACK]`` > 0): a sensor at its range reports no usable value, so its
      compensated sample is replaced by the tracked vibration-free fundamental
      ``a·cos θ + b·sin θ`` (``trk``), which an LMS on cos θ, sin θ learns from that sensor's
      compensated, unclipped samples (time constant ≈ 1/(A_TRACK·fs/2)); with ``prm[A_REF]``
      the tracker learns from, and the repair adds back, the initial (model) weights'
      prediction instead of the adapted one (``+ ŷ_ref − ŷ`` at a clipped sample, so the
      repaired sample keeps what the adapted prediction carries off f₃); samples where neither
      sensor clips are computed exactly as without repair (same bits);
    * the ZOH state update ``ξ ← e^{λT}ξ + Σ_a γ_a·acc[k, a]``.

    Every ``prm[A_DECIM]`` samples the weights are written to the next row of ``w_out``, per
    channel ``[Re ξ₁, Im ξ₁, …, Re ξₙ, Im ξₙ, cos θ, sin θ]``.

    Returns
    -------
    int
        Rows of ``w_out`` written.
    """
    n = lr.shape[0]
    N = s1.shape[0]
    n_ax = gr.shape[0]
    nw = 2 * n + 2
    mu = prm[A_MU]
    leak = prm[A_LEAK]
    alpha = prm[A_ALPHA]
    eps = prm[A_EPS]
    decim = int(prm[A_DECIM])
    dec = int(cnt[C_DEC])
    warm = prm[A_WARM]
    n_seen = cnt[C_N]
    hold = cnt[C_HOLD]
    r_m = prm[A_RANGE]
    g_t = prm[A_TRACK]
    do_track = g_t > 0.0
    use_ref = prm[A_REF] > 0.0
    do_adapt = adapt and mu > 0.0
    na = 0
    for i in range(n):
        if active[i]:
            na += 2
    na_all = na + 2
    br = np.zeros(n)  # band-passed regressors
    bi = np.zeros(n)
    bd = np.zeros(2)
    # normalised steps μ/(n_a·(P + ε·P̄)), refreshed every _NORM samples: rows 2, 3 of pw and
    # entries 2, 3 of pd (carried state, so any split of the input gives the same output)
    j_out = 0
    for k in range(N):
        pa = 0.0
        pc = 0.0
        for i in range(n):
            pa += w[0, i] * xr[i] + w[1, i] * xi[i]
            pc += w[2, i] * xr[i] + w[3, i] * xi[i]
        ya = 0.5 * (s1[k] - s2[k])
        yc = 0.5 * (s1[k] + s2[k])
        ya_out[k] = ya - pa
        yc_out[k] = yc - pc
        p1_out[k] = pc + pa
        p2_out[k] = pc - pa
        if do_track:
            c_k = cos_t[k]
            s_k = sin_t[k]
            clip1 = abs(s1[k]) >= r_m
            clip2 = abs(s2[k]) >= r_m
            # reference vibration estimate: the model's weights for the adaptive kind (its own
            # prediction wanders off f3, where the band error does not hold it)
            r1 = p1_out[k]
            r2 = p2_out[k]
            if use_ref:
                qa = 0.0
                qc = 0.0
                for i in range(n):
                    qa += w0[0, i] * xr[i] + w0[1, i] * xi[i]
                    qc += w0[2, i] * xr[i] + w0[3, i] * xi[i]
                r1 = qc + qa
                r2 = qc - qa
            f1 = trk[T_A1] * c_k + trk[T_B1] * s_k
            f2 = trk[T_A2] * c_k + trk[T_B2] * s_k
            v1 = s1[k] - p1_out[k]
            v2 = s2[k] - p2_out[k]
            if clip1:  # the vibration-free fundamental, + where the prediction is off the reference
                v1 = f1 + r1 - p1_out[k]
            else:
                e1 = g_t * (s1[k] - r1 - f1)
                trk[T_A1] += e1 * c_k
                trk[T_B1] += e1 * s_k
            if clip2:
                v2 = f2 + r2 - p2_out[k]
            else:
                e2 = g_t * (s2[k] - r2 - f2)
                trk[T_A2] += e2 * c_k
                trk[T_B2] += e2 * s_k
            if clip1 or clip2:  # Eq 8-9 of the repaired sensors
                ya_out[k] = 0.5 * (v1 - v2)
                yc_out[k] = 0.5 * (v1 + v2)
        if do_adapt:
            pbar = 0.0
            for i in range(n):
                if active[i]:
                    br[i] = _bp_step(bp, zx, 2 * i, xr[i])
                    bi[i] = _bp_step(bp, zx, 2 * i + 1, xi[i])
                    pw[0, i] += alpha * (br[i] * br[i] - pw[0, i])
                    pw[1, i] += alpha * (bi[i] * bi[i] - pw[1, i])
                    pbar += pw[0, i] + pw[1, i]
            pbar /= max(na, 1)
            bd[0] = _bp_step(bp, zd, 0, cos_t[k])
            bd[1] = _bp_step(bp, zd, 1, sin_t[k])
            ea = _bp_step(bp, ze, 0, ya)
            ec = _bp_step(bp, ze, 1, yc)
            for i in range(n):
                if active[i]:
                    ea -= w[0, i] * br[i] + w[1, i] * bi[i]
                    ec -= w[2, i] * br[i] + w[3, i] * bi[i]
            for q in range(2):
                pd[q] += alpha * (bd[q] * bd[q] - pd[q])
                ea -= wd[0, q] * bd[q]
                ec -= wd[1, q] * bd[q]
            n_seen += 1.0
            if (int(n_seen) & (_NORM - 1)) == 1:  # the powers move slowly: refresh the steps
                for i in range(n):
                    pw[2, i] = mu / (na_all * (pw[0, i] + eps * pbar) + 1e-300)
                    pw[3, i] = mu / (na_all * (pw[1, i] + eps * pbar) + 1e-300)
                for q in range(2):
                    pd[2 + q] = mu / (na_all * pd[q] + 1e-300)
            if abs(s1[k]) >= r_m or abs(s2[k]) >= r_m:
                hold = prm[A_HOLD]  # a sensor at its range: the error is not linear in a0
            elif hold > 0.0:
                hold -= 1.0
            if n_seen > warm and hold <= 0.0:  # power estimates built up, no clip nearby
                for i in range(n):
                    if active[i]:
                        gr_ = pw[2, i] * br[i]
                        gi_ = pw[3, i] * bi[i]
                        w[0, i] += gr_ * ea - leak * (w[0, i] - w0[0, i])
                        w[1, i] += gi_ * ea - leak * (w[1, i] - w0[1, i])
                        w[2, i] += gr_ * ec - leak * (w[2, i] - w0[2, i])
                        w[3, i] += gi_ * ec - leak * (w[3, i] - w0[3, i])
                for q in range(2):
                    g = pd[2 + q] * bd[q]
                    wd[0, q] += g * ea
                    wd[1, q] += g * ec
        for i in range(n):
            a_ = lr[i] * xr[i] - li[i] * xi[i]
            b_ = lr[i] * xi[i] + li[i] * xr[i]
            xr[i] = a_
            xi[i] = b_
        for jj in range(n_ax):
            u = acc[k, jj]
            for i in range(n):
                xr[i] += gr[jj, i] * u
                xi[i] += gi[jj, i] * u
        dec += 1
        if dec >= decim:
            dec = 0
            if j_out < w_out.shape[0]:
                for i in range(n):
                    w_out[j_out, 2 * i] = w[0, i]
                    w_out[j_out, 2 * i + 1] = w[1, i]
                    w_out[j_out, nw + 2 * i] = w[2, i]
                    w_out[j_out, nw + 2 * i + 1] = w[3, i]
                for q in range(2):
                    w_out[j_out, 2 * n + q] = wd[0, q]
                    w_out[j_out, nw + 2 * n + q] = wd[1, q]
                j_out += 1
    cnt[C_DEC] = dec
    cnt[C_N] = n_seen
    cnt[C_HOLD] = hold
    return j_out
