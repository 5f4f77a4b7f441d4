"""Tolerance studies: manufacturing tolerances drawn for N samples of one design, and the
distribution of S (Eq 12) and σ_Δφ (Eq 16) they give on one floor, with the share of samples
that fail a stated limit.

A tolerance spec is a TOML file::

    name = "default-tolerances"
    base = "default"              # "dual" (the shipped dual-tube design) or a design TOML
    floor = "VC-C"                # a floor curve name, a PSD CSV or an .mcap recording
    axis = "ay"                   # casing axis the floor acts along
    n = 1000                      # samples
    seed = 0
    min_separation_hz = 10.0      # validity of each sample (vmeter.studies.evaluate)

    [limits]                      # a sample fails when it exceeds any limit, or is not valid
    max_sigma_dphi_rad = 5e-6
    max_sensitivity_deviation_rel = 0.02   # |S − S_nominal| / S_nominal
    max_flow_error_kg_s = 1e-8             # σ_Δφ / S

    [tolerances."tube.wall_m"]
    dist = "normal"               # "normal": sigma / sigma_rel; "uniform": half_width / half_width_rel
    sigma_rel = 0.02

    [tolerances."material.youngs_modulus_pa"]
    dist = "uniform"
    half_width = 4e9

    [tolerances."sensors.position_m"]     # each sensor moved along the tube by its own draw
    dist = "normal"
    sigma = 50e-6

A tolerance key is a numeric design key (:func:`~vmeter.studies.spec.apply_overrides`:
``tube.wall_m``, ``tube.outer_diameter_m``, ``material.youngs_modulus_pa``, …), one point's
shift along the tube (``sensors.point1_shift_m`` …) or ``sensors.position_m`` /
``actuator.position_m``: both points of the pair, each with its own draw.  A dual-tube design
adds ``tube_a.field`` and ``tube_b.field`` (one tube: ``tube_b.wall_m``), ``tubes.field`` (each
tube its own draw; ``tube.field`` is one draw that both equal tubes share) and
``pair.wall_mismatch_rel`` (tube B's wall ``(1 + δ)`` times its own: the tube mismatch, δ
absolute).  A drawn value is
``nominal + δ`` (``sigma``, ``half_width``: SI units of the key) or ``nominal·(1 + δ)``
(``sigma_rel``, ``half_width_rel``), δ ~ N(0, σ²) or U(−h, h).

Draws are reproducible: the δ of sample ``i`` for the design key ``k`` comes from its own
generator, seeded by ``(seed, i, hash(k))`` (:func:`sample_rng`), so a sample's draw does not
depend on the number of workers, the order in which samples finish, a resumption, N, or on
which other keys the spec varies.  Every sample is a study point keyed by
:func:`~vmeter.studies.spec.point_key`, evaluated on Dask and resumed from ``results.csv`` like
any study (:func:`~vmeter.studies.runner.evaluate_points`); the nominal design is one more
point.

The distribution (:func:`summarize`): median, P5 and P95 (numpy's linear-interpolation
percentiles) of S, |S − S_nominal|/S_nominal, σ_Δφ and σ_Δφ/S over the valid samples, and the
fail share with its exact (Clopper–Pearson) 95 % interval.  A sample that is not a valid meter
(:mod:`vmeter.studies.evaluate`) counts as failing.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vmeter.errors import DesignError
from vmeter.model.design import Design, load_design
from vmeter.model.modal import AXES
from vmeter.studies.cluster import SCHEDULER_TIMEOUT_S
from vmeter.studies.spec import (
    MISMATCH_KEY,
    SHIFT_KEYS,
    StudySpecError,
    apply_overrides,
    check_keys,
    load_spec_file,
)

#: Pair keys: each point of the pair shifted along the tube by its own draw.
POSITION_KEYS = {"sensors.position_m": ("sensors.point1_shift_m", "sensors.point2_shift_m"),
                 "actuator.position_m": ("actuator.point1_shift_m", "actuator.point2_shift_m")}
#: The limits a ``[limits]`` table may give (a sample fails when it exceeds one).
LIMIT_KEYS = ("max_sigma_dphi_rad", "max_sensitivity_deviation_rel", "max_flow_error_kg_s")
#: Most samples a spec may ask for.
MAX_SAMPLES = 1_000_000
#: Fewer valid samples than this and P95 rests on a handful of values (``few_samples``).
MIN_SAMPLES_FOR_P95 = 20
SAMPLES_FILE = "samples.csv"
SUMMARY_FILE = "tolerances.json"


@dataclass(frozen=True)
class Tolerance:
    """One tolerance: a design key, its distribution and its width (absolute or relative)."""

    key: str
    dist: str  # "normal" or "uniform"
    #: σ of a normal, half-width of a uniform: SI units of the key, or relative to the nominal.
    width: float
    relative: bool = False

    def override_keys(self) -> tuple[str, ...]:
        """The design keys this tolerance draws (a pair key draws one per point, a
        ``tubes.`` key one per tube)."""
        if self.key.startswith("tubes."):
            rest = self.key[len("tubes."):]
            return (f"tube_a.{rest}", f"tube_b.{rest}")
        return POSITION_KEYS.get(self.key, (self.key,))

    def delta(self, rng: np.random.Generator) -> float:
        """One draw of δ."""
        if self.dist == "normal":
            return float(rng.normal(0.0, self.width))
        return float(rng.uniform(-self.width, self.width))

    def value(self, nominal: float, rng: np.random.Generator) -> float:
        """One drawn value of the key, from its nominal value."""
        d = self.delta(rng)
        return nominal * (1.0 + d) if self.relative else nominal + d


@dataclass(frozen=True)
class Limits:
    """The pass/fail limits (None: not limited)."""

    max_sigma_dphi_rad: float | None = None
    max_sensitivity_deviation_rel: float | None = None
    max_flow_error_kg_s: float | None = None

    def given(self) -> dict[str, float]:
        """The limits that are set."""
        return {k: getattr(self, k) for k in LIMIT_KEYS if getattr(self, k) is not None}


@dataclass(frozen=True)
class ToleranceSpec:
    """A tolerance study (from TOML, :func:`load_tolerance_spec`)."""

    name: str
    base: Design
    floor: str
    tolerances: tuple[Tolerance, ...]
    n: int
    seed: int = 0
    axis: str = "ay"
    min_separation_hz: float = 10.0
    limits: Limits = field(default_factory=Limits)
    source_dir: str = "."
    #: σ_Δφ with vibration compensation ("off" or "model", ``vmeter study --compensate``) and
    #: the stated Young's-modulus error of the filter's model.
    compensate: str = "off"
    compensate_youngs_error: float = 0.0

    def override_keys(self) -> list[str]:
        """Every design key drawn, in spec order (the drawn columns of the results)."""
        return [k for t in self.tolerances for k in t.override_keys()]

    def draw(self, i: int) -> dict[str, float]:
        """The design overrides of sample ``i`` (0-based)."""
        out = {}
        for t in self.tolerances:
            for k in t.override_keys():
                out[k] = t.value(nominal_value(self.base, k), sample_rng(self.seed, i, k))
        return out

    def draws(self) -> list[dict[str, float]]:
        """The overrides of every sample, sample 0 first."""
        return [self.draw(i) for i in range(self.n)]


def sample_rng(seed: int, i: int, key: str) -> np.random.Generator:
    """The generator of sample ``i``'s draw of the design key ``key``: seeded by
    ``(seed, i, the first 8 bytes of SHA-256(key))``."""
    h = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
    return np.random.default_rng([int(seed), int(i), h])


def nominal_value(design: Design, key: str) -> float:
    """The base design's value of a tolerance's design key (0 for a point's shift and for
    the tube mismatch)."""
    if key in SHIFT_KEYS or key == MISMATCH_KEY:
        return 0.0
    obj: Any = design
    parts = key.split(".")
    if parts[0] in ("tube_a", "tube_b"):
        if design.pair is None:
            raise DesignError(f"{key}: needs a dual-tube design (a [pair])")
        obj = design.tube if parts[0] == "tube_a" else design.pair.tube_b_or(design.tube)
        parts = parts[1:]
    for part in parts:
        obj = getattr(obj, part)
    if isinstance(obj, tuple):
        obj = obj[0]
    return float(obj)


# ---------------------------------------------------------------------------------------------
# Spec files


def load_tolerance_spec(path: str | Path) -> ToleranceSpec:
    """Read and check a tolerance spec TOML; :class:`StudySpecError` with one clear line."""
    return load_spec_file(path, "tolerance spec", tolerance_spec_from_dict)


def tolerance_spec_from_dict(raw: dict[str, Any], source_dir: str | Path = ".",
                             default_name: str = "tolerances") -> ToleranceSpec:
    """A :class:`ToleranceSpec` from parsed TOML; :class:`StudySpecError` names a bad key."""
    known = {"name", "base", "floor", "axis", "n", "seed", "min_separation_hz", "limits",
             "tolerances"}
    check_keys(raw, known)
    src = Path(source_dir)
    base_raw = raw.get("base", "default")
    if not isinstance(base_raw, str):
        raise StudySpecError("base: must be 'default', 'dual' or a design file name")
    if base_raw == "dual":
        from vmeter.model.design import dual_design

        base = dual_design()
    else:
        base = load_design(None if base_raw == "default" else _resolve(src, base_raw))
    floor = raw.get("floor", "VC-C")
    if not isinstance(floor, str) or not floor:
        raise StudySpecError("floor: must be a floor curve name or a file name (one floor)")
    if Path(floor).suffix.lower() in (".csv", ".mcap"):
        floor = str(_resolve(src, floor))
    axis = raw.get("axis", "ay")
    if axis not in AXES:
        raise StudySpecError(f"axis: unknown casing axis {axis!r} (use one of {', '.join(AXES)})")
    n = raw.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_SAMPLES:
        raise StudySpecError(f"n: must be a whole number of samples in 1..{MAX_SAMPLES}, got {n!r}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudySpecError(f"seed: must be an integer >= 0, got {seed!r}")
    sep = raw.get("min_separation_hz", 10.0)
    if not _is_num(sep) or not sep >= 0:
        raise StudySpecError(f"min_separation_hz: must be a number >= 0, got {sep!r}")
    limits = _limits(raw.get("limits", {}))
    tol_raw = raw.get("tolerances")
    if not isinstance(tol_raw, dict) or not tol_raw:
        raise StudySpecError("tolerances: give at least one [tolerances.\"design.key\"] table")
    tols = tuple(_tolerance(k, v, base) for k, v in tol_raw.items())
    keys = [k for t in tols for k in t.override_keys()]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise StudySpecError(f"tolerances: {dup[0]} is drawn twice (a pair key and its point's key)")
    for k in keys:  # a tube's own draw would replace the shared one, not add to it
        if k.startswith(("tube_a.", "tube_b.")) and "tube." + k.split(".", 1)[1] in keys:
            raise StudySpecError(f"tolerances: tube.{k.split('.', 1)[1]} and {k} both drawn; "
                                 "a tube's own draw replaces the shared one (draw one of them)")
    return ToleranceSpec(name=str(raw.get("name", default_name)), base=base, floor=floor,
                         tolerances=tols, n=n, seed=seed, axis=axis,
                         min_separation_hz=float(sep), limits=limits, source_dir=str(src))


def _resolve(src: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else src / p


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _limits(v: Any) -> Limits:
    if not isinstance(v, dict):
        raise StudySpecError("limits: must be a table")
    for k, x in v.items():
        if k not in LIMIT_KEYS:
            raise StudySpecError(f"limits.{k}: unknown key (known: {', '.join(LIMIT_KEYS)})")
        if not _is_num(x) or not x > 0:
            raise StudySpecError(f"limits.{k}: must be a number > 0, got {x!r}")
    return Limits(**{k: float(x) for k, x in v.items()})


def _tolerance(key: str, v: Any, base: Design) -> Tolerance:
    where = f"tolerances.{key}"
    if not isinstance(v, dict):
        raise StudySpecError(f"{where}: must be a table with dist and sigma/half_width")
    dist = v.get("dist")
    widths = {"normal": ("sigma", "sigma_rel"), "uniform": ("half_width", "half_width_rel")}
    if dist not in widths:
        raise StudySpecError(f"{where}.dist: must be 'normal' or 'uniform', got {dist!r}")
    allowed = {"dist", *widths[dist]}
    for k in v:
        if k not in allowed:
            raise StudySpecError(f"{where}.{k}: unknown key for a {dist} tolerance "
                                 f"(known: {', '.join(sorted(allowed))})")
    given = [k for k in widths[dist] if k in v]
    if len(given) != 1:
        raise StudySpecError(f"{where}: give exactly one of {' or '.join(widths[dist])}")
    width = v[given[0]]
    if not _is_num(width) or not width >= 0:
        raise StudySpecError(f"{where}.{given[0]}: must be a number >= 0, got {width!r}")
    relative = given[0].endswith("_rel")
    tol = Tolerance(key=key, dist=dist, width=float(width), relative=relative)
    for k in tol.override_keys():
        if relative and k in SHIFT_KEYS:
            raise StudySpecError(f"{where}: a position has no nominal to be relative to; "
                                 f"give {widths[dist][0]} in metres")
        if relative and k == MISMATCH_KEY:
            raise StudySpecError(f"{where}: the mismatch is itself relative (tube B's wall over "
                                 f"tube A's, less 1); give {widths[dist][0]}")
        try:
            x = nominal_value(base, k)
            apply_overrides(base, {k: x}, check=False)
        except (DesignError, AttributeError, TypeError, ValueError) as exc:
            msg = str(exc) if isinstance(exc, DesignError) else f"{k}: not a design parameter"
            raise StudySpecError(f"{where}: {msg}") from None
        if relative and x == 0.0:
            raise StudySpecError(f"{where}: the nominal value is 0; give {widths[dist][0]} "
                                 "in SI units")
    return tol


# ---------------------------------------------------------------------------------------------
# Statistics


def fail_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper–Pearson) interval of a share of ``k`` in ``n``
    (``scipy.stats.binomtest(k, n).proportion_ci(method="exact")``)."""
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)


