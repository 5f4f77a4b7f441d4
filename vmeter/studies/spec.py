"""Study specifications: a base design, the points to evaluate and the floor spectra.

A study spec is a TOML file::

    name = "window shape"
    base = "default"              # or a design TOML, relative to the spec file
    axis = "ay"                   # casing axis the spectra act along
    spectra = ["VC-A", "VC-C", "floor.csv", "site.mcap"]
    min_separation_hz = 10.0      # validity: no other mode this close to f_act (see evaluate)

    [sampling]
    method = "grid"               # "grid": every combination; "random": n seeded samples
    n = 50                        # random only
    seed = 0                      # random only

    [parameters."tube.window.top_width_m"]
    min = 0.040
    max = 0.056
    n = 5                         # grid points (grid only); or  values = [0.04, 0.048]

Parameters are dotted design keys (see :func:`apply_overrides`).  Every point is keyed by a
hash of everything that determines its result (:func:`point_key`), so an interrupted study can
resume without recomputing finished points.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vmeter.errors import DesignError, VmeterError
from vmeter.model.design import Design, load_design, validate
from vmeter.model.modal import AXES

#: Convenience keys: both points of the pair at x = ±offset on the top bar.
OFFSET_KEYS = ("sensors.offset_m", "actuator.offset_m")
#: One point of a pair moved along the tube by a distance, m (its own placement error).
SHIFT_KEYS = tuple(f"{part}.point{i}_shift_m" for part in ("sensors", "actuator") for i in (1, 2))
#: Prefixes of one tube's keys in a dual-tube design (``tube_b.wall_m``): that tube alone.
TUBE_PREFIXES = ("tube_a.", "tube_b.")
#: Tube B's wall relative to tube A's, less 1, in a dual-tube design (a tube mismatch).
MISMATCH_KEY = "pair.wall_mismatch_rel"
#: Bumped when the per-point computation changes meaning (invalidates old results on resume).
EVALUATION_VERSION = 1


class StudySpecError(VmeterError):
    """A study spec that cannot be run."""


@dataclass(frozen=True)
class Parameter:
    """One swept design parameter: explicit ``values`` or a ``[min, max]`` range."""

    key: str
    min: float | None = None
    max: float | None = None
    n: int | None = None
    values: tuple[float, ...] | None = None

    def grid(self) -> np.ndarray:
        """The parameter's grid values."""
        if self.values is not None:
            return np.asarray(self.values, dtype=float)
        return np.linspace(self.min, self.max, self.n or 2)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` random values of the parameter."""
        if self.values is not None:
            return rng.choice(np.asarray(self.values, dtype=float), size=n)
        return rng.uniform(self.min, self.max, size=n)


@dataclass(frozen=True)
class StudySpec:
    """A study: base design, parameters, spectra and sampling (from TOML)."""

    name: str
    base: Design
    parameters: tuple[Parameter, ...]
    spectra: tuple[str, ...]
    method: str = "grid"
    n: int = 0
    seed: int = 0
    axis: str = "ay"
    min_separation_hz: float = 10.0
    source_dir: str = "."
    #: Rank the designs with vibration compensation: "off" or "model" (and the stated
    #: Young's-modulus error of the filter's model).
    compensate: str = "off"
    compensate_youngs_error: float = 0.0

    def points(self) -> list[dict[str, float]]:
        """The design overrides of every point, in a reproducible order."""
        if not self.parameters:
            return [{}]
        keys = [p.key for p in self.parameters]
        if self.method == "grid":
            combos = itertools.product(*(p.grid() for p in self.parameters))
            return [dict(zip(keys, map(float, c), strict=True)) for c in combos]
        rng = np.random.default_rng(self.seed)
        cols = [p.sample(rng, self.n) for p in self.parameters]
        return [dict(zip(keys, map(float, row), strict=True)) for row in zip(*cols, strict=True)]


def check_keys(raw: dict[str, Any], known: set[str]) -> None:
    """:class:`StudySpecError` naming the first key of ``raw`` not in ``known``."""
    for k in raw:
        if k not in known:
            raise StudySpecError(f"unknown key {k!r} (known: {', '.join(sorted(known))})")


def load_spec_file(path: str | Path, what: str, from_dict):
    """``from_dict(raw, source_dir=, default_name=)`` of the TOML file ``path`` (a ``what``:
    "study spec", "tolerance spec"); every fault is a :class:`StudySpecError` with one clear
    line naming the file."""
    p = Path(path)
    if not p.is_file():
        raise StudySpecError(f"{p}: " + ("not a regular file" if p.exists() else f"no such {what}"))
    try:
        raw = tomllib.loads(p.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise StudySpecError(f"{p}: cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudySpecError(f"{p}: not valid TOML ({exc})") from None
    try:
        return from_dict(raw, source_dir=p.parent, default_name=p.stem)
    except VmeterError as exc:
        raise StudySpecError(f"{p}: {exc}") from None


def load_spec(path: str | Path) -> StudySpec:
    """Read and check a study spec TOML; raise :class:`StudySpecError` with one clear line."""
    return load_spec_file(path, "study spec", spec_from_dict)


def spec_from_dict(raw: dict[str, Any], source_dir: str | Path = ".",
                   default_name: str = "study") -> StudySpec:
    """A :class:`StudySpec` from parsed TOML; :class:`StudySpecError` names a bad key."""
    known = {"name", "base", "axis", "spectra", "min_separation_hz", "sampling", "parameters",
             "compensate", "compensate_youngs_error"}
    if "tolerances" in raw:
        raise StudySpecError("a tolerance spec (it has [tolerances]): give it as `tolerances`")
    check_keys(raw, known)
    src = Path(source_dir)
    base_raw = raw.get("base", "default")
    if not isinstance(base_raw, str):
        raise StudySpecError("base: must be 'default' or a design file name")
    base = load_design(None if base_raw == "default" else _resolve(src, base_raw))
    axis = raw.get("axis", "ay")
    if axis not in AXES:
        raise StudySpecError(f"axis: unknown casing axis {axis!r} (use one of {', '.join(AXES)})")
    spectra = raw.get("spectra", ["VC-C"])
    if isinstance(spectra, str):
        spectra = [spectra]
    if not isinstance(spectra, list) or not spectra or not all(isinstance(s, str) for s in spectra):
        raise StudySpecError("spectra: must be a non-empty list of curve names or file names")
    sampling = raw.get("sampling", {})
    if not isinstance(sampling, dict):
        raise StudySpecError("sampling: must be a table")
    for k in sampling:
        if k not in ("method", "n", "seed"):
            raise StudySpecError(f"sampling.{k}: unknown key (known: method, n, seed)")
    method = sampling.get("method", "grid")
    if method not in ("grid", "random"):
        raise StudySpecError(f"sampling.method: must be 'grid' or 'random', got {method!r}")
    n = sampling.get("n", 0)
    seed = sampling.get("seed", 0)
    if method == "random" and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise StudySpecError(f"sampling.n: random sampling needs a whole number of points >= 1, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudySpecError(f"sampling.seed: must be an integer >= 0, got {seed!r}")
    params_raw = raw.get("parameters", {})
    if not isinstance(params_raw, dict):
        raise StudySpecError("parameters: must be a table of tables")
    params = tuple(_parameter(k, v, method) for k, v in params_raw.items())
    for prm in params:  # every key must apply to the base design
        x = prm.grid()[0] if prm.values is not None else 0.5 * (prm.min + prm.max)
        apply_overrides(base, {prm.key: float(x)}, check=False)
    sep = raw.get("min_separation_hz", 10.0)
    if isinstance(sep, bool) or not isinstance(sep, (int, float)) or not sep >= 0:
        raise StudySpecError(f"min_separation_hz: must be a number >= 0, got {sep!r}")
    spectra_resolved = tuple(
        s if Path(s).suffix.lower() not in (".csv", ".mcap") else str(_resolve(src, s)) for s in spectra
    )
    comp = raw.get("compensate", "off")
    if comp not in ("off", "model"):
        raise StudySpecError(f"compensate: must be 'off' or 'model', got {comp!r}")
    if comp != "off" and base.accelerometer is None:
        raise StudySpecError("compensate: the base design has no [accelerometer]")
    comp_e = raw.get("compensate_youngs_error", 0.0)
    if isinstance(comp_e, bool) or not isinstance(comp_e, (int, float)) or not -0.5 < comp_e < 0.5:
        raise StudySpecError(f"compensate_youngs_error: must be a number in (-0.5, 0.5), got {comp_e!r}")
    grid_size = math.prod(len(p.grid()) for p in params) if method == "grid" else n
    if grid_size > 1_000_000:
        raise StudySpecError(f"parameters: {grid_size} points is too many (max 1e6)")
    return StudySpec(
        name=str(raw.get("name", default_name)), base=base, parameters=params,
        spectra=spectra_resolved, method=method, n=int(n), seed=int(seed), axis=axis,
        compensate=comp, compensate_youngs_error=float(comp_e),
        min_separation_hz=float(sep), source_dir=str(src),
    )


def _resolve(src: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else src / p


def _parameter(key: str, v: Any, method: str) -> Parameter:
    if not isinstance(v, dict):
        raise StudySpecError(f"parameters.{key}: must be a table with min/max[/n] or values")
    for k in v:
        if k not in ("min", "max", "n", "values"):
            raise StudySpecError(f"parameters.{key}.{k}: unknown key (known: min, max, n, values)")
    if "values" in v:
        vals = v["values"]
        if not isinstance(vals, list) or not vals or not all(_is_num(x) for x in vals):
            raise StudySpecError(f"parameters.{key}.values: must be a non-empty list of numbers")
        return Parameter(key=key, values=tuple(float(x) for x in vals))
    lo, hi = v.get("min"), v.get("max")
    if not (_is_num(lo) and _is_num(hi)) or not hi >= lo:
        raise StudySpecError(f"parameters.{key}: needs numbers min <= max (or values)")
    n = v.get("n", 2 if method == "grid" else None)
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise StudySpecError(f"parameters.{key}.n: must be a whole number >= 1, got {n!r}")
    if n == 1:
        return Parameter(key=key, values=(float(lo),))
    return Parameter(key=key, min=float(lo), max=float(hi), n=n)


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


# ---------------------------------------------------------------------------------------------
# Overrides


def top_bar_z_m(design: Design) -> float | None:
    """Height of the window's top bar, or None for an explicit polyline tube."""
    w = design.tube.window
    if design.tube.path_m is not None or w is None:
        return None
    return w.leg_height_m + w.height_m


def apply_overrides(design: Design, overrides: dict[str, float], check: bool = True) -> Design:
    """The design with dotted-key overrides applied (``dataclasses.replace``), then validated.

    * ``"section.field"`` or ``"tube.window.field"``: a number replaces that field (a tuple field
      such as ``damping.ratio`` becomes a one-element tuple).
    * ``"sensors.offset_m"`` / ``"actuator.offset_m"``: both points of the pair move to
      ``x = ±offset`` on the top bar (y = 0, z = top bar).
    * ``"sensors.point1_shift_m"`` … ``"actuator.point2_shift_m"`` (:data:`SHIFT_KEYS`): that
      one point moves by the given distance along the tube (the direction of the path segment
      nearest to it, in the path's direction), after the offsets and the top bar are applied.
    * A dual-tube design (``pair``): ``"tube.field"`` changes tube A and, when the pair's tube B
      is a copy of it, tube B too; ``"tube_a.field"`` / ``"tube_b.field"``
      (:data:`TUBE_PREFIXES`) change that tube alone, applied after the ``tube.`` keys (tube B
      is first made a copy of tube A as it then is); ``"pair.wall_mismatch_rel"``
      (:data:`MISMATCH_KEY`) makes tube B's wall ``(1 + value)`` times its own, last.
    * When the window's height changes, sensor and actuator points keep their x and follow the
      top bar (their z becomes the new top-bar height), so they stay on the tube.

    Raises
    ------
    DesignError
        Unknown key, or (``check=True``) a design that fails :func:`validate`.
    """
    d = design
    z_before = top_bar_z_m(design)
    offsets, shifts, per_tube = {}, {}, {}
    for key, value in overrides.items():
        if key.startswith(TUBE_PREFIXES) or key == MISMATCH_KEY:
            per_tube[key] = float(value)
            continue
        if key in OFFSET_KEYS:
            offsets[key.split(".")[0]] = float(value)
            continue
        if key in SHIFT_KEYS:
            part_name, point = key.split(".")
            shifts[(part_name, int(point[len("point")]) - 1)] = float(value)
            continue
        d = _replace_path(d, key.split("."), float(value), key)
    if per_tube:
        d = _per_tube(d, per_tube)
    z_after = top_bar_z_m(d)
    for part_name in ("sensors", "actuator"):
        part = getattr(d, part_name)
        pts = part.points_m
        if part_name in offsets:
            if z_after is None:
                raise DesignError(f"{part_name}.offset_m: needs a [tube.window] design")
            x = offsets[part_name]
            pts = ((x, 0.0, z_after), (-x, 0.0, z_after))
        elif z_before is not None and z_after is not None and z_after != z_before:
            pts = tuple((p[0], p[1], z_after if abs(p[2] - z_before) < 1e-9 else p[2]) for p in pts)
        if any(p == part_name for p, _ in shifts):
            path = d.path()
            pts = tuple(_shifted(path, p, shifts.get((part_name, i), 0.0))
                        for i, p in enumerate(pts))
        if pts != part.points_m:
            d = dataclasses.replace(d, **{part_name: dataclasses.replace(part, points_m=pts)})
    if check:
        validate(d)
    return d


def _per_tube(d: Design, overrides: dict[str, float]) -> Design:
    """The ``tube_a.``, ``tube_b.`` and mismatch overrides of a dual-tube design."""
    pair = getattr(d, "pair", None)
    if pair is None:
        raise DesignError(f"{next(iter(overrides))}: needs a dual-tube design (a [pair])")
    tube_a, tube_b = d.tube, pair.tube_b_or(d.tube)
    for key, value in overrides.items():
        if key == MISMATCH_KEY:
            continue
        which, rest = key.split(".", 1)
        if which == "tube_a":
            tube_a = _replace_path(tube_a, rest.split("."), value, key)
        else:
            tube_b = _replace_path(tube_b, rest.split("."), value, key)
    if MISMATCH_KEY in overrides:
        tube_b = dataclasses.replace(tube_b, wall_m=tube_b.wall_m * (1.0 + overrides[MISMATCH_KEY]))
    return dataclasses.replace(d, tube=tube_a, pair=dataclasses.replace(pair, tube_b=tube_b))


def _shifted(path: np.ndarray, point, distance_m: float) -> tuple[float, float, float]:
    """``point`` moved by ``distance_m`` along the segment of ``path`` nearest to it."""
    p = np.asarray(point, dtype=float)
    if distance_m == 0.0:
        return tuple(float(x) for x in p)
    a, b = path[:-1], path[1:]
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    k = int(np.argmin(np.linalg.norm(a + s[:, None] * ab - p, axis=1)))
    t = ab[k] / np.linalg.norm(ab[k])
    return tuple(float(x) for x in p + distance_m * t)


def _replace_path(obj, path: list[str], value: float, full: str):
    name = path[0]
    if not dataclasses.is_dataclass(obj):
        raise DesignError(f"{full}: not a design parameter")
    fields = {f.name for f in dataclasses.fields(obj)}
    if name not in fields:
        raise DesignError(f"{full}: unknown design key (no {name!r} in {type(obj).__name__}: {', '.join(sorted(fields))})")
    current = getattr(obj, name)
    if len(path) > 1:
        if current is None:
            raise DesignError(f"{full}: the base design has no {name!r}")
        return dataclasses.replace(obj, **{name: _replace_path(current, path[1:], value, full)})
    if dataclasses.is_dataclass(current):
        raise DesignError(f"{full}: is a section, not a number")
    if isinstance(current, tuple):
        if current and isinstance(current[0], tuple):
            raise DesignError(f"{full}: is a list of points (use sensors.offset_m / actuator.offset_m)")
        new: Any = (value,)
    elif isinstance(current, bool) or isinstance(current, str):
        raise DesignError(f"{full}: is not a number")
    elif isinstance(current, int):
        if value != int(value):
            raise DesignError(f"{full}: must be a whole number, got {value:g}")
        new = int(value)
    else:
        new = float(value)
    return dataclasses.replace(obj, **{name: new})


# ---------------------------------------------------------------------------------------------
# Keys


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def point_key(base: Design, overrides: dict[str, float], spectra_ids: tuple[str, ...],
              axis: str, min_separation_hz: float, compensation: tuple = ("off", 0.0)) -> str:
    """A 16-hex-digit hash of everything that determines a point's result."""
    comp = {} if compensation[0] == "off" else {"comp": [compensation[0], repr(float(compensation[1]))]}
    payload = json.dumps(
        comp | {
            "v": EVALUATION_VERSION,
            "base": base.to_toml(),
            "overrides": {k: repr(float(v)) for k, v in sorted(overrides.items())},
            "spectra": list(spectra_ids),
            "axis": axis,
            "sep": repr(float(min_separation_hz)),
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]
