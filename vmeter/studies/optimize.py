"""Design optimisation: minimise the vibration flow error σ_Δφ/S under constraints.

Variables: a few window and sensor parameters (dotted design keys, see
:func:`vmeter.studies.spec.apply_overrides`) within geometry bounds and, with a
:class:`FilterSpace`, the demodulation filter: its cut-off, its order (an integer) and one
on/off switch per notch at the candidate's nearest leak offsets |f_i − f₃|
(:func:`vmeter.frequency.demod_filter.leak_offsets_hz`).  Constraints:
``S ≥ min_sensitivity`` (default: the base design's S), ``f_act ≤ max_f_act_hz`` (100 Hz, the
end of the criteria's flat part), the reading's 10–90 % rise time to a flow step
``≤ max_rise_s`` (:func:`vmeter.frequency.reading_response.reading_rise_time_s`) and the
study validity rules (mode separation, actuation on the twist mode;
:mod:`vmeter.studies.evaluate`).  The cost is ``log10(σ_Δφ/S)`` plus penalties that grow with
the constraint violation, so infeasible designs are ranked, not discarded (differential
evolution needs an ordering).

:func:`filter_front` then trades σ_Δφ against the rise time for the chosen geometry: every
filter of a grid over the same space, and its Pareto front.

``scipy.optimize.differential_evolution`` evaluates each generation as one batch: its
``workers=`` map is :meth:`distributed.Client.map` + ``gather``, so the population runs on the
Dask workers (a worker lost mid-generation has its tasks rescheduled by the scheduler).
"""

from __future__ import annotations

import dataclasses
import itertools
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
#: Design keys of the filter's variables (the notch switches follow them, see FilterSpace).
CUTOFF_KEY, ORDER_KEY = "electronics.lpf_cutoff_hz", "electronics.lpf_order"


@dataclass(frozen=True)
class FilterSpace:
    """The demodulation filter as design variables.

    Attributes
    ----------
    cutoff_hz : (float, float)
        Bounds of the low-pass cut-off, Hz.
    order : (int, int)
        Bounds of its order (both included).
    n_notches : int
        Switches for notches at the candidate's ``n_notches`` nearest leak offsets (0: none).
    notch_q : float
        Quality factor of every notch.
    """

    cutoff_hz: tuple[float, float] = (1.0, 20.0)
    order: tuple[int, int] = (1, 8)
    n_notches: int = 2
    notch_q: float = 5.0

    def __post_init__(self):
        lo, hi = self.cutoff_hz
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise InputDataError(f"cut-off range: must be 0 < low <= high Hz, got {lo:g}, {hi:g}")
        olo, ohi = self.order
        if not (int(olo) == olo and int(ohi) == ohi and 1 <= olo <= ohi <= 12):
            raise InputDataError(f"order range: must be whole numbers 1 <= low <= high <= 12, "
                                 f"got {olo}, {ohi}")
        if not (int(self.n_notches) == self.n_notches and 0 <= self.n_notches <= 8):
            raise InputDataError(f"notches: must be a whole number 0..8, got {self.n_notches}")
        if not (math.isfinite(self.notch_q) and self.notch_q > 0):
            raise InputDataError(f"notch Q: must be a finite number > 0, got {self.notch_q}")

    @property
    def keys(self) -> tuple[str, ...]:
        """Names of the variables: the cut-off and order keys, then ``notch.leak_1`` …"""
        return (CUTOFF_KEY, ORDER_KEY, *(f"notch.leak_{i + 1}" for i in range(self.n_notches)))

    @property
    def bounds(self) -> tuple[tuple[float, float], ...]:
        """Bounds of :attr:`keys` (a switch: 0 … 1)."""
        return (tuple(map(float, self.cutoff_hz)), tuple(map(float, self.order)),
                *([(0.0, 1.0)] * self.n_notches))

    @property
    def integrality(self) -> tuple[bool, ...]:
        """Which of :attr:`keys` take whole values (the order and the switches)."""
        return (False, True, *([True] * self.n_notches))


