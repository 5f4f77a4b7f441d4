"""Frequency-domain analysis of a reduced meter model (§3.1–3.3).

* :func:`actuation_frequency_hz` — the drive frequency: where y_act lags M_act by 90° (ω₃).
* :func:`sensitivity` — S of Eq 12, rad·s/kg, from Δφ = 2·Im(Y_cor/Y_act) (Eq 11 in phasor form).
* :func:`frequency_response` — every output × input of Eq 10 at any frequencies.
* :func:`transmissibility` — T_Δφ,a0 (Eq 14) for one casing axis, with or without the phase
  demodulation and its low-pass (Fig 6).
* :func:`sigma_dphi`, :func:`cumulative_rms` — Eq 16 and its running value over frequency.

Responses are evaluated from one eigendecomposition of A, so 10⁴ frequencies cost a few
hundred microseconds.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from dsp import spectra
from dsp.filters import lowpass_response
from vmeter.model.modal import AXES, INPUTS, OUTPUTS, ReducedModel


@dataclass(frozen=True)
class _Modal:
    lam: np.ndarray  # eigenvalues of A
    CW: np.ndarray  # C·W (outputs × states)
    WiB: np.ndarray  # W⁻¹·B (states × inputs)


# Eigendecompositions per (model, flow).  Keyed by id() but holding a weak reference that is
# checked on every hit: an id can be reused once a model is freed.
_CACHE: dict[tuple[int, float], tuple[weakref.ref, _Modal]] = {}


def _modal(model: ReducedModel, mass_flow_kg_s: float) -> _Modal:
    key = (id(model), float(mass_flow_kg_s))
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is model:
        return hit[1]
    ss = model.state_space(mass_flow_kg_s)
    lam, W = np.linalg.eig(ss.A)
    WiB = np.linalg.solve(W, ss.B)
    out = _Modal(lam=lam, CW=ss.C @ W, WiB=WiB)
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[key] = (weakref.ref(model), out)
    return out


def _axis_index(axis: str) -> int:
    if axis not in AXES:
        raise ValueError(f"unknown casing axis {axis!r} (use one of {', '.join(AXES)})")
    return 1 + AXES.index(axis)


def frequency_response(model: ReducedModel, f_hz, mass_flow_kg_s: float = 0.0,
                       output: str | None = None, input: str | None = None) -> np.ndarray:
    """H(j2πf) of Eq 10.

    Returns an array of shape (nf, 4, 7) (outputs × inputs, see ``OUTPUTS``/``INPUTS``), or
    (nf,) when both ``output`` and ``input`` are named.
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    m = _modal(model, mass_flow_kg_s)
    r = 1.0 / (2j * np.pi * f[:, None] - m.lam[None, :])  # (nf, ns)
    if output is not None and input is not None:
        c = m.CW[OUTPUTS.index(output)]
        b = m.WiB[:, INPUTS.index(input)]
        # einsum, not ``@``: a multi-threaded BLAS gemv is ~10× slower at this size
        return np.einsum("fs,s->f", r, c * b)
    return np.einsum("os,fs,si->foi", m.CW, r, m.WiB)


def actuation_frequency_hz(model: ReducedModel, mass_flow_kg_s: float = 0.0) -> float:
    """The frequency where y_act lags the actuator moment by 90° (the drive loop's lock point)."""
    f0 = model.f_act_hz

    def phase_err(f):
        h = frequency_response(model, f, mass_flow_kg_s, "y_act", "M_act")[0]
        return np.angle(h * 1j)  # zero when h = −j·|h|

    lo, hi = f0 * 0.97, f0 * 1.03
    try:
        import scipy.optimize  # loaded on first use: a meter run need not import it at start

        return float(scipy.optimize.brentq(phase_err, lo, hi, xtol=1e-10))
    except ValueError:
        return f0


def dphi_at(model: ReducedModel, f_hz: float, mass_flow_kg_s: float) -> float:
    """Δφ = 2·Im(Y_cor/Y_act) (Eq 11) when driven at f_hz with no casing motion."""
    h = frequency_response(model, f_hz, mass_flow_kg_s)[0]
    return float(2.0 * np.imag(h[1, 0] / h[0, 0]))


def sensitivity(model: ReducedModel, mass_flow_kg_s: float | None = None) -> float:
    """S of Eq 12: Δφ at ω₃ per unit mass flow, rad·s/kg.

    Evaluated at ``mass_flow_kg_s`` (default: 1 % of the design's nominal maximum), at the
    actuation resonance for that flow.
    """
    phi = 0.01 * model.design.flow.nominal_max_kg_s if mass_flow_kg_s is None else float(mass_flow_kg_s)
    if phi == 0:
        raise ValueError("sensitivity needs a non-zero mass flow")
    f3 = actuation_frequency_hz(model, phi)
    return dphi_at(model, f3, phi) / phi


