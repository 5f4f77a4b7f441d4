"""Whether a design can give a sensible reading: the check every command makes when it loads one.

:func:`check_design` builds the design's model (from the on-disk cache) and refuses, with one
:class:`~vmeter.errors.DesignError` line, a design whose sensitivity S (Eq 12) would make its
readings wrong:

* an actuation mode at or above :data:`ZOH_LIMIT` · fs (the discrete plant cannot run it), or a
  model without a Coriolis mode below that limit (too few modes, or all of them dropped);
* a tube that loses stability (divergence or flutter of Eq 10) at a flow up to the design's
  mass flow or its full scale ``flow.nominal_max_kg_s``;
* an S whose sign is not the one a small forward flow gives, or whose magnitude is outside the
  band the one-mode Coriolis estimate and the design's other Coriolis modes allow
  (:func:`coriolis_terms`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmeter.errors import DesignError
from vmeter.frequency import transfer
from vmeter.model.modal import ReducedModel

#: Modes at or above this fraction of the sample rate are not resolved by the ZOH plant: the
#: meter drops them (:func:`vmeter.instrument.plant.check_nyquist`).
ZOH_LIMIT = 0.45
#: Slack of the magnitude band around the modal estimate, beyond what the other modes allow:
#: damping, the flow's Φ² stiffness and the drive's small frequency shift at the S flow.
BAND_SLACK = 1.25
#: Flows (equal steps up to the largest the design names) at which flutter is looked for.
STABILITY_PROBES = 4


@dataclass(frozen=True)
class SensitivityCheck:
    """What :func:`check_design` compared.

    Attributes
    ----------
    sensitivity_rad_s_kg : float
        S of Eq 12 at 1 % of the design's full scale (:func:`vmeter.frequency.transfer.sensitivity`),
        on the modes the meter runs.
    one_mode_rad_s_kg : float
        The one-mode Coriolis estimate: the leading term of Eq 12 from the Coriolis mode with
        the largest contribution (:func:`coriolis_terms`).
    coriolis_mode : int
        That mode's 1-based index.
    modal_sum_rad_s_kg : float
        The first-order sum over every kept mode (its sign is a forward flow's).
    band_rad_s_kg : (float, float)
        The magnitudes S may have: the one-mode estimate times (1 ∓ r), r the other modes'
        share, widened by :data:`BAND_SLACK`.
    model : ReducedModel
        The model the meter runs (modes at or above :data:`ZOH_LIMIT` · fs dropped).
    """

    sensitivity_rad_s_kg: float
    one_mode_rad_s_kg: float
    coriolis_mode: int
    modal_sum_rad_s_kg: float
    band_rad_s_kg: tuple[float, float]
    model: ReducedModel


def coriolis_terms(model: ReducedModel) -> np.ndarray:
    """Each mode's first-order share of S (Eq 12's terms, rad·s/kg), the actuation mode's 0.

    Driven at resonance ω_a, the actuation mode's velocity jω_a·z_a pushes mode c through the
    Coriolis coupling −Φ·G_ca (Eq 6); undamped and to first order in Φ,
    ``z_c = −jω_a·Φ·G_ca·z_a / (ω_c² − ω_a²)``, and Δφ = 2·Im(y_cor/y_act) (Eq 11) gives
    ``S_c = −2·ω_a·G_ca·Γ_cor,c / (Γ_act,a·(ω_c² − ω_a²))`` with Γ the rows of Eq 8–9.
    """
    a = model.act_mode
    w = model.omega_rad_s
    c_act, c_cor = model.C_y
    den = c_act[a] * (w**2 - w[a] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -2.0 * w[a] * model.G_red[:, a] * c_cor / den
    s[a] = 0.0
    return np.where(np.isfinite(s), s, 0.0)


def zoh_modes(model: ReducedModel, fs_hz: float) -> np.ndarray:
    """0-based indices of the modes below :data:`ZOH_LIMIT` · fs (those the meter runs)."""
    return np.flatnonzero(model.frequencies_hz < ZOH_LIMIT * fs_hz)


def _growth(model: ReducedModel, phi: float) -> float:
    """max Re λ of Eq 10 at Φ less a round-off allowance (> 0: a growing mode)."""
    lam = np.linalg.eigvals(model.state_space(phi).A)
    return float(np.max(lam.real) - 1e-9 * np.max(np.abs(lam)))


def divergence_flow_kg_s(model: ReducedModel) -> float:
    """The flow at which the tube buckles statically (divergence), kg/s; inf if it never does.

    λ = 0 is an eigenvalue of Eq 10 exactly when K_red + Φ²·N_red is singular (damping and the
    Coriolis term multiply λ): with ν the most negative eigenvalue of Ω⁻¹·N_red·Ω⁻¹ that is at
    Φ² = −1/ν.
    """
    inv_w = 1.0 / model.omega_rad_s
    nu = np.linalg.eigvalsh(inv_w[:, None] * model.N_red * inv_w[None, :])
    return float(1.0 / np.sqrt(-nu[0])) if nu[0] < 0 else float("inf")


def stability_limit(model: ReducedModel, phi_max_kg_s: float, probes: int = STABILITY_PROBES):
    """Where the tube first loses stability between zero flow and ``phi_max_kg_s``, or None.

    Divergence is found exactly (:func:`divergence_flow_kg_s`); a growing oscillation
    (flutter) is looked for at ``probes`` equal flow steps.  The onset itself is then found by
    :func:`vmeter.frequency.transfer.modes_at_flow`, as ``vmeter modes`` reports it.

    Returns
    -------
    StabilityOnset or None
    """
    phi_max = abs(float(phi_max_kg_s))
    if phi_max == 0 or model.fe.fluid_mass_per_m <= 0:
        return None
    phi_div = divergence_flow_kg_s(model)
    bad = phi_max if phi_div <= phi_max else None
    for k in range(1, probes + 1):
        if bad is not None:
            break
        if _growth(model, phi_max * k / probes) > 0:
            bad = phi_max * k / probes
    if bad is None:
        return None
    onset = transfer.modes_at_flow(model, bad).onset
    if onset is None:  # (between the continuation's steps): the static onset
        onset = transfer.StabilityOnset(
            kind="divergence", mass_flow_kg_s=phi_div, mode=model.act_mode + 1,
            velocity_u=abs(transfer.flow_velocity_u(model, phi_div)), frequency_hz=0.0)
    return onset


def flow_beyond_stability(onset, mass_flow_kg_s: float, what: str = "mass flow") -> str:
    """The one line that refuses a flow at or beyond the onset of instability."""
    verb = "diverges (static buckling)" if onset.kind == "divergence" else "flutters"
    return (f"{what} {abs(mass_flow_kg_s):g} kg/s: beyond the tube's stability, it {verb} at "
            f"{abs(onset.mass_flow_kg_s):.6g} kg/s (u = v·L·sqrt(m_f/EI) = "
            f"{onset.velocity_u:.4f}, mode {onset.mode}); no drive frequency or sensitivity "
            "there")


def check_design(design, model: ReducedModel | None = None) -> SensitivityCheck:
    """Refuse a design that cannot give a sensible reading; the model and S when it can.

    Parameters
    ----------
    design : Design
        With an empty tube (fluid density 0) only the sample rate is checked: there is no S.
    model : ReducedModel, optional
        A prebuilt model of ``design`` (built from the on-disk cache when not given).

    Returns
    -------
    SensitivityCheck

    Raises
    ------
    DesignError
        One line naming the key and what is wrong (module docstring).
    """
    from vmeter.model.cache import cached_model

    if model is None:
        model = cached_model(design)
    fs = design.electronics.fs_hz
    keep = zoh_modes(model, fs)
    limit = ZOH_LIMIT * fs
    if model.act_mode not in keep:
        raise DesignError(
            f"electronics.fs_hz = {fs:g} Hz: the actuation mode ({model.f_act_hz:.1f} Hz) is "
            f"above {ZOH_LIMIT:g}·fs = {limit:.4g} Hz, where the sampled plant cannot run it "
            f"(fs_hz must exceed {model.f_act_hz / ZOH_LIMIT:.4g} Hz)")
    run = model if keep.size == model.n_modes else model.select_modes(keep)
    if model.fe.fluid_mass_per_m <= 0:  # an empty tube: no flow, no Coriolis coupling, no S
        return SensitivityCheck(sensitivity_rad_s_kg=float("nan"),
                                one_mode_rad_s_kg=float("nan"), coriolis_mode=0,
                                modal_sum_rad_s_kg=float("nan"),
                                band_rad_s_kg=(float("nan"), float("nan")), model=run)
    act = run.modes[run.act_mode]
    if act.plane != "out-of-plane":  # the actuator's twist mode is not among the modes kept
        raise DesignError(
            f"model.n_modes = {design.model.n_modes}: too few modes to hold the actuation mode "
            f"(the best candidate, mode {act.index} at {act.frequency_hz:.1f} Hz, moves across "
            "the sensors' direction, not along it)")
    kept = [m for m in run.modes if m.role == "coriolis"]
    if not kept:
        have = ", ".join(f"{m.frequency_hz:.1f} Hz {m.role}" for m in run.modes)
        dropped = model.n_modes - run.n_modes
        why = (f"{dropped} at or above {ZOH_LIMIT:g}·fs = {limit:.4g} Hz dropped"
               if dropped else "too few modes")
        raise DesignError(
            f"model.n_modes = {design.model.n_modes}: no Coriolis mode in the model ({why}; "
            f"kept: {have}): the sensitivity S (Eq 12) needs the actuation mode and the "
            "Coriolis mode it drives")
    flow = design.flow
    phi_max = max(abs(flow.mass_flow_kg_s), flow.nominal_max_kg_s)
    onset = stability_limit(model, phi_max)
    if onset is not None:
        if abs(onset.mass_flow_kg_s) <= abs(flow.mass_flow_kg_s):
            raise DesignError(flow_beyond_stability(onset, flow.mass_flow_kg_s))
        raise DesignError(flow_beyond_stability(onset, flow.nominal_max_kg_s,
                                                "flow.nominal_max_kg_s"))
    terms = coriolis_terms(run)
    c = int(np.argmax(np.abs(terms)))
    one = float(terms[c])
    total = float(np.sum(terms))
    r = float(np.sum(np.abs(terms)) - abs(one)) / abs(one)
    band = (max(0.0, 1.0 - r) * abs(one) / BAND_SLACK, (1.0 + r) * abs(one) * BAND_SLACK)
    s = float(transfer.sensitivity(run))
    at = f"at 1 % of flow.nominal_max_kg_s = {flow.nominal_max_kg_s:g} kg/s"
    est = (f"the one-mode Coriolis estimate (Eq 12's leading term, mode {c + 1} at "
           f"{run.frequencies_hz[c]:.1f} Hz) is {one:.4g} rad·s/kg")
    if not np.isfinite(s) or s == 0 or np.sign(s) != np.sign(total):
        raise DesignError(
            f"flow.nominal_max_kg_s: S = {s:.4g} rad·s/kg {at} has the wrong sign for a "
            f"forward flow ({est}): readings would have the wrong sign")
    if not band[0] <= abs(s) <= band[1]:
        raise DesignError(
            f"flow.nominal_max_kg_s: S = {s:.4g} rad·s/kg {at} is outside "
            f"{band[0]:.4g}..{band[1]:.4g} rad·s/kg, the band its modes allow ({est})")
    return SensitivityCheck(sensitivity_rad_s_kg=s, one_mode_rad_s_kg=one,
                            coriolis_mode=c + 1, modal_sum_rad_s_kg=total,
                            band_rad_s_kg=band, model=run)