def with_filter(design, model, cutoff_hz: float, order: int, notch_switches=(),
                notch_q: float = 5.0):
    """``design`` with this demodulation filter, and its model (``model`` is ``design``'s;
    the filter changes no mode).  A switch that is on puts a notch at the leak offset of the
    same rank (nearest first); a design with fewer leak offsets has fewer notches."""
    from vmeter.frequency.demod_filter import leak_offsets_hz
    from vmeter.model.design import validate

    offs = leak_offsets_hz(model) if any(notch_switches) else ()
    notches = tuple(f for f, on in zip(offs, notch_switches) if on)
    e = dataclasses.replace(design.electronics, lpf_cutoff_hz=float(cutoff_hz),
                            lpf_order=int(round(order)), lpf_notches_hz=notches,
                            lpf_notch_q=float(notch_q) if notches else design.electronics.lpf_notch_q)
    d = dataclasses.replace(design, electronics=e)
    validate(d)
    return d, dataclasses.replace(model, design=d)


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
    #: The filter as design variables (None: the base design's filter, fixed).
    filter: FilterSpace | None = None
    #: Upper bound on the reading's 10–90 % rise time to a flow step, s (None: no bound).
    max_rise_s: float | None = None

    def evaluate(self, design, model=None) -> dict:
        """:func:`evaluate_design` of ``design`` on this problem's spectrum and compensation,
        with the reading's flow-step response (``rise_time_s``, ``overshoot``) and filter
        (``lpf_cutoff_hz``, ``lpf_order``, ``lpf_notches_hz``); a design that
        :func:`vmeter.frequency.design_check.check_design` refuses (the meter would not run it)
        is not ``valid``."""
        from vmeter.frequency.design_check import check_design
        from vmeter.frequency.reading_response import reading_step_response
        from vmeter.model import build_model

        model = build_model(design) if model is None else model
        row = evaluate_design(design, [self.spectrum], self.axis, self.min_separation_hz,
                              self.compensate, self.compensate_youngs_error, model=model)
        if row["valid"]:  # the time-domain meter refuses what check_design refuses
            try:
                check_design(design, model)
            except DesignError as exc:
                row.update(valid=False, reason=f"design check: {exc}")
        e = design.electronics
        try:
            step = reading_step_response(model)
            rise, over = step.rise_time_s, step.overshoot
        except ValueError:  # a response that never reaches 90 %
            rise, over = math.inf, math.nan
        row.update(rise_time_s=rise, overshoot=over, lpf_cutoff_hz=e.lpf_cutoff_hz,
                   lpf_order=e.lpf_order, lpf_notches_hz=list(e.lpf_notches_hz))
        return row

    @property
    def all_keys(self) -> tuple[str, ...]:
        """The variables: :attr:`keys`, then the filter's (:attr:`FilterSpace.keys`)."""
        return self.keys + (self.filter.keys if self.filter else ())

    @property
    def all_bounds(self) -> tuple[tuple[float, float], ...]:
        """Bounds of :attr:`all_keys`."""
        return self.bounds + (self.filter.bounds if self.filter else ())

    def design_of(self, x):
        """The design and model of a parameter vector over :attr:`all_keys`."""
        from vmeter.model import build_model

        n = len(self.keys)
        design = apply_overrides(self.base, self.overrides(x[:n]))
        model = build_model(design)
        if self.filter is None:
            return design, model
        cut, order, *switches = (float(v) for v in x[n:])
        return with_filter(design, model, cut, order, [v >= 0.5 for v in switches],
                           self.filter.notch_q)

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
        design, model = problem.design_of(x)
        row = problem.evaluate(design, model)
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
    if problem.max_rise_s is not None and row["rise_time_s"] > problem.max_rise_s:
        c += 2.0 + 10.0 * min(row["rise_time_s"] / problem.max_rise_s - 1.0, 10.0)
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
    #: The variables' values (geometry keys, and the filter's when it varies).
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
    if problem.filter is not None:
        kwargs["integrality"] = [False] * len(problem.keys) + list(problem.filter.integrality)
    res = scipy.optimize.differential_evolution(
        cost, bounds=list(problem.all_bounds), args=(problem,), maxiter=maxiter,
        popsize=popsize, seed=seed, tol=tol, polish=False, init="sobol", x0=x0, **kwargs,
    )
    ov = {k: float(v) for k, v in zip(problem.all_keys, res.x, strict=True)}
    design, model = problem.design_of(res.x)
    row = problem.evaluate(design, model)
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


def filter_front(problem: Problem, design, n_cutoffs: int = 9,
                 space: FilterSpace | None = None) -> tuple[list[dict], list[dict]]:
    """σ_Δφ against the reading's rise time for ``design``'s geometry over a filter space.

    Every filter of a grid — ``n_cutoffs`` cut-offs spaced evenly in log over
    :attr:`FilterSpace.cutoff_hz`, every order, every on/off pattern of the notches — is
    evaluated with :meth:`Problem.evaluate` (one model: the filter changes no mode).  The space
    is ``space``, else the problem's, else :class:`FilterSpace`'s defaults.

    Returns
    -------
    rows, front : list of dict
        All rows (valid or not), and the valid ones that no other valid row beats in both
        flow error and rise time (:func:`vmeter.studies.pareto.rise_time_front`), in order of
        increasing rise time.
    """
    from vmeter.model import build_model
    from vmeter.studies.pareto import rise_time_front

    space = space or problem.filter or FilterSpace()
    model = build_model(design)
    lo, hi = space.cutoff_hz
    cutoffs = np.geomspace(lo, hi, n_cutoffs) if hi > lo else np.array([lo])
    orders = range(int(space.order[0]), int(space.order[1]) + 1)
    rows = []
    for cut, order, switches in itertools.product(
            cutoffs, orders, itertools.product((False, True), repeat=space.n_notches)):
        try:
            d, m = with_filter(design, model, float(cut), order, switches, space.notch_q)
            row = problem.evaluate(d, m)
        except (DesignError, ValueError, np.linalg.LinAlgError):
            continue
        if problem.max_rise_s is not None:
            row["within_max_rise"] = bool(row["rise_time_s"] <= problem.max_rise_s)
        rows.append(row)
    return rows, rise_time_front(rows, problem.spectrum[0])


