"""Numba kernels of the instrument (private).

The discrete plant is kept in complex-diagonal modal form: with ``A = W Λ W⁻¹`` the exact
zero-order-hold step is ``ξ[k+1] = e^{ΛT} ξ[k] + Λ⁻¹(e^{ΛT} − 1) W⁻¹B u[k]``.  A real system's
eigenvalues come in conjugate pairs, so only the half with Im λ > 0 is stored and outputs are
``y = 2·Re(C W_h ξ_h)``.

Layout for speed: the complex state and every coefficient vector are split into real and
imaginary arrays (structure of arrays) padded with zeros to :data:`LANES` modes, so the mode
loops vectorise across modes.  A padded mode has zero coefficients and stays exactly zero.

State is named: the drive loop's state and tuning are numpy structured records
(:data:`DRIVE_STATE`, :data:`DRIVE_PARAMS`), the sensors' parameters another
(:data:`SENSOR_PARAMS`); the plant's coefficient arrays travel as a :class:`MeterPlant` named
tuple and the chunk's output arrays as a :class:`MeterOutputs`.  The arrays are owned by
:mod:`vmeter.instrument.plant` and :mod:`vmeter.instrument.meter`; these functions update them
in place.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from dsp.blocks import onepole_step, pi_step, sincos
from dsp.jit import njit

TWO_PI = 2.0 * math.pi

#: Modes are padded to a multiple of this (8 float64 = one AVX-512 register, two AVX2 ones).
LANES = 8

#: Drive-loop state (one record, owned by the meter).
DRIVE_STATE = np.dtype([
    ("theta_rad", np.float64),  # NCO phase, in [0, 2π)
    ("freq_hz", np.float64),  # NCO frequency
    ("gain_nm", np.float64),  # actuator moment amplitude
    ("det1_re", np.float64), ("det1_im", np.float64),  # phase detector, first one-pole stage
    ("det_re", np.float64), ("det_im", np.float64),  # phase detector, second stage (output)
    ("integ_phase_hz", np.float64),  # phase PI integrator
    ("integ_amp", np.float64),  # amplitude PI integrator (normalised gain)
    ("amp_ref_m", np.float64),  # amplitude set point after its prefilter (soft start)
    ("cos_theta", np.float64), ("sin_theta", np.float64),  # NCO phasor (re-anchored: ANCHOR_TICKS)
    ("rot_cos", np.float64), ("rot_sin", np.float64),  # per-sample rotation e^{i·2πf·T}
    ("lock_count", np.int64),  # ticks the opposite lock condition has held
    ("anchor_count", np.int64),  # ticks since the NCO phasor was last re-anchored to θ
    ("ctrl_count", np.int64),  # samples since the last control tick
    ("dec_count", np.int64),  # samples since the last output (decimation phase)
    ("locked", np.bool_),
], align=True)

#: Drive-loop tuning (one record, made by the meter from its DriveConfig).
DRIVE_PARAMS = np.dtype([
    ("f0_hz", np.float64),  # centre frequency
    ("fspan_hz", np.float64),  # allowed frequency excursion
    ("amp_set_m", np.float64),  # |y_act| set point
    ("gain_ref_nm", np.float64),  # gain that gives the set point at resonance
    ("gain_max", np.float64),  # largest gain (normalised units)
    ("kp_phase", np.float64), ("ki_phase", np.float64),  # phase → frequency PI, Hz/rad, Hz/(rad·s)
    ("kp_amp", np.float64), ("ki_amp", np.float64),  # amplitude PI (normalised, normalised/s)
    ("alpha", np.float64),  # detector one-pole coefficient
    ("phase_comp_rad_per_hz", np.float64),  # ZOH half-sample delay compensation
    ("amp_ref_coef", np.float64),  # set-point prefilter coefficient per tick (cancels the PI zero)
    ("lock_phase_rad", np.float64),  # lock: |phase error| below this
    ("lock_amp_rel", np.float64),  # lock: |amplitude error| below this, relative
    ("lock_loose", np.float64),  # lock is lost beyond this multiple of the tolerances
    ("ctrl_samples", np.int64),  # samples per control tick
    ("lock_ticks", np.int64),  # ticks a condition must hold to lock / unlock
    ("dt_s", np.float64),  # sample interval
    ("decimation", np.int64),  # full-rate samples per output sample
], align=True)

#: Sensor model (one record): white noise, characteristic s = x + k2·x² + k3·x³, range clip.
SENSOR_PARAMS = np.dtype([
    ("noise_sigma_m", np.float64),
    ("range_m", np.float64),
    ("quadratic_per_m", np.float64),  # k2
    ("cubic_per_m2", np.float64),  # k3
], align=True)

EV_SATURATION, EV_LOCK_LOST, EV_LOCK_ACQUIRED = 0, 1, 2


class MeterPlant(NamedTuple):
    """Split, padded coefficients of one discretisation (see :meth:`DiscreteModal.meter_plant`)."""

    lam_re: np.ndarray  # (n,) e^{λT}
    lam_im: np.ndarray
    act_re: np.ndarray  # (n,) input vector of M_act
    act_im: np.ndarray
    yact_re: np.ndarray  # (n,) output row of y_act (y = 2·Re(c·ξ))
    yact_im: np.ndarray
    ycor_re: np.ndarray  # (n,) output row of y_cor
    ycor_im: np.ndarray
    # (max(n_axes, 1), n) input rows of the casing axes that move in this chunk; one zero row
    # when none does (the kernel allocates nothing)
    cas_re: np.ndarray
    cas_im: np.ndarray
    z_re: np.ndarray  # (n_modes, n) modal displacements
    z_im: np.ndarray


class MeterOutputs(NamedTuple):
    """Arrays one chunk of :func:`meter_chunk` writes."""

    s1_m: np.ndarray  # (N,) measured sensor signals
    s2_m: np.ndarray
    y_act_m: np.ndarray  # (N,) measured y_act = (s1 − s2)/2
    y_cor_m: np.ndarray  # (N,) measured y_cor = (s1 + s2)/2
    m_act_nm: np.ndarray  # (N,) actuator moment
    theta_rad: np.ndarray  # (N,) drive reference phase
    freq_hz: np.ndarray  # (M,) output rate: drive frequency
    gain_nm: np.ndarray  # (M,) drive gain
    locked: np.ndarray  # (M,) lock state
    z_modal: np.ndarray  # (M, n_modes)
    events: np.ndarray  # (n_ev, 2) int64: sample index, kind (EV_*)


def padded(n: int) -> int:
    """``n`` rounded up to a multiple of :data:`LANES`."""
    return -(-int(n) // LANES) * LANES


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


#: The NCO phasor is re-anchored to θ (one sin/cos) every this many control ticks; in between
#: it drifts from θ by rounding only (~1e-16 per sample, a random walk: ~1e-15 rad over a
#: period, far below anything the meter resolves).
ANCHOR_TICKS = 64

# atan(t) = t·(1 + t²·P(t²)) for |t| <= 1/8, Taylor to t¹⁷ (the next term is < 2e-17 relative)
_ATAN_SMALL = 0.125


@njit(cache=True, inline="always")
def _angle(x, y):
    """``atan2(y, x)``: near the positive real axis (the drive loop in lock) by its series,
    elsewhere by libm."""
    if x > 0.0 and abs(y) <= _ATAN_SMALL * x:
        t = y / x
        z = t * t
        p = -1.0 / 17.0
        p = 1.0 / 15.0 + z * p
        p = -1.0 / 13.0 + z * p
        p = 1.0 / 11.0 + z * p
        p = -1.0 / 9.0 + z * p
        p = 1.0 / 7.0 + z * p
        p = -1.0 / 5.0 + z * p
        p = 1.0 / 3.0 + z * p
        return t - t * z * p
    return math.atan2(y, x)


@njit(cache=True, inline="always")
def _rotation(c0, s0, d, phi):
    """``(cos φ, sin φ)`` for ``φ = φ0 + d`` from ``(cos φ0, sin φ0)`` when ``d`` is small
    (|d| < 0.02: the series below are exact in double precision there), else by sin/cos."""
    if abs(d) >= 0.02:
        s, c = sincos(phi)
        return c, s
    z = d * d
    cd = 1.0 - z * (0.5 - z * (1.0 / 24.0 - z * (1.0 / 720.0 - z * (1.0 / 40320.0))))
    sd = d * (1.0 - z * (1.0 / 6.0 - z * (1.0 / 120.0 - z * (1.0 / 5040.0 - z * (1.0 / 362880.0)))))
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


#: Inputs and outputs of the plant kernel (Eq 10): u = [M_act, a0 (6)], y = [y_act, y_cor, s1, s2].
PLANT_INPUTS = 7
PLANT_OUTPUTS = 4


def mode_width(n: int) -> tuple:
    """The compile-time width of :func:`plant_open_loop`: a tuple of ``n`` zeros (its length is
    part of the kernel's type, so numba compiles the mode loops with a constant trip count, one
    cached specialisation per padded width)."""
    return (0,) * int(n)


@njit(cache=True, fastmath=True, nogil=True)
def plant_open_loop(lr0, li0, gr0, gi0, cr0, ci0, xr0, xi0, u, y, width):
    """Open-loop run of the discrete modal plant (split, padded arrays).

    Parameters
    ----------
    lr0, li0 : float (n,)   Re, Im of e^{λT}
    gr0, gi0 : float (7, n)   Re, Im of Λ⁻¹(e^{ΛT} − 1) W⁻¹ B (half set), one row per input
    cr0, ci0 : float (4, n)   Re, Im of C W (half set)
    xr0, xi0 : float (n,)   state, updated in place
    u : float (N, 7)   inputs [M_act, a0]
    y : float (N, 4)   outputs ``2·Re(C W ξ)``, written
    width : tuple of n ints (:func:`mode_width`)

    Notes
    -----
    LLVM vectorises the mode loop across modes only when it has a constant trip count and
    touches no array that might alias another: the coefficients and the state are copied into
    arrays of this call (a few hundred numbers), the 7 inputs and 4 outputs of a sample are
    scalars, and ``n`` is a compile-time constant (``len(width)``): faster than the general
    loop.
    """
    n = len(width)
    lr = np.empty(n)
    li = np.empty(n)
    xr = np.empty(n)
    xi = np.empty(n)
    gr = np.empty((7, n))
    gi = np.empty((7, n))
    cr = np.empty((4, n))
    ci = np.empty((4, n))
    for i in range(n):
        lr[i] = lr0[i]
        li[i] = li0[i]
        xr[i] = xr0[i]
        xi[i] = xi0[i]
        for j in range(7):
            gr[j, i] = gr0[j, i]
            gi[j, i] = gi0[j, i]
        for o in range(4):  # y_o = 2·Re(c_o ξ) = Σ 2c_re·ξ_re − 2c_im·ξ_im
            cr[o, i] = 2.0 * cr0[o, i]
            ci[o, i] = -2.0 * ci0[o, i]
    for k in range(u.shape[0]):
        u0 = u[k, 0]
        u1 = u[k, 1]
        u2 = u[k, 2]
        u3 = u[k, 3]
        u4 = u[k, 4]
        u5 = u[k, 5]
        u6 = u[k, 6]
        y0 = 0.0
        y1 = 0.0
        y2 = 0.0
        y3 = 0.0
        for i in range(n):
            r = xr[i]
            m = xi[i]
            y0 += cr[0, i] * r + ci[0, i] * m
            y1 += cr[1, i] * r + ci[1, i] * m
            y2 += cr[2, i] * r + ci[2, i] * m
            y3 += cr[3, i] * r + ci[3, i] * m
            pr = (gr[0, i] * u0 + gr[1, i] * u1 + gr[2, i] * u2 + gr[3, i] * u3
                  + gr[4, i] * u4 + gr[5, i] * u5 + gr[6, i] * u6)
            pi = (gi[0, i] * u0 + gi[1, i] * u1 + gi[2, i] * u2 + gi[3, i] * u3
                  + gi[4, i] * u4 + gi[5, i] * u5 + gi[6, i] * u6)
            xr[i] = lr[i] * r - li[i] * m + pr
            xi[i] = lr[i] * m + li[i] * r + pi
        y[k, 0] = y0
        y[k, 1] = y1
        y[k, 2] = y2
        y[k, 3] = y3
    for i in range(n):
        xr0[i] = xr[i]
        xi0[i] = xi[i]


@njit(cache=True, fastmath=True, nogil=True)
def meter_chunk(p, xr, xi, a0, noise, sensor, st, prm, out):
    """Plant + sensors + gain-controlled drive loop, sample by sample, for one chunk.

    Per sample k, in one pass over the modes: outputs from the state (D = 0, Eq 10:
    y = 2·Re(C W_h ξ)) and the exact ZOH update ``ξ ← e^{λT}ξ + γ_act·M_act + Σ_j γ_j·a0[k, j]``
    with ``M_act = g·cos θ`` (known before the outputs: the drive acts on the phase it has).
    The casing axes are those that move in this chunk (``a0`` holds just their columns,
    ``p.cas_*`` their input rows; the first is fused into the mode pass, further ones get
    their own pass).  Then the sensor model — characteristic ``s = x + k2·x² + k3·x³``
    (skipped when k2 = k3 = 0), white noise (standard normals drawn ahead, two per sample,
    scaled by σ), the finite range — the drive's phase
    detector on the measured y_act = (s1 − s2)/2, and the NCO (a unit phasor rotated by
    e^{i·2πf·T}, re-anchored to θ every :data:`ANCHOR_TICKS` control ticks).  Every ``prm.ctrl_samples`` samples
    the control tick runs the two PI loops: phase of y_act → NCO frequency (lock at −90°, the
    ω₃ of Eq 12), |y_act| → gain.

    Parameters
    ----------
    p : MeterPlant
    xr, xi : float (n,)  complex modal state, updated in place
    a0 : float (N, n_axes)  casing acceleration of the moving axes (n_axes may be 0)
    noise : float (2N,)  standard normals for s1, s2 of each sample (unused when σ = 0)
    sensor : SENSOR_PARAMS record array (1,)
    st : DRIVE_STATE record array (1,), updated in place
    prm : DRIVE_PARAMS record array (1,)
    out : MeterOutputs

    Returns
    -------
    (n_outputs_written, n_events, n_saturated)
    """
    d = st[0]
    q = prm[0]
    sp = sensor[0]
    n = p.lam_re.shape[0]
    N = out.s1_m.shape[0]
    n_ax = a0.shape[1]
    lr, li, gr, gi = p.lam_re, p.lam_im, p.act_re, p.act_im
    car, cai, ccr, cci = p.yact_re, p.yact_im, p.ycor_re, p.ycor_im
    g0r = p.cas_re[0]  # a zero row when no axis moves (no allocation here: see MeterPlant)
    g0i = p.cas_im[0]
    events = out.events
    o_s1, o_s2, o_ya, o_yc, o_m, o_th = (out.s1_m, out.s2_m, out.y_act_m, out.y_cor_m,
                                         out.m_act_nm, out.theta_rad)
    ctrl_n = q.ctrl_samples
    dt = q.dt_s
    decim = q.decimation
    t_ctrl = ctrl_n * dt
    alpha = q.alpha
    amp_set = q.amp_set_m
    sigma = sp.noise_sigma_m
    range_m = sp.range_m
    k2 = sp.quadratic_per_m
    k3 = sp.cubic_per_m2
    nonlinear = k2 != 0.0 or k3 != 0.0
    j = 0
    ne = 0
    nsat = 0
    theta = d.theta_rad
    freq = d.freq_hz
    gain = d.gain_nm
    pre = d.det_re
    pim = d.det_im
    pre1 = d.det1_re
    pim1 = d.det1_im
    cnt = d.ctrl_count
    dec = d.dec_count
    c = d.cos_theta
    s = d.sin_theta
    rc = d.rot_cos
    rs = d.rot_sin
    s0, c0 = sincos(TWO_PI * q.f0_hz * dt)  # the per-sample rotation at the centre frequency
    for k in range(N):
        mact = gain * c
        u0 = a0[k, 0] if n_ax > 0 else 0.0
        ya = 0.0
        yc = 0.0
        for i in range(n):  # one pass: outputs from ξ[k], then ξ[k+1]
            r = xr[i]
            m = xi[i]
            ya += car[i] * r - cai[i] * m
            yc += ccr[i] * r - cci[i] * m
            xr[i] = lr[i] * r - li[i] * m + gr[i] * mact + g0r[i] * u0
            xi[i] = lr[i] * m + li[i] * r + gi[i] * mact + g0i[i] * u0
        for jj in range(1, n_ax):
            uj = a0[k, jj]
            for i in range(n):
                xr[i] += p.cas_re[jj, i] * uj
                xi[i] += p.cas_im[jj, i] * uj
        ya *= 2.0
        yc *= 2.0
        s1 = yc + ya
        s2 = yc - ya
        if nonlinear:  # the sensors' characteristic, on the displacement
            s1 = s1 + s1 * s1 * (k2 + k3 * s1)
            s2 = s2 + s2 * s2 * (k2 + k3 * s2)
        if sigma > 0.0:  # white sensor noise (one seeded sequence: split-invariant)
            s1 += sigma * noise[2 * k]
            s2 += sigma * noise[2 * k + 1]
        s1, sat1 = _clip(s1, range_m)  # the sensors' finite range
        s2, sat2 = _clip(s2, range_m)
        if sat1 or sat2:
            if nsat == 0 and ne < events.shape[0]:
                events[ne, 0] = k
                events[ne, 1] = EV_SATURATION
                ne += 1
            nsat += 1
        o_s1[k] = s1
        o_s2[k] = s2
        yam = 0.5 * (s1 - s2)  # measured y_act (Eq 8)
        o_ya[k] = yam
        o_yc[k] = 0.5 * (s1 + s2)  # measured y_cor (Eq 9)
        o_th[k] = theta
        o_m[k] = mact
        # phase detector: 2·y_act·e^{−iθ} through two one-pole stages
        pre1 = onepole_step(pre1, 2.0 * yam * c, alpha)
        pim1 = onepole_step(pim1, -2.0 * yam * s, alpha)
        pre = onepole_step(pre, pre1, alpha)
        pim = onepole_step(pim, pim1, alpha)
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
            # lock point: y_act lags the drive by 90° (the angle of i·det, ~0 in lock)
            ph_err = _wrap_pi(_angle(-pim, pre) + q.phase_comp_rad_per_hz * freq)
            amp_err = (amp_set - amp) / amp_set
            # the set point reaches the PI through a one-pole prefilter on the PI's zero, so a
            # step of the set point (start-up) gives no overshoot
            d.amp_ref_m += q.amp_ref_coef * (amp_set - d.amp_ref_m)
            ref_err = (d.amp_ref_m - amp) / amp_set
            if amp > 0.1 * amp_set:
                df, d.integ_phase_hz = pi_step(d.integ_phase_hz, ph_err, q.kp_phase, q.ki_phase,
                                               t_ctrl, -q.fspan_hz, q.fspan_hz)
                freq = q.f0_hz + df
            g, d.integ_amp = pi_step(d.integ_amp, ref_err, q.kp_amp, q.ki_amp, t_ctrl,
                                     0.0, q.gain_max)
            gain = q.gain_ref_nm * g
            d.anchor_count += 1
            if d.anchor_count >= ANCHOR_TICKS:  # the phasor back onto θ
                d.anchor_count = 0
                s, c = sincos(theta)
            # the rotation e^{i·2πf·T}: the centre frequency's turned by 2π(f − f0)·T
            rc, rs = _rotation(c0, s0, TWO_PI * (freq - q.f0_hz) * dt, TWO_PI * freq * dt)
            # hysteresis: lock is acquired within the tolerances and lost only beyond
            # lock_loose times them (a shaken casing perturbs the detector)
            locked = d.locked
            if locked:
                loose = q.lock_loose
                ok = abs(ph_err) < loose * q.lock_phase_rad and abs(amp_err) < loose * q.lock_amp_rel
            else:
                ok = abs(ph_err) < q.lock_phase_rad and abs(amp_err) < q.lock_amp_rel
            # the lock state flips after the opposite condition held for lock_ticks ticks
            if ok == locked:
                d.lock_count = 0
            else:
                d.lock_count += 1
                if d.lock_count >= q.lock_ticks:
                    d.locked = not locked
                    d.lock_count = 0
                    if ne < events.shape[0]:
                        events[ne, 0] = k
                        events[ne, 1] = EV_LOCK_LOST if locked else EV_LOCK_ACQUIRED
                        ne += 1
        dec += 1
        if dec >= decim:
            dec = 0
            out.freq_hz[j] = freq
            out.gain_nm[j] = gain
            out.locked[j] = d.locked
            for mm in range(p.z_re.shape[0]):
                acc = 0.0
                for i in range(n):
                    acc += p.z_re[mm, i] * xr[i] - p.z_im[mm, i] * xi[i]
                out.z_modal[j, mm] = 2.0 * acc
            j += 1
    d.theta_rad = theta
    d.freq_hz = freq
    d.gain_nm = gain
    d.det_re = pre
    d.det_im = pim
    d.det1_re = pre1
    d.det1_im = pim1
    d.ctrl_count = cnt
    d.dec_count = dec
    d.cos_theta = c
    d.sin_theta = s
    d.rot_cos = rc
    d.rot_sin = rs
    return j, ne, nsat


def init_drive_state(freq_hz: float, dt: float) -> np.ndarray:
    """A drive loop at rest: phase 0, the given NCO frequency, zero gain (a (1,) record array)."""
    st = np.zeros(1, dtype=DRIVE_STATE)
    st["freq_hz"] = freq_hz
    st["cos_theta"] = 1.0
    st["rot_cos"] = math.cos(TWO_PI * freq_hz * dt)
    st["rot_sin"] = math.sin(TWO_PI * freq_hz * dt)
    return st


_EXP_MASK = np.uint64(0x7FF0000000000000)


def all_finite_c(x) -> bool:
    """True when no element of the C-contiguous float64 array is NaN or ±Inf: one
    vectorised pass over its bits (:func:`_finite_bits`), faster than a loop over the values
    that stops at the first bad one."""
    return bool(_finite_bits(x.reshape(-1).view(np.uint64)))


@njit(cache=True, nogil=True)
def _finite_bits(u):
    """No value with all exponent bits set among the float64 bits ``u`` (uint64, 1-D)?  On the
    bits and without an early exit, so that it vectorises (it makes no array: see
    :func:`_scan_casing`)."""
    e = _EXP_MASK
    low = e
    for i in range(u.shape[0]):
        low = min(low, (u[i] & e) ^ e)
    return low != 0


def scan_casing(x) -> tuple[bool, np.ndarray]:
    """One pass over a C-contiguous casing chunk (n, 6): (all finite?, indices of the columns
    that move)."""
    finite, moving = _scan_casing(x.reshape(-1).view(np.uint64), x.shape[0])
    return bool(finite), np.flatnonzero(np.array(moving))


@njit(cache=True, nogil=True)
def _scan_casing(u, n):
    """:func:`scan_casing`'s pass over the chunk's n·6 values as bits ``u`` (uint64): (all
    finite?, a flag per column: does it move?).

    On the bits, so that it vectorises: a float is NaN or ±Inf exactly when its exponent bits
    are all ones, and non-zero (either sign) when any bit but the sign bit is set.  It makes
    no array, nor reshapes or views one.
    """
    e = _EXP_MASK
    one = np.uint64(1)
    low = e
    b0 = b1 = b2 = b3 = b4 = b5 = np.uint64(0)
    for k in range(n):
        i = 6 * k
        u0, u1, u2, u3, u4, u5 = u[i], u[i + 1], u[i + 2], u[i + 3], u[i + 4], u[i + 5]
        low = min(low, min(min((u0 & e) ^ e, (u1 & e) ^ e), min((u2 & e) ^ e, (u3 & e) ^ e)))
        low = min(low, min((u4 & e) ^ e, (u5 & e) ^ e))  # 0 once a NaN / ±Inf was seen
        b0 |= u0 << one
        b1 |= u1 << one
        b2 |= u2 << one
        b3 |= u3 << one
        b4 |= u4 << one
        b5 |= u5 << one
    return low != 0, (b0 != 0, b1 != 0, b2 != 0, b3 != 0, b4 != 0, b5 != 0)


def empty_events(n: int = 64) -> np.ndarray:
    """An event buffer for :func:`meter_chunk` (sample index, kind) per row."""
    return np.zeros((n, 2), dtype=np.int64)


def kernel_target() -> str:
    """What the kernels' bits depend on: numba's version and the CPU it compiles for.

    numba compiles for the host CPU, and the ``fastmath`` sums over modes are split across its
    vector width, so the same run gives the same bits on the same kind of CPU and the same
    numba, and may differ in the last bits elsewhere (a closed-loop run then drifts apart
    slowly: the shipped 180 s sweep, made with AVX-512 and replayed on an AVX2 machine, differs
    by 0.2 % of its Δφ's standard deviation).  Recordings carry this string, so a
    replay can tell which of the two to expect.
    """
    import hashlib

    import llvmlite.binding as llvm
    import numba

    features = llvm.get_host_cpu_features().flatten()
    digest = hashlib.sha1(features.encode()).hexdigest()[:8]
    return f"numba {numba.__version__} {llvm.get_host_cpu_name()} {digest}"
