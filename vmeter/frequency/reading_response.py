"""The reading's response to a change of mass flow: its transfer function, step response and
10–90 % rise time, predicted in the frequency domain.

A flow Φ₀ + δ(t) adds ``δ(t)·(∂A/∂Φ)·x`` to the state equation of Eq 10 (of the tube on its
mount, :func:`vmeter.model.mount.mounted_state_space`, when the design has one).  With the tube driven
at ω₃ (state phasor X₀), a flow modulation at f forces the tube at ω₃ + f; the demodulator
moves that to the baseband at f, where its filter weighs it (Fig 6).  Linearising
Δφ = 2·Im(Y_cor/Y_act) (Eq 11) about the steady drive gives the baseband transfer

    K(f) = [C_cor·R(f)·X_δ]/Y_act − Y_cor·[C_act·R(f)·X_δ]/Y_act²,
    R(f) = (j2π(f₃ + f) − A)⁻¹,   X_δ = (∂A/∂Φ)·X₀,

and, δ being real, the phase difference answers with ``P(f) = −j·(K(f) − conj K(−f))``
(``P(0)`` is the slope dΔφ/dΦ, the sensitivity S of Eq 12 at small flow).  The reading's
transfer function from the true flow to the reading is

    H_read(f) = H_filter(f) · P(f) / P(0),

with ``H_filter`` the demodulation filter (:func:`vmeter.frequency.demod_filter.demod_response`).

* :func:`flow_response` — H_read at any frequencies.
* :func:`reading_step_response` — the reading's response to a unit flow step: the inverse FFT
  of H_read on a grid (the impulse response), summed (the step).
* :func:`reading_rise_time_s` — its 10–90 % rise time.
* :func:`filter_rise_time_s` — the filter's own 10–90 % rise time, from its sections
  (``scipy.signal.sosfilt`` of a step, :func:`dsp.filters.step_rise_time_10_90`): the reading's
  without the tube's dynamics.

The tube's part P(f)/P(0) is close to 1 for a well separated Coriolis mode; it shortens the
rise time of the default design by about 1.5 %.

A driven tube's reading is periodic in time, not time-invariant: a flow step also has an image
two drive frequencies away (the flow's content at 2f₃ + f reaches the baseband at f), whose
phase is that of the drive at the step.  The prediction is the time-invariant part, the mean
over the step's instant in the drive cycle; under the default low-pass the image is negligible,
under one that passes the Coriolis mode's offset it moves a single step's rise time by a few
per cent either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsp.filters import step_rise_time_10_90
from vmeter.frequency.demod_filter import demod_response, demod_sos
from vmeter.frequency.transfer import actuation_frequency_hz
from vmeter.model.modal import INPUTS, OUTPUTS
from vmeter.model.mount import mounted_state_space

__all__ = ["StepResponse", "flow_response", "reading_step_response", "reading_rise_time_s",
           "filter_rise_time_s", "rise_time_10_90_s"]

#: Most points of the grid :func:`reading_step_response` transforms.
MAX_STEP_POINTS = 1 << 19


@dataclass(frozen=True)
class StepResponse:
    """The reading's response to a unit step of mass flow at t = 0.

    Attributes
    ----------
    t_s : ndarray
        Times from the step, s (a uniform grid).
    step : ndarray
        Reading change / flow change (1 once settled).
    rise_time_s : float
        10–90 % rise time of ``step``.
    overshoot : float
        Peak of ``step`` minus 1 (0 when it never exceeds 1).
    """

    t_s: np.ndarray
    step: np.ndarray
    rise_time_s: float
    overshoot: float


def _linearisation_flow(model, mass_flow_kg_s):
    if mass_flow_kg_s is not None:
        return float(mass_flow_kg_s)
    return 0.01 * model.design.flow.nominal_max_kg_s


def _plant(model, mass_flow_kg_s):
    """(f3, eigenvalues, the per-state numerator of K) of the linearised Δφ response."""
    phi = _linearisation_flow(model, mass_flow_kg_s)
    ss = mounted_state_space(model, phi)  # (the model's own on a rigidly mounted casing)
    # A is quadratic in Φ (Eq 6: Φ·G and Φ²·N), so this central difference is ∂A/∂Φ at Φ exactly
    h = abs(phi) if phi != 0 else 1e-6 * model.design.flow.nominal_max_kg_s
    d_a = (mounted_state_space(model, phi + h).A - mounted_state_space(model, phi - h).A) / (2.0 * h)
    f3 = actuation_frequency_hz(model, phi)
    n = ss.A.shape[0]
    x0 = np.linalg.solve(2j * np.pi * f3 * np.eye(n) - ss.A, ss.B[:, INPUTS.index("M_act")])
    c_act, c_cor = ss.C[OUTPUTS.index("y_act")], ss.C[OUTPUTS.index("y_cor")]
    y_act, y_cor = c_act @ x0, c_cor @ x0
    lam, w = np.linalg.eig(ss.A)
    v = np.linalg.solve(w, d_a @ x0)
    num = ((c_cor @ w) / y_act - y_cor * (c_act @ w) / y_act**2) * v
    return f3, lam, num


def _p_of_f(plant, f):
    f3, lam, num = plant

    def k(x):
        return (1.0 / (2j * np.pi * (f3 + x)[:, None] - lam[None, :])) @ num

    return -1j * (k(f) - np.conj(k(-f)))


def flow_response(model, f_hz, mass_flow_kg_s: float | None = None) -> np.ndarray:
    """H_read(f): the reading's complex response to a flow modulation at ``f_hz`` (1 at DC).

    Parameters
    ----------
    model : vmeter.model.modal.ReducedModel
    f_hz : array_like
        Baseband frequencies of the flow modulation, Hz (negative: the conjugate).
    mass_flow_kg_s : float, optional
        The flow the response is linearised about (default 1 % of the design's nominal
        maximum, the flow :func:`vmeter.frequency.transfer.sensitivity` is taken at).

    Returns
    -------
    ndarray of complex, the shape of ``f_hz``
    """
    f = np.asarray(f_hz, dtype=float)
    plant = _plant(model, mass_flow_kg_s)
    flat = f.reshape(-1)
    p = _p_of_f(plant, flat) / _p_of_f(plant, np.zeros(1))[0].real
    return (p * demod_response(model.design.electronics, flat)).reshape(f.shape)


def rise_time_10_90_s(t_s, step) -> float:
    """10–90 % rise time of a sampled step response that settles at 1: the first crossings of
    0.1 and 0.9, each interpolated linearly between samples."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(step, dtype=float)

    def crossing(level):
        idx = np.flatnonzero(y >= level)
        if idx.size == 0:
            raise ValueError(f"the step response never reaches {level:.0%}")
        k = int(idx[0])
        if k == 0:
            return float(t[0])
        return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))

    return crossing(0.9) - crossing(0.1)


