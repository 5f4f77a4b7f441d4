"""Numba kernels of the instrument (private).

The discrete plant is kept in complex-diagonal modal form: with ``A = W Λ W⁻¹`` the exact
zero-order-hold step is ``ξ[k+1] = e^{ΛT} ξ[k] + Λ⁻¹(e^{ΛT} − 1) W⁻¹B u[k]``.  A real system's
eigenvalues come in conjugate pairs, so only the half with Im λ > 0 is stored and outputs are
``y = 2·Re(C W_h ξ_h)``.  State lives in arrays owned by :mod:`vmeter.instrument.plant` and
:mod:`vmeter.instrument.meter`; these functions update them in place.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dsp._kernels import _sincos, normal_pair, onepole_step, pi_step

TWO_PI = 2.0 * math.pi

# Drive-loop state vector layout (float64 array, owned by the meter).
D_THETA = 0  # NCO phase, rad, in [0, 2π)
D_FREQ = 1  # NCO frequency, Hz
D_GAIN = 2  # actuator moment amplitude, N·m
D_PRE = 3  # phase detector, real part
D_PIM = 4  # phase detector, imaginary part
D_IPH = 5  # phase PI integrator (Hz)
D_IAMP = 6  # amplitude PI integrator (normalised gain)
D_PRE2 = 11  # second detector stage, real part
D_PIM2 = 12  # second detector stage, imaginary part
D_LOCKED = 7  # 1.0 when locked
D_LOCKCNT = 8  # control ticks the lock condition has held / failed
D_CTRL = 9  # samples since the last control tick
D_DEC = 10  # samples since the last output (decimation phase)
D_COS = 13  # NCO phasor cos θ (rotated sample by sample, re-anchored each tick)
D_SIN = 14  # NCO phasor sin θ
D_RCOS = 15  # per-sample rotation cos(2πf·T)
D_RSIN = 16  # per-sample rotation sin(2πf·T)
D_AREF = 17  # amplitude set point after its prefilter (soft start)
D_SIZE = 18

# Drive-loop parameter vector layout.
P_F0 = 0  # centre frequency, Hz
P_FSPAN = 1  # allowed frequency excursion, Hz
P_AMP = 2  # |y_act| set point, m
P_GREF = 3  # gain that gives the set point at resonance, N·m
P_GMAX = 4  # largest gain (normalised units)
P_KPF = 5  # phase → frequency proportional gain, Hz/rad
P_KIF = 6  # phase → frequency integral gain, Hz/(rad·s)
P_KPA = 7  # amplitude proportional gain (normalised)
P_KIA = 8  # amplitude integral gain (normalised / s)
P_ALPHA = 9  # detector one-pole coefficient
P_CTRL = 10  # control decimation (samples per tick)
P_LOCK_PH = 11  # lock: |phase error| below this, rad
P_LOCK_AMP = 12  # lock: |amplitude error| below this, relative
P_LOCK_TICKS = 13  # ticks the condition must hold to lock / fail to unlock
P_PHCOMP = 14  # phase compensation of the ZOH half-sample delay, rad per Hz
P_AREF = 15  # set-point prefilter coefficient per control tick (cancels the PI zero)
P_LOCK_LOOSE = 16  # lock is lost beyond this multiple of the lock tolerances
P_SIZE = 17


@njit(cache=True, inline="always")
def _clip(x, r):
    """``x`` limited to ±r, and whether it was."""
    if x > r:
        return r, True
    if x < -r:
        return -r, True
    return x, False


@njit(cache=True, inline="always")
def _wrap_pi(x):
    return x - TWO_PI * math.floor((x + math.pi) / TWO_PI)


@njit(cache=True, fastmath=True, nogil=True)
def plant_open_loop(lr, li, gr, gi, cr, ci, xr, xi, u, y):
    """Open-loop run of the discrete modal plant (complex state split into Re/Im arrays).

    Parameters
    ----------
    lr, li : float (n,)   Re, Im of e^{λT}
    gr, gi : float (n, n_in)   Re, Im of Λ⁻¹(e^{ΛT} − 1) W⁻¹ B (half set)
    cr, ci : float (n_out, n)   Re, Im of C W (half set)
    xr, xi : float (n,)   state, updated in place
    u : float (N, n_in)   inputs
    y : float (N, n_out)   outputs ``2·Re(C W ξ)``, written
    """
    n = lr.shape[0]
    n_in = gr.shape[1]
    n_out = cr.shape[0]
    for k in range(u.shape[0]):
        for o in range(n_out):
            acc = 0.0
            for i in range(n):
                acc += cr[o, i] * xr[i] - ci[o, i] * xi[i]
            y[k, o] = 2.0 * acc
        for i in range(n):
            a = lr[i] * xr[i] - li[i] * xi[i]
            b = lr[i] * xi[i] + li[i] * xr[i]
            for j in range(n_in):
                a += gr[i, j] * u[k, j]
                b += gi[i, j] * u[k, j]
            xr[i] = a
            xi[i] = b


@njit(cache=True, fastmath=True, nogil=True)
def meter_chunk(lr, li, gr, gi, car, cai, ccr, cci, c_z, xr, xi, a0, gar, gai, rng,
                noise_sigma, range_m, k2, k3, st, prm, dt, decim,
                s1_out, s2_out, ya_out, yc_out, m_out, theta_out,
                o_freq, o_gain, o_lock, o_z, events):
    """Plant + sensors + gain-controlled drive loop, sample by sample, for one chunk.

    Per sample k: outputs from the state (D = 0, Eq 10: y = 2·Re(C W_h ξ)), sensor noise and
    range, the drive's phase detector on the measured y_act = (s1 − s2)/2, the actuator moment
    ``M_act = g·cos θ``, the exact ZOH state update ``ξ ← e^{λT}ξ + γ_act·M_act + Σ_j γ_j·a0[k, j]``
    over the casing axes that move in this chunk (``a0`` holds just those columns and ``gar``,
    ``gai`` their rows of the input matrix; projected here, sample by sample: a precomputed
    (N, n) projection costs more memory traffic than the whole update), and the NCO advance (a unit phasor rotated by
    e^{i·2πf·T}, re-anchored to θ at each control tick).  Every ``prm[P_CTRL]`` samples the
    control tick runs the two PI loops: phase of y_act → NCO frequency (lock at −90°, the ω₃ of
    Eq 12), |y_act| → gain.  The complex state is split into real and imaginary arrays.

    Returns
    -------
    (n_outputs_written, n_events, n_saturated)
    """
    n = lr.shape[0]
    N = s1_out.shape[0]
    n_ax = gar.shape[0]
    ctrl_n = int(prm[P_CTRL])
    t_ctrl = ctrl_n * dt
    alpha = prm[P_ALPHA]
    amp_set = prm[P_AMP]
    j = 0
    ne = 0
    nsat = 0
    theta = st[D_THETA]
    freq = st[D_FREQ]
    gain = st[D_GAIN]
    pre = st[D_PRE]
    pim = st[D_PIM]
    pre1 = st[D_PRE2]
    pim1 = st[D_PIM2]
    cnt = int(st[D_CTRL])
    dec = int(st[D_DEC])
    c = st[D_COS]
    s = st[D_SIN]
    rc = st[D_RCOS]
    rs = st[D_RSIN]
    for k in range(N):
        ya = 0.0
        yc = 0.0
        for i in range(n):
            ya += car[i] * xr[i] - cai[i] * xi[i]
            yc += ccr[i] * xr[i] - cci[i] * xi[i]
        ya *= 2.0
        yc *= 2.0
        s1 = yc + ya
        s2 = yc - ya
        if noise_sigma > 0.0:  # white sensor noise (seeded, carried state: split-invariant)
            z1, z2 = normal_pair(rng)
            s1 += noise_sigma * z1
            s2 += noise_sigma * z2
        if k2 != 0.0 or k3 != 0.0:  # the sensors' characteristic s + k2·s² + k3·s³
            s1 = s1 + (k2 + k3 * s1) * s1 * s1
            s2 = s2 + (k2 + k3 * s2) * s2 * s2
        s1, sat1 = _clip(s1, range_m)  # the sensors' finite range
        s2, sat2 = _clip(s2, range_m)
        if sat1 or sat2:
            if nsat == 0 and ne < events.shape[0]:
                events[ne, 0] = k
                events[ne, 1] = 0.0  # saturation
                ne += 1
            nsat += 1
        s1_out[k] = s1
        s2_out[k] = s2
        yam = 0.5 * (s1 - s2)  # measured y_act (Eq 8)
        ya_out[k] = yam
        yc_out[k] = 0.5 * (s1 + s2)  # measured y_cor (Eq 9)
        theta_out[k] = theta
        # phase detector: 2·y_act·e^{−iθ} through two one-pole stages
        pre1 = onepole_step(pre1, 2.0 * yam * c, alpha)
        pim1 = onepole_step(pim1, -2.0 * yam * s, alpha)
        pre = onepole_step(pre, pre1, alpha)
        pim = onepole_step(pim, pim1, alpha)
        mact = gain * c
        m_out[k] = mact
        for i in range(n):
            a = lr[i] * xr[i] - li[i] * xi[i] + gr[i] * mact
            b = lr[i] * xi[i] + li[i] * xr[i] + gi[i] * mact
            xr[i] = a
            xi[i] = b
        for jj in range(n_ax):
            acc_ = a0[k, jj]
            for i in range(n):
                xr[i] += gar[jj, i] * acc_
                xi[i] += gai[jj, i] * acc_
        theta += TWO_PI * freq * dt
        if theta >= TWO_PI:
            theta -= TWO_PI
        cn = c * rc - s * rs
        s = s * rc + c * rs
        c = cn
        cnt += 1
        if cnt >= ctrl_n:
            cnt = 0
            amp = math.sqrt(pre * pre + pim * pim)
            # lock point: y_act lags the drive by 90°
            ph_err = _wrap_pi(math.atan2(pim, pre) + 0.5 * math.pi + prm[P_PHCOMP] * freq)
            amp_err = (amp_set - amp) / amp_set
            # the set point reaches the PI through a one-pole prefilter on the PI's zero, so a
            # step of the set point (start-up) gives no overshoot
            st[D_AREF] += prm[P_AREF] * (amp_set - st[D_AREF])
            ref_err = (st[D_AREF] - amp) / amp_set
            if amp > 0.1 * amp_set:
                df, st[D_IPH] = pi_step(st[D_IPH], ph_err, prm[P_KPF], prm[P_KIF], t_ctrl,
                                        -prm[P_FSPAN], prm[P_FSPAN])
                freq = prm[P_F0] + df
            g, st[D_IAMP] = pi_step(st[D_IAMP], ref_err, prm[P_KPA], prm[P_KIA], t_ctrl,
                                    0.0, prm[P_GMAX])
            gain = prm[P_GREF] * g
            s, c = _sincos(theta)
            rs, rc = _sincos(TWO_PI * freq * dt)
            # hysteresis: lock is acquired within the tolerances and lost only beyond
            # P_LOCK_LOOSE times them (a shaken casing perturbs the detector)
            if st[D_LOCKED] > 0.5:
                loose = prm[P_LOCK_LOOSE]
                ok = abs(ph_err) < loose * prm[P_LOCK_PH] and abs(amp_err) < loose * prm[P_LOCK_AMP]
            else:
                ok = abs(ph_err) < prm[P_LOCK_PH] and abs(amp_err) < prm[P_LOCK_AMP]
            # the lock state flips after the opposite condition held for P_LOCK_TICKS ticks
            locked = st[D_LOCKED] > 0.5
            if ok == locked:
                st[D_LOCKCNT] = 0.0
            else:
                st[D_LOCKCNT] += 1.0
                if st[D_LOCKCNT] >= prm[P_LOCK_TICKS]:
                    st[D_LOCKED] = 0.0 if locked else 1.0
                    st[D_LOCKCNT] = 0.0
                    if ne < events.shape[0]:
                        events[ne, 0] = k
                        events[ne, 1] = 1.0 if locked else 2.0  # lock lost / acquired
                        ne += 1
        dec += 1
        if dec >= decim:
            dec = 0
            o_freq[j] = freq
            o_gain[j] = gain
            o_lock[j] = st[D_LOCKED] > 0.5
            for m in range(c_z.shape[0]):
                acc = 0.0
                for i in range(n):
                    acc += c_z[m, i].real * xr[i] - c_z[m, i].imag * xi[i]
                o_z[j, m] = 2.0 * acc
            j += 1
    st[D_THETA] = theta
    st[D_FREQ] = freq
    st[D_GAIN] = gain
    st[D_PRE] = pre
    st[D_PIM] = pim
    st[D_PRE2] = pre1
    st[D_PIM2] = pim1
    st[D_CTRL] = cnt
    st[D_DEC] = dec
    st[D_COS] = c
    st[D_SIN] = s
    st[D_RCOS] = rc
    st[D_RSIN] = rs
    return j, ne, nsat


def init_drive_state(freq_hz: float, dt: float) -> np.ndarray:
    """A drive loop at rest: phase 0, the given NCO frequency, zero gain."""
    st = np.zeros(D_SIZE)
    st[D_FREQ] = freq_hz
    st[D_COS] = 1.0
    st[D_RCOS] = math.cos(TWO_PI * freq_hz * dt)
    st[D_RSIN] = math.sin(TWO_PI * freq_hz * dt)
    return st


@njit(cache=True)
def all_finite(x):
    """True when no element of the (C-contiguous) array is NaN or ±Inf."""
    v = x.reshape(-1)
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            return False
    return True


@njit(cache=True)
def scan_casing(x):
    """One pass over a casing chunk (n, 6): (all finite?, indices of the columns that move)."""
    n, m = x.shape
    hit = np.zeros(m, dtype=np.bool_)
    finite = True
    for k in range(n):
        for j in range(m):
            v = x[k, j]
            if v != 0.0:
                hit[j] = True
                if not math.isfinite(v):
                    finite = False
    return finite, np.flatnonzero(hit)


def empty_events(n: int = 64) -> np.ndarray:
    return np.zeros((n, 2))