def distribution(values) -> dict:
    """Median, P5, P95, mean, standard deviation and count of the finite ``values``."""
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if x.size == 0:
        return {"n": 0, "median": None, "p05": None, "p95": None, "mean": None, "std": None,
                "min": None, "max": None}
    p05, med, p95 = np.percentile(x, [5.0, 50.0, 95.0])
    return {"n": int(x.size), "median": float(med), "p05": float(p05), "p95": float(p95),
            "mean": float(x.mean()), "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
            "min": float(x.min()), "max": float(x.max())}


def sample_verdicts(rows: list[dict], nominal: dict, limits: Limits, floor: str) -> list[dict]:
    """Per sample: its S, deviation, σ_Δφ, flow error and which limits it fails.

    ``reasons`` lists ``invalid`` (not a valid meter, or σ_Δφ not known) and the names of the
    limits it exceeds; a sample passes when the list is empty.
    """
    s_nom = nominal.get("sensitivity_rad_s_kg", math.nan)
    out = []
    for r in rows:
        s = float(r.get("sensitivity_rad_s_kg", math.nan))
        sig = float(r.get(f"sigma_dphi_rad:{floor}", math.nan))
        fe = float(r.get(f"flow_error_kg_s:{floor}", math.nan))
        dev = abs(s - s_nom) / abs(s_nom) if math.isfinite(s) and s_nom else math.nan
        reasons = []
        if not r.get("valid") or not math.isfinite(sig):
            reasons.append("invalid")
        else:
            checks = {"max_sigma_dphi_rad": sig, "max_sensitivity_deviation_rel": dev,
                      "max_flow_error_kg_s": fe}
            reasons += [k for k, lim in limits.given().items() if not checks[k] <= lim]
        out.append({"sensitivity_rad_s_kg": s, "sensitivity_deviation_rel": dev,
                    "sigma_dphi_rad": sig, "flow_error_kg_s": fe, "valid": "invalid" not in reasons,
                    "reasons": reasons, "reason": r.get("reason", "")})
    return out