def _grid(model):
    """(sample rate, number of points) of the transform: fine enough for the rise, long
    enough for the slowest ringing to die out before the transform wraps it round."""
    e = model.design.electronics
    fc = e.lpf_cutoff_hz
    fs = min(e.fs_hz, max(400.0 * fc, 8.0 * max(e.lpf_notches_hz, default=0.0)))
    decay_s = [64.0 / fc]  # the low-pass (its order raises the settling by a few 1/fc at most)
    decay_s += [40.0 * e.lpf_notch_q / (np.pi * fn) for fn in e.lpf_notches_hz]
    zw = model.zeta * 2.0 * np.pi * model.frequencies_hz
    decay_s.append(float(np.max(20.0 / zw[zw > 0])) if np.any(zw > 0) else 0.0)
    n = int(2 ** np.ceil(np.log2(max(fs * max(decay_s), 1024))))
    if n > MAX_STEP_POINTS:  # a slower grid, as long
        fs *= MAX_STEP_POINTS / n
        n = MAX_STEP_POINTS
    return fs, n


def reading_step_response(model, mass_flow_kg_s: float | None = None) -> StepResponse:
    """The reading's response to a unit flow step (:func:`flow_response` transformed).

    H_read is sampled on the grid of a real FFT of n points at rate fs (fs at least 400 times
    the cut-off, n·/fs long enough that the low-pass, the notches and the tube's modes have rung
    out); its inverse FFT is the impulse response and its running sum the step response.
    """
    fs, n = _grid(model)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    h = np.fft.irfft(flow_response(model, f, mass_flow_kg_s), n)
    step = np.cumsum(h)
    t = np.arange(n) / fs
    return StepResponse(t_s=t, step=step, rise_time_s=rise_time_10_90_s(t, step),
                        overshoot=max(float(np.max(step)) - 1.0, 0.0))


def reading_rise_time_s(model, mass_flow_kg_s: float | None = None) -> float:
    """10–90 % rise time of the reading to a flow step, s (:func:`reading_step_response`)."""
    return reading_step_response(model, mass_flow_kg_s).rise_time_s


def filter_rise_time_s(electronics) -> float:
    """10–90 % rise time of the demodulation filter alone, s: a step through its sections
    (:func:`dsp.filters.step_rise_time_10_90`)."""
    return step_rise_time_10_90(demod_sos(electronics), electronics.fs_hz)
