"""Mutated design files through the model build: a clean DesignError or a finite model.

Hypothesis mutates a real design file (the shipped default, meshed coarsely so that a build
takes milliseconds): numbers replaced by extremes (0, negative, 1e300, 1e-300, inf, nan),
points moved, copied onto each other or off the tube, keys dropped, added or given the wrong
type, and the text itself cut or corrupted.  Every file either loads and builds into a model
whose matrices and sensitivity are finite, or fails with one :class:`DesignError`; no other
exception and no RuntimeWarning escapes.
"""

from __future__ import annotations

import copy
import math
import tomllib
import warnings
from importlib import resources

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from vmeter.errors import DesignError  # noqa: E402
from vmeter.frequency import transfer  # noqa: E402
from vmeter.model import build_model, loads_design  # noqa: E402
from vmeter.model.design import dumps_toml  # noqa: E402

N_EXAMPLES = 1200

_BASE = tomllib.loads(resources.files("vmeter").joinpath("designs/default.toml").read_text())
_BASE["tube"]["element_length_m"] = 12e-3  # coarse mesh: ~25 nodes, a build in milliseconds
_BASE["model"]["n_modes"] = 6


def _leaves(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, prefix + (k,))
        else:
            yield prefix + (k,)


LEAVES = list(_leaves(_BASE))
POINT_KEYS = [("actuator", "points_m"), ("sensors", "points_m")]

extreme = st.sampled_from([0.0, -0.0, -1.0, 1e300, -1e300, 1e-300, 5e-324, math.inf, -math.inf,
                           math.nan, 1e30, 1e-30, 1e9, 2**63, -(2**63), 1, 0])
value = st.one_of(
    extreme,
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**64), max_value=2**64),
    st.booleans(),
    st.text(max_size=8),
    st.lists(st.floats(-1.0, 1.0), max_size=4),
    st.lists(st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3), max_size=3),
)


def _set(d, path, v):
    for k in path[:-1]:
        d = d.setdefault(k, {})
        if not isinstance(d, dict):
            return
    d[path[-1]] = v


def _get(d, path):
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _point_list(d, key):
    pts = _get(d, key)
    ok = isinstance(pts, list) and pts and all(isinstance(p, list) and len(p) == 3 for p in pts)
    return pts if ok else None


@st.composite
def mutation(draw):
    d = copy.deepcopy(_BASE)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["value", "scale", "point", "copy_point", "drop", "extra"]))
        path = draw(st.sampled_from(LEAVES))
        if kind == "value":
            _set(d, path, draw(value))
        elif kind == "scale":
            v = _get(d, path)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                _set(d, path, type(v)(v * draw(st.sampled_from([-1, 0, 1e-6, 0.5, 2, 1e6]))))
        elif kind == "point":
            pts = _point_list(d, draw(st.sampled_from(POINT_KEYS)))
            if pts is None:
                continue
            i = draw(st.integers(0, len(pts) - 1))
            j = draw(st.integers(0, 2))
            pts[i][j] = pts[i][j] + draw(st.sampled_from([1e-9, 1e-4, 1e-3, 0.03, 1e3, -0.01]))
        elif kind == "copy_point":  # two points that coincide, or an actuator on a sensor
            src = _point_list(d, draw(st.sampled_from(POINT_KEYS)))
            dst = _point_list(d, draw(st.sampled_from(POINT_KEYS)))
            if src is None or dst is None:
                continue
            dst[draw(st.integers(0, len(dst) - 1))] = list(src[draw(st.integers(0, len(src) - 1))])
        elif kind == "drop":
            parent = _get(d, path[:-1]) if len(path) > 1 else d
            if isinstance(parent, dict):
                parent.pop(path[-1], None)
        else:
            _set(d, path[:-1] + ("unknown_key",), 1.0)
    text = dumps_toml(d)
    if draw(st.integers(0, 9)) == 0:  # damage the text itself
        cut = draw(st.integers(0, len(text)))
        text = text[:cut] + draw(st.sampled_from(["", "]", "=", "\x00", "é", "[[x]]", '"']))
    return text


def _check(text: str) -> str:
    """Load and build; returns 'error' or 'built' (raises on anything else)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning fails the test
        try:
            design = loads_design(text, source="<fuzz>")
            model = build_model(design)
        except DesignError as exc:
            assert str(exc) and "\n" not in str(exc)
            return "error"
        for name in ("omega_rad_s", "V", "G_red", "N_red", "B_act", "B_a0", "C_s"):
            assert np.all(np.isfinite(getattr(model, name))), name
        if design.fluid.density_kg_m3 > 0:
            s = transfer.sensitivity(model)
            assert math.isfinite(s) and s != 0.0
    return "built"


COUNTS = {"error": 0, "built": 0}


@pytest.mark.timeout(600)
@settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(mutation())
def test_mutated_designs_build_or_fail_cleanly(text):
    COUNTS[_check(text)] += 1


def test_the_reported_bad_designs_fail_cleanly():
    # two actuator points that coincide used to give S = NaN and a RuntimeWarning
    d = copy.deepcopy(_BASE)
    d["actuator"]["points_m"][1] = list(d["actuator"]["points_m"][0])
    with pytest.raises(DesignError, match="actuator.points_m"):
        _check_raise(dumps_toml(d))
    # a width of 1e300 overflowed
    d = copy.deepcopy(_BASE)
    d["tube"]["window"]["bottom_width_m"] = 1e300
    with pytest.raises(DesignError, match="bottom_width_m"):
        _check_raise(dumps_toml(d))


def _check_raise(text):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        build_model(loads_design(text, source="<fuzz>"))