def summarize(spec: ToleranceSpec, rows: list[dict], nominal: dict,
              floor: str) -> tuple[dict, list]:
    """The distribution of the samples' S, σ_Δφ and flow error, the fail share, and the
    findings that qualify them.

    Parameters
    ----------
    rows : list of dict
        The result rows of the samples, sample 0 first (one per sample).
    nominal : dict
        The nominal design's row.
    floor : str
        The floor spectrum's name (the column suffix of the rows).

    Returns
    -------
    (dict, list of Finding)
        The summary (JSON: its ``warnings`` are the findings as dicts) and the findings:
        the floor assessment's codes with how many samples carry each, ``invalid_samples``
        (samples, or the nominal design, that are not valid meters) and ``few_samples``.
    """
    from vmeter.assessment.findings import CODES, Finding, as_dicts

    v = sample_verdicts(rows, nominal, spec.limits, floor)
    n = len(v)
    valid = [x for x in v if x["valid"]]
    n_fail = sum(1 for x in v if x["reasons"])
    lo, hi = fail_interval(n_fail, n) if n else (math.nan, math.nan)
    by_limit = {k: sum(1 for x in v if k in x["reasons"]) for k in ("invalid", *spec.limits.given())}
    findings = []
    codes = sorted({c for r in rows for c in _codes(r, floor)})
    for c in codes:
        k = sum(1 for r in rows if c in _codes(r, floor))
        findings.append(Finding(c, f"{k} of {n} samples on {floor}: {CODES[c]}"))
    if by_limit["invalid"]:
        reasons: dict[str, int] = {}
        for x in v:
            if "invalid" in x["reasons"]:
                why = (x["reason"] or "sigma_dphi unknown").split(";")[0].strip()
                reasons[why] = reasons.get(why, 0) + 1
        top = max(reasons, key=reasons.get)
        findings.append(Finding(
            "invalid_samples",
            f"{by_limit['invalid']} of {n} samples are not valid meters and count as failing "
            f"(most often: {top}, {reasons[top]}×); the distribution is of the valid ones"))
    if not nominal.get("valid"):
        findings.append(Finding(
            "invalid_samples",
            f"the nominal design is not a valid meter ({nominal.get('reason', '')}); the "
            "deviations of S are from its S all the same"))
    if len(valid) < MIN_SAMPLES_FOR_P95:
        findings.append(Finding(
            "few_samples",
            f"{len(valid)} valid samples: P95 rests on the largest one or two (use n >= "
            f"{MIN_SAMPLES_FOR_P95}, better hundreds)"))
    return {
        "name": spec.name, "design": spec.base.name, "floor": floor, "axis": spec.axis,
        "n": n, "seed": spec.seed, "valid": len(valid),
        "tolerances": [{"key": t.key, "dist": t.dist, "width": t.width, "relative": t.relative}
                       for t in spec.tolerances],
        "nominal": {"valid": bool(nominal.get("valid")),
                    "sensitivity_rad_s_kg": float(nominal.get("sensitivity_rad_s_kg", math.nan)),
                    "sigma_dphi_rad": float(nominal.get(f"sigma_dphi_rad:{floor}", math.nan)),
                    "flow_error_kg_s": float(nominal.get(f"flow_error_kg_s:{floor}", math.nan)),
                    "f_act_hz": float(nominal.get("f_act_hz", math.nan))},
        "sensitivity_rad_s_kg": distribution(x["sensitivity_rad_s_kg"] for x in valid),
        "sensitivity_deviation_rel": distribution(x["sensitivity_deviation_rel"] for x in valid),
        "sigma_dphi_rad": distribution(x["sigma_dphi_rad"] for x in valid),
        "flow_error_kg_s": distribution(x["flow_error_kg_s"] for x in valid),
        "limits": spec.limits.given(),
        "fail": {"count": n_fail, "share": n_fail / n if n else math.nan, "ci95": [lo, hi],
                 "interval": "Clopper-Pearson (exact)", "by_limit": by_limit},
        "warnings": as_dicts(findings),
    }, findings


