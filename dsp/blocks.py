"""Small streaming blocks: numerically controlled oscillator, PI controller, one-pole low-pass.

Each class owns its state and wraps a scalar step function (:func:`nco_step`, :func:`pi_step`,
:func:`onepole_step`) that other numba kernels may call per sample.  Two more scalar kernels
are public for the same use: :func:`sincos` (the mixer's vectorisable sin/cos, ~1 ulp) and
:func:`normal_pair` (two standard normals from a :func:`gaussian_state`).

Every block has the same shape: ``process(x)`` runs one chunk with the state carried (any split
of the input gives the same output) and ``reset()`` goes back to the initial state.
"""

from __future__ import annotations

import math

import numpy as np

from dsp import _kernels
from dsp._kernels import nco_step, normal_pair, onepole_step, pi_step, sincos

__all__ = ["Nco", "PIController", "OnePole", "nco_step", "pi_step", "onepole_step",
           "onepole_alpha", "sincos", "normal_pair", "gaussian_state"]


def _positive(name, v):
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be positive and finite, got {v}")
    return float(v)


class Nco:
    """Phase accumulator (float64), phase wrapped to [0, 2π).

    Parameters
    ----------
    fs_hz : float
        Sample rate.
    phase_rad : float
        Initial phase.

    Notes
    -----
    ``phases = nco.process(freq_hz)`` returns the phase *used at* each sample (the first one is
    the current phase), then advances by ``2π·f·dt`` per sample.
    """

    def __init__(self, fs_hz: float, phase_rad: float = 0.0):
        self.fs_hz = _positive("fs_hz", fs_hz)
        self.dt = 1.0 / self.fs_hz
        self._phase0 = float(phase_rad) % (2 * math.pi)
        self.phase_rad = self._phase0

    def reset(self, phase_rad: float | None = None) -> None:
        """Back to the initial phase (or to ``phase_rad``)."""
        if phase_rad is not None:
            self._phase0 = float(phase_rad) % (2 * math.pi)
        self.phase_rad = self._phase0

    def step(self, freq_hz: float) -> float:
        """Return the current phase and advance one sample at ``freq_hz``."""
        p = self.phase_rad
        self.phase_rad = nco_step(p, float(freq_hz), self.dt)
        return p

    def process(self, freq_hz, n: int | None = None) -> np.ndarray:
        """Phases for the next samples.

        Parameters
        ----------
        freq_hz : float or array_like, shape (n,)
            Frequency per sample (a scalar needs ``n``).
        n : int, optional
        """
        f = np.asarray(freq_hz, dtype=np.float64)
        if f.ndim == 0:
            if n is None:
                raise ValueError("n is required with a scalar freq_hz")
            f = np.full(int(n), float(f))
        elif n is not None and f.shape[0] != n:
            raise ValueError(f"freq_hz has {f.shape[0]} samples, n is {n}")
        out = np.empty(f.shape[0])
        self.phase_rad = _kernels.nco_chunk(self.phase_rad, np.ascontiguousarray(f), self.dt, out)
        return out

    #: The same as :meth:`process` (the name used before the blocks shared one shape).
    advance = process


class PIController:
    """PI controller ``u = kp·e + ki·∫e dt`` clipped to ``[out_min, out_max]``, with clamping
    anti-windup (the integrator holds while the output is saturated in the direction it would
    integrate).

    Parameters
    ----------
    kp, ki : float
    dt : float
        Step in seconds.
    out_min, out_max : float
    integral : float
        Initial integrator value.
    """

    def __init__(self, kp: float, ki: float, dt: float, out_min: float = -np.inf,
                 out_max: float = np.inf, integral: float = 0.0):
        if not out_min < out_max:
            raise ValueError(f"out_min must be < out_max, got {out_min}, {out_max}")
        self.kp = float(kp)
        self.ki = float(ki)
        self.dt = _positive("dt", dt)
        self.out_min = float(out_min)
        self.out_max = float(out_max)
        self._integral0 = float(integral)
        self.integral = self._integral0

    def reset(self, integral: float | None = None) -> None:
        """Clear the state: the integral back to its initial value, or to ``integral`` if given."""
        if integral is not None:
            self._integral0 = float(integral)
        self.integral = self._integral0

    def step(self, err: float) -> float:
        """One step; returns the output."""
        u, self.integral = pi_step(self.integral, float(err), self.kp, self.ki, self.dt,
                                   self.out_min, self.out_max)
        return u

    def process(self, err) -> np.ndarray:
        """Outputs for an array of errors."""
        e = np.ascontiguousarray(err, dtype=np.float64).ravel()
        out = np.empty_like(e)
        self.integral = _kernels.pi_chunk(self.integral, e, self.kp, self.ki, self.dt,
                                          self.out_min, self.out_max, out)
        return out


def onepole_alpha(cutoff_hz: float, fs_hz: float) -> float:
    """``α = 1 − exp(−2π·fc/fs)``: the one-pole low-pass whose impulse response matches the
    continuous ``1/(1 + s/ωc)`` at the samples (impulse invariance)."""
    return 1.0 - math.exp(-2.0 * math.pi * _positive("cutoff_hz", cutoff_hz)
                          / _positive("fs_hz", fs_hz))


class OnePole:
    """One-pole low-pass ``y[k] = y[k−1] + α·(x[k] − y[k−1])`` (unity DC gain).

    Parameters
    ----------
    cutoff_hz, fs_hz : float
    y0 : float
        Initial output.
    """

    def __init__(self, cutoff_hz: float, fs_hz: float, y0: float = 0.0):
        self.alpha = onepole_alpha(cutoff_hz, fs_hz)
        self.cutoff_hz = float(cutoff_hz)
        self.fs_hz = float(fs_hz)
        self._y0 = float(y0)
        self.y = self._y0

    def reset(self, y0: float | None = None) -> None:
        """Clear the state: the output back to its initial value, or to ``y0`` if given."""
        if y0 is not None:
            self._y0 = float(y0)
        self.y = self._y0

    def step(self, x: float) -> float:
        """One sample; returns the new output ``y[k]``."""
        self.y = onepole_step(self.y, float(x), self.alpha)
        return self.y

    def process(self, x) -> np.ndarray:
        """Filter a block of samples, carrying the state over from the previous call.

        Parameters
        ----------
        x : array_like
            Input samples (flattened to 1-D).

        Returns
        -------
        numpy.ndarray
            The filtered samples, float64, same length as ``x``.
        """
        x = np.ascontiguousarray(x, dtype=np.float64).ravel()
        out = np.empty_like(x)
        self.y = _kernels.onepole_chunk(self.y, x, self.alpha, out)
        return out


def gaussian_state(seed) -> np.ndarray:
    """A seeded xoshiro256++ state (uint64[4]) for the kernels' ``normal_pair``/``normal_fill``."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    st = ss.generate_state(4, dtype=np.uint64)
    if not np.any(st):
        st[0] = 1  # the all-zero state is the one xoshiro must avoid
    return st
