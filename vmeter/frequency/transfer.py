"""Frequency-domain analysis of a reduced meter model (§3.1–3.3).

* :func:`actuation_frequency_hz` — the drive frequency: where y_act lags M_act by 90° (ω₃).
* :func:`sensitivity` — S of Eq 12, rad·s/kg, from Δφ = 2·Im(Y_cor/Y_act) (Eq 11 in phasor form).
* :func:`frequency_response` — every output × input of Eq 10 at any frequencies.
* :func:`transmissibility` — T_Δφ,a0 (Eq 14) for one casing axis, with or without the phase
  demodulation and its low-pass (Fig 6).
* :func:`sigma_dphi`, :func:`cumulative_sigma_dphi` (:func:`cumulative_sigma_dphi_on_grid`) — Eq 16
  and its running value over frequency.

Responses are evaluated from one eigendecomposition of A, so 10⁴ frequencies cost a few
hundred microseconds.

On a design whose casing sits on a mount (``[casing]`` and ``[mount]``), the state space is
that of :func:`vmeter.model.mount.mounted_state_space`: the inputs a0 are then the floor's
acceleration, which reaches the tube through the mount and the casing (with the tube's reaction
on the casing); otherwise a0 is the casing's acceleration, which is the floor's on a rigid mount.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from dsp import spectra
from dsp.filters import lowpass_response, lowpass_sos  # noqa: F401  (lowpass_response re-exported)
from dsp.scipy_subset import bisect
from vmeter.errors import check_accel_m_s2
from vmeter.frequency.demod_filter import demod_response, demod_sos
from vmeter.model import mount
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
    ss = mount.mounted_state_space(model, mass_flow_kg_s)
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
    """H(j2πf) of Eq 10 (of the meter on its mount when the design has one: a0 the floor's).

    Returns an array of shape (nf, 4, 7) (outputs × inputs, see ``OUTPUTS``/``INPUTS``), or
    (nf,) when both ``output`` and ``input`` are named.
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    m = _modal(model, mass_flow_kg_s)
    r = 1.0 / (2j * np.pi * f[:, None] - m.lam[None, :])  # (nf, ns)
    if output is not None and input is not None:
        c = m.CW[OUTPUTS.index(output)]
        b = m.WiB[:, INPUTS.index(input)]
        # einsum, not ``@``: a multi-threaded BLAS gemv is much slower at this size
        return np.einsum("fs,s->f", r, c * b)
    return np.einsum("os,fs,si->foi", m.CW, r, m.WiB)


def actuation_frequency_hz(model: ReducedModel, mass_flow_kg_s: float = 0.0) -> float:
    """The frequency where y_act lags the actuator moment by 90° (the drive loop's lock point):
    bisection of the phase within ±3 % of the actuation mode's frequency (its frequency when
    the phase does not change sign there)."""
    f0 = model.f_act_hz

    def phase_err(f):
        h = frequency_response(model, f, mass_flow_kg_s, "y_act", "M_act")[0]
        return np.angle(h * 1j)  # zero when h = −j·|h|

    root = bisect(phase_err, f0 * 0.97, f0 * 1.03, xtol=1e-10)
    return f0 if root is None else root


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


def lowpass_delay_s(design) -> float:
    """Group delay at DC of the demodulator's filter (low-pass and notches, s): the reading lags
    its input by it (the sweep estimates, live and offline, align with it)."""
    from dsp.transmissibility import dc_group_delay_s  # (not on a meter run's import path)

    e = design.electronics
    return dc_group_delay_s(demod_sos(e), e.fs_hz)


def transmissibility(model: ReducedModel, f_hz, axis: str = "ay", demod: bool = True,
                     mass_flow_kg_s: float = 0.0, f_drive_hz: float | None = None) -> np.ndarray:
    """T_Δφ,a0 (Eq 14) for one casing axis, rad per (m/s²) (or per rad/s² for rotations); the
    floor's axis when the design's casing sits on a mount.

    ``T = 2/|y_act| · T_ycor,a0`` with |y_act| the actuation amplitude the drive loop holds.
    With ``demod`` the phase demodulation shifts a disturbance at f to |f − f₃| and its
    filter (low-pass and notches, :func:`vmeter.frequency.demod_filter.demod_response`) weighs
    it by H(f − f₃) (Fig 6).
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    t = 2.0 / model.design.actuator.amplitude_m * frequency_response(
        model, f, mass_flow_kg_s, "y_cor", INPUTS[_axis_index(axis)]
    )
    if demod:
        e = model.design.electronics
        f3 = actuation_frequency_hz(model, mass_flow_kg_s) if f_drive_hz is None else f_drive_hz
        t = t * demod_response(e, f - f3)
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
    demodulator also on max(f_c, |f − f₃|) (its low-pass) and, for a notch at f_n of quality q,
    on max(f_n/q, |f − f₃ ∓ f_n|); on a mounted casing also near each resonance of the casing
    on its mount.  Every interval of the PSD's grid is
    split so that its steps are at most 1/8 of the smallest of these scales, taken at its ends
    and at any resonance inside it; at most :data:`MAX_GRID_POINTS` points in all.
    """
    f = np.asarray(f_hz, dtype=float)
    centres = model.frequencies_hz
    widths = np.maximum(model.zeta * centres, 1e-9)
    f_mount, w_mount = mount.resonances(model.design)
    centres, widths = np.append(centres, f_mount), np.append(widths, w_mount)
    if demod:
        e = model.design.electronics
        centres = np.append(centres, model.f_act_hz)
        widths = np.append(widths, e.lpf_cutoff_hz)
        for fn in e.lpf_notches_hz:
            centres = np.append(centres, [model.f_act_hz - fn, model.f_act_hz + fn])
            widths = np.append(widths, [fn / e.lpf_notch_q] * 2)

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
    f, _ = _check_psd(f_hz, psd)
    grid, cum = cumulative_sigma_dphi_on_grid(model, f_hz, psd, axis, demod, mass_flow_kg_s)
    return cum[np.searchsorted(grid, f)]


def cumulative_sigma_dphi_on_grid(model: ReducedModel, f_hz, psd, axis: str = "ay",
                                  demod: bool = True, mass_flow_kg_s: float = 0.0):
    """Running σ_Δφ(f) (Eq 16) on :func:`integration_grid`, the fine grid it is integrated on.

    Where the error builds up (its quantiles, its densest frequency) is read off this curve: at
    the PSD's own points alone it would depend on how many points the PSD was given.

    Returns
    -------
    grid_hz, cumulative_rad : ndarray
        The grid (it holds the PSD's frequencies) and σ_Δφ from ``f_hz[0]`` up to each point.
    """
    f, p = _check_psd(f_hz, psd)
    grid = integration_grid(model, f, demod)
    t2 = np.abs(transmissibility(model, grid, axis, demod, mass_flow_kg_s)) ** 2
    return grid, spectra.cumulative_rms(grid, t2 * np.interp(grid, f, p))


def sigma_dphi(model: ReducedModel, f_hz, psd, axis: str = "ay", demod: bool = True,
               mass_flow_kg_s: float = 0.0) -> float:
    """σ_Δφ of Eq 16: RMS phase error caused by an acceleration PSD along one axis, rad."""
    return float(cumulative_sigma_dphi(model, f_hz, psd, axis, demod, mass_flow_kg_s)[-1])


def eq16_bin_weights(model: ReducedModel, f_hz, axis: str = "ay", demod: bool = True,
                     mass_flow_kg_s: float = 0.0) -> np.ndarray:
    """Weights ``W`` with ``σ²_Δφ = Σ W_k·PSD_k`` for a PSD given on ``f_hz`` (Eq 16).

    :func:`cumulative_sigma_dphi` integrates |T|² times the PSD taken as linear between its
    points, by trapezoids on :func:`integration_grid`; that integral is linear in the PSD's
    values, and ``W_k`` is the share of bin k: the same sum, weight by weight.
    """
    f = np.asarray(f_hz, dtype=float)
    _check_psd(f, np.zeros_like(f))
    grid = integration_grid(model, f, demod)
    t2 = np.abs(transmissibility(model, grid, axis, demod, mass_flow_kg_s)) ** 2
    tw = np.zeros(grid.size)  # trapezoid weights of the grid
    dg = np.diff(grid)
    tw[:-1] += 0.5 * dg
    tw[1:] += 0.5 * dg
    seg = np.clip(np.searchsorted(f, grid, side="right") - 1, 0, f.size - 2)
    lam = np.clip((grid - f[seg]) / (f[seg + 1] - f[seg]), 0.0, 1.0)
    a = tw * t2
    return (np.bincount(seg, a * (1.0 - lam), minlength=f.size)
            + np.bincount(seg + 1, a * lam, minlength=f.size))


def flat_psd(rms: float, f_lo_hz: float = 10.0, f_hi_hz: float = 500.0, n: int = 4000):
    """A flat acceleration PSD of the given RMS over [f_lo, f_hi] (the paper's multisine band)."""
    rms = check_accel_m_s2(rms, "RMS acceleration", zero_ok=True)
    f = np.linspace(f_lo_hz, f_hi_hz, n)
    return f, np.full(n, rms**2 / (f_hi_hz - f_lo_hz))


# ---------------------------------------------------------------------------------------------
# Modes at flow: eigenvalues of the state space of Eq 10 at Φ


@dataclass(frozen=True)
class ModesAtFlow:
    """Natural frequencies and damping ratios of the reduced model at one mass flow.

    Mode ``i`` is the continuation from zero flow of the model's mode ``i`` (its eigenvalue
    followed in small flow steps), so the order is that of ``model.modes``.  With
    ``λ`` the mode's eigenvalue in the upper half plane: ``frequency_hz = |λ|/2π`` (the
    undamped natural frequency; at Φ = 0 exactly ``model.frequencies_hz``) and
    ``damping_ratio = −Re λ / |λ|`` (python-control's ``damp`` convention; < 0 is a growing mode).

    Attributes
    ----------
    mass_flow_kg_s : float
    eigenvalues : ndarray of complex, shape (n_modes,)
    frequency_hz, damping_ratio : ndarray, shape (n_modes,)
    frequency_zero_flow_hz : ndarray, shape (n_modes,)
    onset : StabilityOnset or None
        Where the tube first loses stability between zero flow and ``mass_flow_kg_s``
        (None when it is stable at every flow up to it).
    """

    mass_flow_kg_s: float
    eigenvalues: np.ndarray
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    frequency_zero_flow_hz: np.ndarray
    onset: "StabilityOnset | None"


@dataclass(frozen=True)
class StabilityOnset:
    """The lowest flow at which an eigenvalue of Eq 10 crosses into Re λ > 0.

    ``kind`` is 'divergence' (a real eigenvalue: the static buckling of a straight pipe) or
    'flutter' (a complex pair: an oscillation that grows); ``mode`` is the 1-based index of the
    zero-flow mode that goes unstable; ``velocity_u`` is Païdoussis' dimensionless flow velocity
    ``u = v·L·sqrt(m_f/EI)`` with L the tube's length (2π for a clamped–clamped pipe's divergence).
    """

    kind: str
    mass_flow_kg_s: float
    mode: int
    velocity_u: float
    frequency_hz: float


def flow_velocity_u(model: ReducedModel, mass_flow_kg_s: float) -> float:
    """Païdoussis' dimensionless flow velocity u = v·L·sqrt(m_f/EI) = Φ·L/sqrt(m_f·EI) (of
    tube A, with its share of the flow, for a dual-tube design)."""
    d = model.design
    m_f = model.fe.fluid_mass_per_m
    if m_f <= 0:
        return 0.0
    ro, ri = d.tube.outer_diameter_m / 2, d.tube.inner_diameter_m / 2
    ei = d.material.youngs_modulus_pa * np.pi / 4 * (ro**4 - ri**4)
    nodes = model.fe.mesh.nodes_m[model.fe.mesh.tube_slices()[0]]  # tube A's (a pair's first)
    length = float(np.sum(np.linalg.norm(np.diff(nodes, axis=0), axis=1)))
    share = 1.0 if d.pair is None else float(d.pair.flow_fractions[0])  # tube A's flow
    return float(mass_flow_kg_s) * share * length / np.sqrt(m_f * ei)


def _eig_upper(model: ReducedModel, phi: float):
    """Eigenvalues of A(Φ) (all 2n) and the candidates a mode can own: the upper half plane
    and the real axis (a diverged pair), with the z-part of their eigenvectors, normalised."""
    a = model.state_space(phi).A
    lam, w = np.linalg.eig(a)
    keep = lam.imag >= -1e-9 * np.max(np.abs(lam))
    z = w[: model.n_modes, keep]
    z = z / np.linalg.norm(z, axis=0)
    return lam, lam[keep], z


def _unstable_growth(lam: np.ndarray) -> float:
    """max Re λ less a round-off allowance (> 0: a growing mode)."""
    return float(np.max(lam.real) - 1e-9 * np.max(np.abs(lam)))


def modes_at_flow(model: ReducedModel, mass_flow_kg_s: float, steps: int = 64) -> ModesAtFlow:
    """Frequencies and damping ratios of every mode at a mass flow (eigenvalues of Eq 10).

    Each of the 2n eigenvalues is followed from zero flow in ``steps`` equal flow steps, matched
    from step to step by the eigenvectors' overlap and the eigenvalues' distance (an assignment,
    so two modes that cross keep their identity).  When an eigenvalue reaches Re λ > 0 on the way,
    the onset is bracketed on the step grid and found by bisection (:class:`StabilityOnset`).
    """
    import scipy.optimize as so

    phi_end = model.check_flow(mass_flow_kg_s)
    lam_all0, lam0, z0 = _eig_upper(model, 0.0)
    # zero-flow pairing: mode i owns the eigenvalue nearest +i·ω_i(1−ζ²)^½ − ζω (upper half)
    w0 = model.omega_rad_s
    target = -model.zeta * w0 + 1j * w0 * np.sqrt(1 - model.zeta**2)
    cost = np.abs(lam0[None, :] - target[:, None])
    rows, cols = so.linear_sum_assignment(cost)
    order = cols[np.argsort(rows)]
    lam, z = lam0[order], z0[:, order]
    onset = None
    prev_phi, prev_growth = 0.0, _unstable_growth(lam_all0)
    scale = max(float(np.max(np.abs(lam0))), 1e-300)
    for k in range(1, steps + 1) if phi_end != 0 else ():
        phi = phi_end * k / steps
        lam_all, cand, z_c = _eig_upper(model, phi)
        mac = np.abs(z.conj().T @ z_c) ** 2  # overlap with the previous step's shapes
        dist = np.abs(lam[:, None] - cand[None, :]) / scale
        rows, cols = so.linear_sum_assignment((1.0 - mac) + dist)
        idx = cols[np.argsort(rows)]
        lam, z = cand[idx], z_c[:, idx]
        growth = _unstable_growth(lam_all)
        if onset is None and prev_growth <= 0 < growth:
            onset = _find_onset(model, prev_phi, phi)
        prev_phi, prev_growth = phi, growth
    mag = np.abs(lam)
    freq, zeta = mag / (2 * np.pi), -lam.real / np.maximum(mag, 1e-300)
    if phi_end == 0:  # exactly the model's (|λ| = ω to round-off)
        freq, zeta = model.frequencies_hz.copy(), model.zeta.copy()
    return ModesAtFlow(
        mass_flow_kg_s=phi_end, eigenvalues=lam, frequency_hz=freq,
        damping_ratio=zeta,
        frequency_zero_flow_hz=model.frequencies_hz.copy(), onset=onset,
    )


def _find_onset(model: ReducedModel, lo: float, hi: float) -> StabilityOnset:
    """Bisect on max Re λ between a stable ``lo`` and an unstable ``hi`` flow."""
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _unstable_growth(_eig_upper(model, mid)[0]) > 0:
            hi = mid
        else:
            lo = mid
        if abs(hi - lo) <= 1e-12 * abs(hi):
            break
    _, lam_hi, z_hi = _eig_upper(model, hi)
    i = int(np.argmax(lam_hi.real))
    # which zero-flow mode: the largest modal participation in the growing eigenvector
    mode = int(np.argmax(np.abs(z_hi[:, i]))) + 1
    kind = "divergence" if abs(lam_hi[i].imag) <= 1e-6 * np.max(np.abs(lam_hi)) else "flutter"
    phi = 0.5 * (lo + hi)
    return StabilityOnset(kind=kind, mass_flow_kg_s=phi, mode=mode,
                          velocity_u=abs(flow_velocity_u(model, phi)),
                          frequency_hz=float(abs(lam_hi[i].imag) / (2 * np.pi)))