def _codes(row: dict, floor: str) -> list[str]:
    """The floor-assessment finding codes of a result row (none when its cell is empty)."""
    v = row.get(f"warnings:{floor}", "")
    return [c for c in v.split(";") if c] if isinstance(v, str) else []


# ---------------------------------------------------------------------------------------------
# Running


@dataclass
class ToleranceResult:
    """Where a tolerance study wrote its results, and its summary."""

    out_dir: Path
    results_path: Path
    n_points: int
    n_done_before: int
    n_computed: int
    run_id: str
    summary: dict
    rows: list[dict]
    findings: list = field(default_factory=list)
    plots: list[Path] = field(default_factory=list)

    def report(self) -> dict:
        """Plain-data summary (JSON): the distribution, the files and the run's counts."""
        return {**self.summary, "out_dir": str(self.out_dir), "results": str(self.results_path),
                "samples": str(self.out_dir / SAMPLES_FILE), "points": self.n_points,
                "already_done": self.n_done_before, "computed": self.n_computed,
                "run_id": self.run_id, "plots": [str(p) for p in self.plots]}


def tolerance_points(spec: ToleranceSpec, spectrum) -> tuple[str, list[str], list[tuple[str, dict]]]:
    """The nominal point's key, every sample's key (sample 0 first) and the distinct
    (key, overrides) points to evaluate (the nominal design first)."""
    from vmeter.studies.spec import point_key

    def key(ov):
        return point_key(spec.base, ov, (spectrum.source_id,), spec.axis, spec.min_separation_hz,
                         (spec.compensate, spec.compensate_youngs_error))

    nominal = key({})
    points, seen, sample_keys = [(nominal, {})], {nominal}, []
    for ov in spec.draws():
        k = key(ov)
        sample_keys.append(k)
        if k not in seen:
            seen.add(k)
            points.append((k, ov))
    return nominal, sample_keys, points