def step_check(design, model=None, t_step_s: float | None = None,
               flows_kg_s: tuple[float, float] | None = None) -> dict:
    """A flow step through the time-domain meter against the predicted rise time.

    The meter (drive loop, plant, demodulator; sensor noise off) runs four times, the flow
    stepping at instants an eighth of a drive period apart, so that the step's image at 2·f₃
    (:mod:`vmeter.frequency.reading_response`) takes four phases a quarter turn apart and
    cancels in the mean of the four normalised readings; that mean's 10–90 % rise time is
    compared with :func:`~vmeter.frequency.reading_response.reading_rise_time_s`.  The reading is
    sampled at least 40 times per predicted rise time (the output rate raised when the design's
    is slower; the filter, which runs at the full rate, is the same).

    Returns
    -------
    dict
        ``predicted_rise_s``, ``simulated_rise_s`` (the mean's), ``ratio``, ``within_2pct``,
        ``single_step_rises_s`` (each of the four), ``output_rate_hz``, ``t_step_s``.
    """
    from vmeter.frequency.reading_response import reading_step_response, rise_time_10_90_s
    from vmeter.frequency.transfer import actuation_frequency_hz
    from vmeter.instrument.meter import MeterConfig, VirtualMeter
    from vmeter.instrument.simulation import run_meter
    from vmeter.model import build_model

    model = build_model(design) if model is None else model
    pred = reading_step_response(model)
    e = design.electronics
    rate = e.output_rate_hz
    while rate * pred.rise_time_s < 40 and rate * 2 <= e.fs_hz / 2:
        rate *= 2
    if e.fs_hz / rate != int(e.fs_hz / rate):  # a rate the full rate divides
        rate = e.fs_hz / math.floor(e.fs_hz / rate)
    if rate != e.output_rate_hz:
        design = dataclasses.replace(design, electronics=dataclasses.replace(e, output_rate_hz=rate))
        model = dataclasses.replace(model, design=design)
    f1, f2 = flows_kg_s or (0.1 * design.flow.nominal_max_kg_s, 0.5 * design.flow.nominal_max_kg_s)
    settle = 3.0 + 10.0 * pred.rise_time_s if t_step_s is None else float(t_step_s)
    after = 2.0 + 20.0 * pred.rise_time_s
    f_drive = actuation_frequency_hz(model, f1)
    grid = np.arange(-0.02, after - 0.05, 0.25 / rate)
    curves, rises = [], []
    for k in range(4):
        ts = settle + k / (8.0 * f_drive)
        meter = VirtualMeter(design, MeterConfig(sensor_noise=False), model=model)
        r = run_meter(meter, ts + after, flow_kg_s=lambda t, ts=ts: np.where(t < ts, f1, f2),
                      progress=False)
        t = r.t_s - ts
        y = (r.reading_kg_s - f1) / (f2 - f1)
        curves.append(np.interp(grid, t, y))
        rises.append(rise_time_10_90_s(t[t > 0], y[t > 0]))
    sim = rise_time_10_90_s(grid, np.mean(curves, axis=0))
    ratio = sim / pred.rise_time_s
    return {"predicted_rise_s": pred.rise_time_s, "simulated_rise_s": sim, "ratio": ratio,
            "within_2pct": bool(abs(ratio - 1.0) <= 0.02), "single_step_rises_s": rises,
            "output_rate_hz": rate, "t_step_s": settle}


def findings(problem: Problem, design) -> list:
    """The findings (:class:`~vmeter.assessment.findings.Finding`) of this problem's spectrum
    for ``design``: what makes its σ_Δφ weaker than it looks, or unknowable."""
    from vmeter.assessment.floor_log import assess_design, assess_psd
    from vmeter.model import build_model

    model = build_model(design)
    name, f, psd, *rest = problem.spectrum
    log = rest[0] if rest else None
    r = (assess_design(log, model) if log is not None else
         assess_psd(f, psd, problem.axis, model, source=f"the spectrum {name}"))
    return list(r["warnings"])
