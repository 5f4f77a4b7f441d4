"""Design optimisation: minimise the vibration flow error σ_Δφ/S under constraints.

Variables: a few window and sensor parameters (dotted design keys, see
:func:`vmeter.studies.spec.apply_overrides`) within geometry bounds.  Constraints:
``S ≥ min_sensitivity`` (default: the base design's S), ``f_act ≤ max_f_act_hz`` (100 Hz, the
end of the criteria's flat part) and the study validity rules (mode
separation, actuation on the twist mode; :mod:`vmeter.studies.evaluate`).  The cost is
``log10(σ_Δφ/S)`` plus penalties that grow with the constraint violation, so infeasible
designs are ranked, not discarded (differential evolution needs an ordering).

``scipy.optimize.differential_evolution`` evaluates each generation as one batch: its
``workers=`` map is :meth:`distributed.Client.map` + ``gather``, so the population runs on the
Dask workers (a worker lost mid-generation has its tasks rescheduled by the scheduler).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from vmeter.errors import DesignError, InputDataError
from vmeter.studies.evaluate import evaluate_design
from vmeter.studies.spec import apply_overrides

#: Default variables and bounds (metres).
DEFAULT_BOUNDS = {
    "tube.window.top_width_m": (0.030, 0.064),
    "tube.window.bottom_width_m": (0.030, 0.064),
    "tube.window.height_m": (0.025, 0.064),
    "tube.window.leg_height_m": (0.025, 0.064),
    "sensors.offset_m": (0.006, 0.030),
}
#: Cost of a design that cannot be built at all.
INVALID_COST = 10.0


@dataclass(frozen=True)
class Problem:
    """A design optimisation: parameters, bounds, the spectrum and the constraints."""

    base: object  # Design
    keys: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    spectrum: tuple  # (name, f_hz, psd) or (name, f_hz, psd, log) (see evaluate_design)
    axis: str = "ay"
    min_sensitivity: float = 0.0
    min_separation_hz: float = 10.0
    #: Keep f_act in the flat part of the criteria (≤ 100 Hz), so the optimum does not rest on
    #: the assumed fall of the curves above 100 Hz (vmeter.floor).
    max_f_act_hz: float = 100.0
    #: Rank with vibration compensation ("model": what the filter leaves, with the design's
    #: accelerometer and a model off by ``compensate_youngs_error``).
    compensate: str = "off"
    compensate_youngs_error: float = 0.0

    def evaluate(self, design) -> dict:
        """:func:`evaluate_design` of ``design`` on this problem's spectrum and compensation."""
        return evaluate_design(design, [self.spectrum], self.axis, self.min_separation_hz,
                               self.compensate, self.compensate_youngs_error)

    def check_spectrum(self) -> None:
        """Refuse a spectrum that cannot tell the base design's flow error (it would make
        every design's cost invalid): one line with the reason."""
        row = self.evaluate(self.base)
        name = self.spectrum[0]
        if not math.isfinite(row[f"sigma_dphi_rad:{name}"]):
            from vmeter.assessment.floor_log import assess_design, assess_psd
            from vmeter.model import build_model

            model = build_model(self.base)
            log = self.spectrum[3] if len(self.spectrum) > 3 else None
            r = (assess_design(log, model) if log is not None else
                 assess_psd(self.spectrum[1], self.spectrum[2], self.axis, model,
                            source=f"the spectrum {name}"))
            why = next((w.message for w in r["warnings"] if w.blocks), "no finite σ_Δφ")
            raise InputDataError(f"spectrum {name}: cannot tell the flow error of the base "
                                 f"design: {why}")

    def overrides(self, x) -> dict[str, float]:
        """The design overrides of a parameter vector ``x``."""
        return {k: float(v) for k, v in zip(self.keys, x, strict=True)}