def run_tolerance_study(spec: ToleranceSpec, out_dir: str | Path, client=None,
                        scheduler: str | None = None, workers: int = 2, progress: bool = True,
                        plots: bool = True,
                        scheduler_timeout_s: float = SCHEDULER_TIMEOUT_S) -> ToleranceResult:
    """Evaluate the nominal design and every sample of ``spec`` on Dask; summarize them.

    ``out_dir`` gets ``results.csv`` (appended as samples finish; a rerun computes only the
    missing ones), ``compute.log``, ``study.json``, ``samples.csv`` (per sample: its key, the
    drawn values, S, σ_Δφ and why it fails), ``tolerances.json`` (:func:`summarize`) and, with
    ``plots``, ``tolerances.png`` (histograms of S and σ_Δφ).  ``client``, ``scheduler``,
    ``workers``, ``scheduler_timeout_s``: as :func:`~vmeter.studies.runner.run_study`.
    """
    from vmeter.files import dumps_json, write_text_atomic
    from vmeter.model import build_model
    from vmeter.studies.evaluate import result_columns
    from vmeter.studies.floor_spectra import load_spectra
    from vmeter.studies.runner import evaluate_points

    spectrum = load_spectra([spec.floor], spec.axis, (build_model(spec.base),))[0]
    nominal_key, sample_keys, points = tolerance_points(spec, spectrum)
    keys = spec.override_keys()
    meta = {"kind": "tolerances", "name": spec.name, "floor": spec.floor,
            "spectrum_names": [spectrum.name], "axis": spec.axis, "n": spec.n, "seed": spec.seed,
            "min_separation_hz": spec.min_separation_hz, "parameters": keys,
            "tolerances": [dataclasses.asdict(t) for t in spec.tolerances], "limits": spec.limits.given(),
            "points": len(points), "base_design": spec.base.to_dict()}
    table, done_before, computed, run_id = evaluate_points(
        spec, [spectrum], points, result_columns(keys, [spectrum.name]), out_dir, meta,
        client, scheduler, workers, progress, scheduler_timeout_s)
    out = Path(out_dir)
    nominal = table.rows[nominal_key]
    rows = [table.rows[k] for k in sample_keys]
    summary, findings = summarize(spec, rows, nominal, spectrum.name)
    _write_samples(out / SAMPLES_FILE, spec, sample_keys, rows, nominal, spectrum.name)
    write_text_atomic(out / SUMMARY_FILE, dumps_json(summary) + "\n")
    res = ToleranceResult(out_dir=out, results_path=table.path, n_points=len(points),
                          n_done_before=done_before, n_computed=computed, run_id=run_id,
                          summary=summary, rows=rows, findings=findings)
    if plots:
        res.plots = [write_histograms(out / "tolerances.png", summary, rows, spectrum.name)]
    return res