def transmissibility(model: ReducedModel, f_hz, axis: str = "ay", demod: bool = True,
                     mass_flow_kg_s: float = 0.0, f_drive_hz: float | None = None) -> np.ndarray:
    """T_Δφ,a0 (Eq 14) for one casing axis, rad per (m/s²) (or per rad/s² for rotations).

    ``T = 2/|y_act| · T_ycor,a0`` with |y_act| the actuation amplitude the drive loop holds.
    With ``demod`` the phase demodulation shifts a disturbance at f to |f − f₃| and its
    low-pass weighs it by H(f − f₃) (Fig 6).
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    t = 2.0 / model.design.actuator.amplitude_m * frequency_response(
        model, f, mass_flow_kg_s, "y_cor", INPUTS[_axis_index(axis)]
    )
    if demod:
        e = model.design.electronics
        f3 = actuation_frequency_hz(model, mass_flow_kg_s) if f_drive_hz is None else f_drive_hz
        t = t * lowpass_response(f - f3, e.lpf_cutoff_hz, e.lpf_order, e.fs_hz)
    return t


def _check_psd(f_hz, psd):
    f = np.asarray(f_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    if f.ndim != 1 or f.shape != p.shape or f.size < 2:
        raise ValueError("frequency and PSD must be 1-D arrays of the same length (≥ 2)")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(p))):
        raise ValueError("frequency and PSD must be finite")
    if np.any(np.diff(f) <= 0):
        raise ValueError("frequencies must be increasing")
    if np.any(p < 0):
        raise ValueError("PSD must be >= 0")
    return f, p


#: Most points of the refined integration grid of Eq 16.
MAX_GRID_POINTS = 400_000


def integration_grid(model: ReducedModel, f_hz, demod: bool = True) -> np.ndarray:
    """The PSD's frequencies plus enough points between them to resolve every peak of |T|².

    Near mode i, |T|² changes on the scale max(ζ_i·f_i, |f − f_i|) (a resonance); with the
    demodulator also on max(f_c, |f − f₃|) (its low-pass).  Every interval of the PSD's grid is
    split so that its steps are at most 1/8 of the smallest of these scales, taken at its ends
    and at any resonance inside it; at most :data:`MAX_GRID_POINTS` points in all.
    """
    f = np.asarray(f_hz, dtype=float)
    centres = model.frequencies_hz
    widths = np.maximum(model.zeta * centres, 1e-9)
    if demod:
        e = model.design.electronics
        centres = np.append(centres, model.f_act_hz)
        widths = np.append(widths, e.lpf_cutoff_hz)

    def scale(x):
        out = np.full(x.shape, np.inf)
        for c, w in zip(centres, widths):  # a loop over the few modes beats a 2-D reduction
            np.minimum(out, np.maximum(w, np.abs(x - c)), out=out)
        return out

    a, b = f[:-1], f[1:]
    step = np.minimum(scale(a), scale(b))
    for c, w in zip(centres, widths):  # an interval holding a resonance: its width rules
        i = np.searchsorted(a, c) - 1
        if 0 <= i < a.size and a[i] < c < b[i]:
            step[i] = min(step[i], w)
    n_sub = np.ceil((b - a) / (step / 8.0)).astype(np.int64)
    total = int(n_sub.sum())
    if total > MAX_GRID_POINTS:
        n_sub = np.maximum(1, (n_sub * (MAX_GRID_POINTS / total)).astype(np.int64))
    if np.all(n_sub == 1):
        return f
    # intervals split into n_sub equal steps
    k = np.repeat(np.arange(a.size), n_sub)
    j = np.arange(k.size) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)
    grid = a[k] + (b - a)[k] * (j / n_sub[k])
    return np.append(grid, f[-1])


def cumulative_sigma_dphi(model: ReducedModel, f_hz, psd, axis: str = "ay", demod: bool = True,
                          mass_flow_kg_s: float = 0.0) -> np.ndarray:
    """Running σ_Δφ(f) = sqrt(∫₀^f |T|²·PSD dν) at the PSD's frequencies (Eq 16), rad.

    The PSD is taken as linear between its points (so its own trapezoid RMS is kept) and the
    integral is evaluated on :func:`integration_grid`, so a coarse PSD does not miss the narrow
    peaks of |T|².
    """
    f, p = _check_psd(f_hz, psd)
    grid = integration_grid(model, f, demod)
    t2 = np.abs(transmissibility(model, grid, axis, demod, mass_flow_kg_s)) ** 2
    cum = spectra.cumulative_rms(grid, t2 * np.interp(grid, f, p))
    return cum[np.searchsorted(grid, f)]


#: Old name of :func:`cumulative_sigma_dphi`; only vmeter/offline.py still calls it (offline
#: stream): remove when it does not.
cumulative_rms = cumulative_sigma_dphi


def sigma_dphi(model: ReducedModel, f_hz, psd, axis: str = "ay", demod: bool = True,
               mass_flow_kg_s: float = 0.0) -> float:
    """σ_Δφ of Eq 16: RMS phase error caused by an acceleration PSD along one axis, rad."""
    return float(cumulative_sigma_dphi(model, f_hz, psd, axis, demod, mass_flow_kg_s)[-1])


def flat_psd(rms: float, f_lo_hz: float = 10.0, f_hi_hz: float = 500.0, n: int = 4000):
    """A flat acceleration PSD of the given RMS over [f_lo, f_hi] (the paper's multisine band)."""
    f = np.linspace(f_lo_hz, f_hi_hz, n)
    return f, np.full(n, rms**2 / (f_hi_hz - f_lo_hz))
