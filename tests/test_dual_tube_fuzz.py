"""Mutated dual-tube design files through the model build: a clean DesignError or a finite model.

The shipped dual-tube design, meshed coarsely, in both of its forms (``tube.count`` with
``[pair]``, and the canonical ``[pair]`` with a ``[pair.tube_b]``), with flexible manifolds
added, is mutated as ``tests/test_design_fuzz.py`` mutates the default: numbers replaced by
extremes, keys dropped, added or given the wrong type.  Every file loads and builds into a model
whose matrices and sensitivity are finite, or fails with one :class:`DesignError`.
"""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_design_fuzz import _check, _check_raise, _get, _leaves, _set, value  # noqa: E402

from vmeter.errors import DesignError  # noqa: E402
from vmeter.model.design import dual_design, dumps_toml  # noqa: E402

N_EXAMPLES = 300


def _bases():
    short = tomllib.loads(dual_design().to_toml())
    short["tube"]["element_length_m"] = 12e-3  # a coarse mesh: a build in milliseconds
    short["model"]["n_modes"] = 8
    canonical = copy.deepcopy(short)
    canonical["pair"]["tube_b"] = copy.deepcopy(canonical["tube"])
    canonical["pair"]["tube_b"]["wall_m"] = 1.02e-4
    canonical["pair"].update(manifold_stiffness_n_m=[1e4, 1e4, 1e4],
                             manifold_stiffness_n_m_rad=[10.0, 10.0, 10.0],
                             manifold_mass_kg=0.05, manifold_inertia_kg_m2=[5e-6] * 3,
                             added_mass_kg=1e-6, added_mass_at_m=0.14)
    counted = copy.deepcopy(short)
    spacing = counted.pop("pair")["spacing_m"]
    counted["tube"].update(count=2, spacing_m=spacing)
    counted["pair"] = {"brace_bars_m": [0.01, -0.01]}
    return [short, canonical, counted]


BASES = _bases()
PAIR_LEAVES = [[p for p in _leaves(b) if p[0] in ("pair", "tube")] for b in BASES]


@st.composite
def mutation(draw):
    i = draw(st.integers(0, len(BASES) - 1))
    d = copy.deepcopy(BASES[i])
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["value", "scale", "drop", "extra"]))
        path = draw(st.sampled_from(PAIR_LEAVES[i]))
        if kind == "value":
            _set(d, path, draw(value))
        elif kind == "scale":
            v = _get(d, path)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                _set(d, path, type(v)(v * draw(st.sampled_from([-1, 0, 1e-6, 0.5, 2, 1e6]))))
        elif kind == "drop":
            parent = _get(d, path[:-1]) if len(path) > 1 else d
            if isinstance(parent, dict):
                parent.pop(path[-1], None)
        else:
            _set(d, path[:-1] + ("unknown_key",), 1.0)
    return dumps_toml(d)


def test_the_bases_build():
    for b in BASES:
        assert _check(dumps_toml(b)) == "built"


@pytest.mark.timeout(600)
@settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(mutation())
def test_mutated_pair_designs_build_or_fail_cleanly(text):
    _check(text)


@pytest.mark.parametrize("path,v,key", [
    (("tube", "wall_m"), 1e-300, "tube.wall_m"),
    (("tube", "bend_radius_m"), 1e-300, "tube.bend_radius_m"),
    (("tube", "element_length_m"), 5e-324, "tube.element_length_m"),
    # the two legs on one line: both brace bars on one place of the tube
    (("tube", "window", "leg_gap_m"), 0.0, "pair.brace_bars_m"),
])
def test_the_found_bad_designs_fail_cleanly(path, v, key):
    d = copy.deepcopy(BASES[0])
    _set(d, path, v)
    with pytest.raises(DesignError) as exc:
        _check_raise(dumps_toml(d))
    # (a file's errors name it; the mesh's, found when the model is built, name the key)
    assert str(exc.value).removeprefix("<fuzz>: ").startswith(key), str(exc.value)
    if path[-1] != "leg_gap_m":  # the single tube refuses the same numbers
        one = tomllib.loads(resources.files("vmeter").joinpath("designs/default.toml").read_text())
        _set(one, path, v)
        with pytest.raises(DesignError):
            _check_raise(dumps_toml(one))