def _write_samples(path: Path, spec: ToleranceSpec, sample_keys, rows, nominal, floor) -> None:
    from vmeter.files import write_text_atomic

    keys = spec.override_keys()
    verdicts = sample_verdicts(rows, nominal, spec.limits, floor)
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(["sample", "key", *keys, "sensitivity_rad_s_kg", "sensitivity_deviation_rel",
                "sigma_dphi_rad", "flow_error_kg_s", "passes", "fails"])
    for i, (k, r, v) in enumerate(zip(sample_keys, rows, verdicts, strict=True)):
        w.writerow([i, k, *(repr(float(r[c])) for c in keys),
                    *(repr(v[c]) for c in ("sensitivity_rad_s_kg", "sensitivity_deviation_rel",
                                           "sigma_dphi_rad", "flow_error_kg_s")),
                    "false" if v["reasons"] else "true", ";".join(v["reasons"])])
    write_text_atomic(path, buf.getvalue())


def write_histograms(path: Path, summary: dict, rows: list[dict], floor: str) -> Path:
    """Histograms of the valid samples' S and σ_Δφ, with the nominal design, the median,
    P95 and the limits marked (the deviation limit as S_nominal·(1 ± limit))."""
    from vmeter.files import pyplot

    plt = pyplot("tolerance plots")
    valid = [r for r in rows if r.get("valid")]
    panels = (("sensitivity_rad_s_kg", "sensitivity_rad_s_kg", "S [rad·s/kg]", 1.0, None),
              ("sigma_dphi_rad", f"sigma_dphi_rad:{floor}", f"σΔφ on {floor} [µrad]", 1e6,
               summary["limits"].get("max_sigma_dphi_rad")))
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 3.8))
    for ax, (name, col, label, scale, limit) in zip(axes, panels, strict=True):
        x = np.array([r[col] for r in valid if math.isfinite(r.get(col, math.nan))]) * scale
        d = summary[name]
        if x.size:
            ax.hist(x, bins=min(60, max(8, int(math.sqrt(x.size)))), color="C0", alpha=0.8)
        else:
            ax.text(0.5, 0.5, "no valid sample", ha="center", va="center", transform=ax.transAxes)
        nom = summary["nominal"][name]
        if math.isfinite(nom):
            ax.axvline(nom * scale, color="k", lw=1.2, label="nominal")
        if d["median"] is not None:
            ax.axvline(d["median"] * scale, color="C1", ls="--", lw=1.2, label="median")
            ax.axvline(d["p95"] * scale, color="C3", ls="--", lw=1.2, label="P95")
        if limit is not None:
            ax.axvline(limit * scale, color="C3", lw=2.0, label="limit")
        dev = summary["limits"].get("max_sensitivity_deviation_rel")
        if name == "sensitivity_rad_s_kg" and dev is not None and math.isfinite(nom):
            for i, side in enumerate((1.0 - dev, 1.0 + dev)):
                ax.axvline(nom * side * scale, color="C3", lw=2.0, label=None if i else "limit")
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    f = summary["fail"]
    fig.suptitle(f"{summary['name']}: {summary['n']} samples, {summary['valid']} valid; "
                 f"fail {100 * f['share']:.3g} % (95 %: {100 * f['ci95'][0]:.3g}–"
                 f"{100 * f['ci95'][1]:.3g} %)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