def cost(x, problem: Problem) -> float:
    """log10 of the flow error (kg/s) plus constraint penalties."""
    try:
        design = apply_overrides(problem.base, problem.overrides(x))
        row = problem.evaluate(design)
    except (DesignError, ValueError, np.linalg.LinAlgError):
        return INVALID_COST
    err = row[f"flow_error_kg_s:{problem.spectrum[0]}"]
    s = row["sensitivity_rad_s_kg"]
    if not (math.isfinite(err) and err > 0 and s > 0):
        return INVALID_COST
    c = math.log10(err)
    if problem.min_sensitivity > 0 and s < problem.min_sensitivity:
        c += 2.0 + 10.0 * (1.0 - s / problem.min_sensitivity)
    if row["f_act_hz"] > problem.max_f_act_hz:
        c += 2.0 + 10.0 * (row["f_act_hz"] / problem.max_f_act_hz - 1.0)
    if not row["valid"]:
        c += 2.0
        sep, need = row["separation_hz"], max(problem.min_separation_hz, 2.0 * design.electronics.lpf_cutoff_hz)
        if math.isfinite(sep) and sep < need:
            c += 2.0 * (1.0 - sep / need)
    return c


@dataclass
class OptimizeResult:
    """The best design found, its row and the optimiser's report."""

    design: object
    overrides: dict[str, float]
    row: dict
    base_row: dict
    cost: float
    n_evaluations: int
    message: str

    @property
    def improvement(self) -> float:
        """Base design's flow error / optimised design's flow error."""
        col = next(k for k in self.row if k.startswith("flow_error_kg_s:"))
        return self.base_row[col] / self.row[col]


def optimize_design(problem: Problem, client=None, maxiter: int = 20, popsize: int = 8,
                    seed: int = 0, tol: float = 1e-3, x0=None) -> OptimizeResult:
    """Differential evolution over ``problem``; generations evaluated on ``client`` if given."""
    base_row = problem.evaluate(problem.base)
    kwargs = {}
    if client is not None:
        def dask_map(func, xs):
            futs = client.map(func, [np.asarray(x) for x in xs], pure=False, retries=3)
            return client.gather(futs)

        kwargs["workers"] = dask_map
        kwargs["updating"] = "deferred"
    res = scipy.optimize.differential_evolution(
        cost, bounds=list(problem.bounds), args=(problem,), maxiter=maxiter, popsize=popsize,
        seed=seed, tol=tol, polish=False, init="sobol", x0=x0, **kwargs,
    )
    ov = problem.overrides(res.x)
    design = apply_overrides(problem.base, ov)
    row = problem.evaluate(design)
    return OptimizeResult(design=design, overrides=ov, row=row, base_row=base_row,
                          cost=float(res.fun), n_evaluations=int(res.nfev), message=str(res.message))


def time_domain_check(design, spectrum, predicted_kg_s: float, axis: str = "ay",
                      duration_s: float = 60.0, seed: int = 0, compensate: str = "off",
                      youngs_error_rel: float = 0.0) -> dict:
    """Run the time-domain meter on the floor spectrum and compare its reading error.

    With ``compensate="model"`` the meter runs the model compensation filter (its model off by
    ``youngs_error_rel`` in Young's modulus) with its displacement-sensor noise off: what the
    compensation leaves is then far below that noise floor, which the prediction leaves out.

    Returns ``{"simulated_kg_s", "predicted_kg_s", "ratio", "within_15pct", "dphi_rms_rad",
    "duration_s"}``.
    """
    from vmeter.instrument import simulate

    name, f, psd = spectrum[:3]
    config = None
    if compensate != "off":
        from vmeter.instrument.compensation import CompensationConfig, mismatched_design
        from vmeter.instrument.meter import MeterConfig

        cd = mismatched_design(design, youngs_error_rel) if youngs_error_rel else None
        config = MeterConfig(seed=seed, sensor_noise=False,
                             compensation=CompensationConfig(kind=compensate, model_design=cd))
    summary = simulate(design, duration_s, 0.0, psd=(f, psd), axis=axis, seed=seed, config=config)
    sim = float(summary.reading_rms_error_kg_s)
    ratio = sim / predicted_kg_s if predicted_kg_s > 0 else math.inf
    return {"simulated_kg_s": sim, "predicted_kg_s": predicted_kg_s,
            "ratio": ratio, "within_15pct": bool(abs(ratio - 1.0) <= 0.15),
            "dphi_rms_rad": float(getattr(summary, "dphi_rms_rad", math.nan)), "duration_s": duration_s}
