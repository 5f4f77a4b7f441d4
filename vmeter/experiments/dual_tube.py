"""A dual-tube meter against its single tube: what the relative sensors reject of each casing
axis, and how a mismatch between the tubes lets the casing motion back in.

Both are evaluated with Eq 16 under Table 1 experiment 4's spectrum (flat 10–500 Hz,
0.149 m/s² RMS; the same numbers in rad/s² for a rotation axis).  The single tube is tube A
alone as its own meter (:func:`vmeter.model.design.single_tube_of`), carrying the whole flow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmeter.experiments.disturbances import table1_disturbances
from vmeter.frequency import transfer
from vmeter.model.design import Design, single_tube_of, with_pair_mismatch
from vmeter.model.modal import AXES

#: The wall mismatch at which :func:`wall_mismatch_slope` evaluates the slope.
SLOPE_WALL_REL = 0.01


def exp4_psd() -> tuple[np.ndarray, np.ndarray]:
    """Table 1 experiment 4's acceleration PSD, (frequency in Hz, (m/s²)²/Hz)."""
    dist = next(d for d in table1_disturbances() if d.experiment == 4)
    return dist.psd()


@dataclass(frozen=True)
class AxisRejection:
    """One casing axis: σ_Δφ (Eq 16) of the pair and of its single tube under one spectrum.

    Attributes
    ----------
    axis : str
    pair_rad, single_rad : float
    """

    axis: str
    pair_rad: float
    single_rad: float

    @property
    def ratio(self) -> float:
        """pair / single (nan when the single tube's is zero)."""
        return self.pair_rad / self.single_rad if self.single_rad > 0 else float("nan")

    def as_dict(self) -> dict:
        """Plain-data form."""
        return {"axis": self.axis, "pair_rad": self.pair_rad, "single_rad": self.single_rad,
                "ratio": self.ratio}


def _model(design: Design):
    from vmeter.model.cache import cached_model

    return cached_model(design)


def axis_rejection(design: Design, model=None, single_model=None, psd=None,
                   mass_flow_kg_s: float | None = None) -> tuple[AxisRejection, ...]:
    """σ_Δφ of a pair and of its single tube for each casing axis (Eq 16, demodulated).

    Parameters
    ----------
    design : Design
        A dual-tube design.
    model, single_model : ReducedModel, optional
        Prebuilt models of the pair and of :func:`single_tube_of` it.
    psd : (f_hz, psd), optional
        The spectrum along each axis (default :func:`exp4_psd`).
    mass_flow_kg_s : float, optional
        Default: the design's flow.
    """
    model = model if model is not None else _model(design)
    single_model = single_model if single_model is not None else _model(single_tube_of(design))
    f, p = exp4_psd() if psd is None else psd
    phi = design.flow.mass_flow_kg_s if mass_flow_kg_s is None else float(mass_flow_kg_s)
    return tuple(AxisRejection(ax, transfer.sigma_dphi(model, f, p, ax, mass_flow_kg_s=phi),
                               transfer.sigma_dphi(single_model, f, p, ax, mass_flow_kg_s=phi))
                 for ax in AXES)


def mismatch_sigma_dphi(design: Design, wall_rel: float = 0.0, added_mass_kg: float = 0.0,
                        axis: str = "ay", psd=None) -> float:
    """σ_Δφ (Eq 16) along ``axis`` of the pair with tube B's wall ``1 + wall_rel`` times tube
    A's and ``added_mass_kg`` on tube B (:func:`vmeter.model.design.with_pair_mismatch`)."""
    d = with_pair_mismatch(design, wall_rel, added_mass_kg)
    f, p = exp4_psd() if psd is None else psd
    return transfer.sigma_dphi(_model(d), f, p, axis, mass_flow_kg_s=d.flow.mass_flow_kg_s)


def wall_mismatch_slope(design: Design, wall_rel: float = SLOPE_WALL_REL) -> float:
    """dσ_Δφ/dε under Table 1 experiment 4 along a_y, rad per unit relative wall mismatch ε of
    tube B: σ_Δφ at ``wall_rel`` less that of the equal pair, over ``wall_rel`` (σ_Δφ rises
    linearly with ε from an equal pair, whose relative sensors reject a_y)."""
    return (mismatch_sigma_dphi(design, wall_rel) - mismatch_sigma_dphi(design, 0.0)) / wall_rel
