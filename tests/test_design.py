"""Design files: validation (one clear line naming the key) and TOML round trip."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest
import tomli_w

from vmeter.errors import DesignError, VmeterError
from vmeter.model.design import (
    Design,
    Fluid,
    default_design,
    load_design,
    loads_design,
    parse_fluid,
)

STRAIGHT = """
[tube]
path_m = [[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]]
element_length_m = 0.005
[actuator]
points_m = [[0.06, 0.0, 0.0], [0.14, 0.0, 0.0]]
[sensors]
points_m = [[0.05, 0.0, 0.0], [0.15, 0.0, 0.0]]
[fluid]
name = "water"
"""


def _default_text() -> str:
    return default_design().to_toml()


def _patched(section: str, key: str, value: str, base: str | None = None) -> str:
    """The default design's TOML with one ``key = value`` set in ``[section]``."""
    data = tomllib.loads(base or _default_text())
    table = data
    for part in section.split("."):
        table = table[part]
    table[key] = tomllib.loads(f"v = {value}")["v"]
    return tomli_w.dumps(data)


BAD = [
    # (description, toml text, key the message must name)
    ("unknown top-level key", _default_text() + "\ncolour = 3\n", "colour"),
    ("unknown section key", _patched("tube", "diameter", "1.0"), "tube.diameter"),
    ("unknown window key", _patched("tube.window", "depth_m", "0.01"), "tube.window.depth_m"),
    ("negative diameter", _patched("tube", "outer_diameter_m", "-0.7e-3"), "tube.outer_diameter_m"),
    ("zero wall", _patched("tube", "wall_m", "0.0"), "tube.wall_m"),
    ("zero element length", _patched("tube", "element_length_m", "0"), "tube.element_length_m"),
    ("zero window height", _patched("tube.window", "height_m", "0.0"), "tube.window.height_m"),
    ("negative Young's modulus", _patched("material", "youngs_modulus_pa", "-1e9"), "material.youngs_modulus_pa"),
    ("wall as thick as the radius", _patched("tube", "wall_m", "0.35e-3"), "tube.wall_m"),
    ("wall thicker than the radius", _patched("tube", "wall_m", "0.5e-3"), "tube.wall_m"),
    ("repeated path point",
     STRAIGHT.replace("[[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]]", "[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]]"),
     "tube.path_m"),
    ("sensor off the tube", _patched("sensors", "points_m", "[[0.020, 0.01, 0.09231], [-0.020, 0.0, 0.09231]]"), "sensors.points_m"),
    ("actuator off the tube", _patched("actuator", "points_m", "[[0.015, 0.0, 0.2], [-0.015, 0.0, 0.09231]]"), "actuator.points_m"),
    ("one sensor only", _patched("sensors", "points_m", "[[0.020, 0.0, 0.09231]]"), "sensors.points_m"),
    ("fluid denser than plausible", _patched("fluid", "density_kg_m3", "20000.0"), "fluid.density_kg_m3"),
    ("negative fluid density", _patched("fluid", "density_kg_m3", "-1.0"), "fluid.density_kg_m3"),
    ("unknown fluid name", _patched("fluid", "name", '"lava"').replace('density_kg_m3 = 1.2', ''), "fluid"),
    ("string for a number", _patched("tube", "wall_m", '"thin"'), "tube.wall_m"),
    ("damping ratio of 1", _patched("damping", "ratio", "1.0"), "damping.ratio"),
    ("too many modes", _patched("model", "n_modes", "500"), "model.n_modes"),
    ("zero sensor direction", _patched("sensors", "direction", "[0.0, 0.0, 0.0]"), "sensors.direction"),
    ("actuation beyond the sensor range", _patched("actuator", "amplitude_m", "1e-3"), "actuator.amplitude_m"),
    ("fs not whole nanoseconds", _patched("electronics", "fs_hz", "3000.0"), "electronics.fs_hz"),
    ("path and window together", STRAIGHT + "[tube.window]\nheight_m = 0.04\n", "tube"),
    ("not TOML", "tube = [", "not valid TOML"),
]


@pytest.mark.parametrize("what, text, key", BAD, ids=[b[0] for b in BAD])
def test_bad_design_names_the_key(what, text, key):
    with pytest.raises(DesignError) as info:
        loads_design(text, source="bad.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("bad.toml: ")
    assert key in msg, msg
    assert issubclass(DesignError, VmeterError)


def test_patched_default_is_itself_valid():
    """The helper changes only what it is told (so the failures above are the changed key)."""
    assert loads_design(_patched("tube", "wall_m", "0.1e-3")) == default_design()


def test_default_design_round_trips_through_toml():
    d = default_design()
    assert loads_design(d.to_toml()) == d
    assert d.tube.window is not None and d.tube.path_m is None


def test_modified_designs_round_trip():
    d = loads_design(STRAIGHT)
    assert d.path().shape == (2, 3) and d.fluid == Fluid("water", 998.0)
    d2 = dataclasses.replace(
        d.with_fluid(1234.5).with_flow(2.5e-4),
        damping=dataclasses.replace(d.damping, ratio=(0.01, 0.002, 0.003)),
        name='with "quotes" \\ and backslash',
    )
    back = loads_design(d2.to_toml())
    assert back == d2
    assert back.flow.mass_flow_kg_s == 2.5e-4 and back.fluid.density_kg_m3 == 1234.5


def test_fluids_by_name_and_density():
    assert parse_fluid("water").density_kg_m3 == 998.0
    assert parse_fluid(" Air ").density_kg_m3 == 1.2
    assert parse_fluid("850").density_kg_m3 == 850.0
    assert parse_fluid(0.0).density_kg_m3 == 0.0
    for bad in ("lava", "-3", "nan", 1e6):
        with pytest.raises(DesignError, match="fluid"):
            parse_fluid(bad)
    assert isinstance(default_design().with_fluid("water"), Design)


def test_load_design_files(tmp_path):
    assert load_design(None) == default_design()
    p = tmp_path / "straight.toml"
    p.write_text(STRAIGHT)
    assert load_design(p) == loads_design(STRAIGHT)
    with pytest.raises(DesignError, match="no such design file"):
        load_design(tmp_path / "missing.toml")
    with pytest.raises(DesignError, match="not a regular file"):  # said "no such design file"
        load_design(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text(_patched("tube", "wall_m", "0.0"))
    with pytest.raises(DesignError, match=r"bad\.toml: tube\.wall_m"):
        load_design(bad)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(DesignError, match="binary.toml"):
        load_design(binary)
