"""Dual-tube designs: two tubes on rigid manifolds, brace bars, a split flow, a differential
actuator and relative sensors, against single-tube computations made independently.

* A pair of equal, uncoupled tubes (no brace bars) is two copies of the single tube: every
  single-tube frequency twice, and S half the single tube's (each tube carries half the flow,
  the relative sensors read twice the motion of one tube).
* A casing translation along the drive direction moves both tubes alike (common mode): the
  relative sensors see none of it, with or without brace bars.
* A wall mismatch of tube B lets it back in, linearly in the mismatch for small ones.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from vmeter.errors import DesignError
from vmeter.experiments import dual_tube
from vmeter.frequency import transfer
from vmeter.model import build_model, default_design, loads_design
from vmeter.model.cache import cached_model
from vmeter.model.design import Pair, dual_design, single_tube_of, with_pair_mismatch

SPACING_M = 0.01


def pair_of(design, n_modes: int, **pair) -> "object":
    """``design``'s tube twice, SPACING_M apart, with ``n_modes`` modes."""
    return dataclasses.replace(design, pair=Pair(spacing_m=SPACING_M, **pair),
                               model=dataclasses.replace(design.model, n_modes=n_modes))


@pytest.fixture(scope="module")
def water_single():
    return build_model(default_design().with_fluid("water"))


@pytest.fixture(scope="module")
def water_free_pair():
    """Two equal water-filled tubes, no brace bars: uncoupled."""
    return build_model(pair_of(default_design().with_fluid("water"), 24))


@pytest.fixture(scope="module")
def dual():
    return build_model(dual_design())


@pytest.fixture(scope="module")
def dual_single():
    return build_model(single_tube_of(dual_design()))


# --------------------------------------------------------------------------- design files

def test_shipped_dual_design_loads_and_round_trips():
    d = dual_design()
    assert d.n_tubes == 2 and d.pair.spacing_m == pytest.approx(0.01)
    assert d.pair.brace_bars_m == (0.01, -0.01) and d.pair.flow_fractions == (0.5, 0.5)
    assert loads_design(d.to_toml()) == d
    assert default_design().pair is None and "pair" not in default_design().to_dict()


def test_two_different_tubes_as_tubes_tables():
    text = """
[[tubes]]
wall_m = 0.10e-3
[[tubes]]
wall_m = 0.102e-3
[pair]
spacing_m = 0.008
brace_bars_m = [0.01, -0.01]
"""
    d = loads_design(text)
    assert d.tube.wall_m == 0.10e-3 and d.pair.tube_b.wall_m == 0.102e-3
    assert d.pair.spacing_m == 0.008 and d.tube.window is not None
    assert loads_design(d.to_toml()) == d
    again = with_pair_mismatch(dataclasses.replace(d, pair=dataclasses.replace(
        d.pair, tube_b=None)), 0.02)
    assert again.pair.tube_b.wall_m == pytest.approx(0.102e-3, rel=1e-12)
    assert dataclasses.replace(again.pair.tube_b, wall_m=0.102e-3) == d.pair.tube_b


@pytest.mark.parametrize("text,key", [
    ("[tube]\ncount = 3\nspacing_m = 0.01", "tube.count"),
    ("[tube]\ncount = 2", "tube.spacing_m"),
    ("[tube]\nspacing_m = 0.01", "tube.spacing_m"),
    ("[tube]\ncount = 2\nspacing_m = 0.0005", "pair.spacing_m"),
    ("[tube]\ncount = 2\nspacing_m = 0.01\n[pair]\nflow_fractions = [0.6, 0.6]",
     "pair.flow_fractions"),
    ("[tube]\ncount = 2\nspacing_m = 0.01\n[pair]\nbrace_bars_m = [1.0]", "pair.brace_bars_m"),
    ("[tube]\ncount = 2\nspacing_m = 0.01\n[pair]\nadded_mass_kg = 1e-6", "pair.added_mass_at_m"),
    ("[tube]\ncount = 2\nspacing_m = 0.01\n[pair]\nbraces = [0.01]", "pair.braces"),
    ("[tube]\ncount = 2\nspacing_m = 0.01\n[pair.tube_b]\nwall_m = 1e-4", "tube.count"),
    ("[pair]\nspacing_m = 0.01\n[pair.tube_b]\nwall_m = 0.5e-3", "pair.tube_b.wall_m"),
    ("[[tubes]]\nwall_m = 1e-4\n[[tubes]]\nwall_m = 1e-4", "tubes"),
    ("[tube]\nwall_m = 1e-4\n[[tubes]]\nwall_m = 1e-4", "tubes"),
    ("[[tubes]]\n[[tubes]]\n[[tubes]]\n[pair]", "tubes"),
])
def test_bad_pair_keys_are_one_clear_line(text, key):
    from vmeter.model.fe import build_fe

    with pytest.raises(DesignError) as exc:
        build_fe(loads_design(text, source="pair.toml"))
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"pair.toml: {key}"), msg


def test_bad_pair_design_exits_2(tmp_path):
    from vmeter.cli import main

    p = tmp_path / "bad.toml"
    p.write_text("[tube]\ncount = 2\nspacing_m = 0.01\n[pair]\nflow_fractions = [0.2, 0.3]\n")
    assert main(["modes", "--design", str(p)]) == 2


# --------------------------------------------------------------------------- uncoupled pair

def test_uncoupled_pair_has_every_single_tube_mode_twice(water_single, water_free_pair):
    f1 = water_single.frequencies_hz
    f2 = water_free_pair.frequencies_hz
    assert np.allclose(f2[0::2], f1, rtol=1e-6) and np.allclose(f2[1::2], f1, rtol=1e-6)


def test_symmetric_pair_sensitivity_is_half_the_single_tube(water_single, water_free_pair):
    s1 = transfer.sensitivity(water_single)
    s2 = transfer.sensitivity(water_free_pair)
    assert abs(s2 / (0.5 * s1) - 1) < 0.01, (s1, s2)
    # the two tubes' Coriolis motions add in the relative sensors: how the flow splits
    # between two equal uncoupled tubes does not change S (to first order in the flow)
    split = build_model(pair_of(default_design().with_fluid("water"), 24,
                                flow_fractions=(0.7, 0.3)))
    assert abs(transfer.sensitivity(split) / s2 - 1) < 1e-3


# --------------------------------------------------------------------------- the shipped pair

def test_modes_come_in_phase_and_anti_phase(dual):
    labels = [m.tubes for m in dual.modes]
    assert set(labels) <= {"in-phase", "anti-phase"} and labels.count("anti-phase") == 12
    act = dual.modes[dual.act_mode]
    assert act.tubes == "anti-phase" and act.plane == "out-of-plane"
    assert all(m.tubes == "anti-phase" for m in dual.modes if m.role == "coriolis")
    # the actuator between the tubes drives no out-of-plane in-phase mode, the relative sensors
    # see none (the in-plane in-phase modes share the pair's mirror symmetry with the measuring
    # modes, and the brace bars' offset mass couples them a little)
    inph = [i for i, m in enumerate(dual.modes)
            if m.tubes == "in-phase" and m.plane == "out-of-plane"]
    assert len(inph) == 6
    assert np.max(np.abs(dual.B_act[inph])) < 1e-12 * np.max(np.abs(dual.B_act))
    assert np.max(np.abs(dual.C_s[:, inph])) < 1e-12 * np.max(np.abs(dual.C_s))


@pytest.mark.parametrize("demod", [False, True])
def test_common_mode_drive_direction_is_rejected(dual, dual_single, demod):
    f = np.linspace(10.0, 500.0, 2000)
    t_pair = np.abs(transfer.transmissibility(dual, f, "ay", demod=demod))
    t_single = np.abs(transfer.transmissibility(dual_single, f, "ay", demod=demod))
    assert np.max(t_pair) <= 1e-6 * np.max(t_single)


def test_every_casing_axis_is_reported(dual, dual_single):
    rows = dual_tube.axis_rejection(dual.design, model=dual, single_model=dual_single)
    by = {r.axis: r for r in rows}
    assert set(by) == {"ax", "ay", "az", "rx", "ry", "rz"}
    assert by["ay"].pair_rad <= 1e-6 * by["ay"].single_rad
    assert by["rx"].pair_rad <= 1e-6 * by["rx"].single_rad
    # a_z moves both tubes alike in their plane, yet the brace bars' mass, offset from each
    # tube, turns that into out-of-plane moments of opposite sign: it reaches Δφ, and is shown
    assert by["az"].pair_rad > 1e3 * by["az"].single_rad


def test_cached_pair_model_is_the_built_one(dual):
    m = cached_model(dual_design())
    again = cached_model(dual_design())
    for k in ("V", "omega_rad_s", "G_red", "N_red", "B_act", "B_a0", "C_s"):
        assert np.array_equal(getattr(again, k), getattr(dual, k)), k
    assert again.modes == dual.modes == m.modes
    assert again.fe.mesh.tube_starts == dual.fe.mesh.tube_starts == (0, len(dual.fe.mesh.nodes_m) // 2)


def test_geometry_draws_both_tubes(dual):
    g = dual.geometry()
    a, b = g.strips()
    assert a.stop - a.start == b.stop - b.start
    gap = g.node_xyz_m[a] - g.node_xyz_m[b]
    assert np.allclose(gap, [0.0, SPACING_M, 0.0])
    assert g.sensor_points_m.shape == (4, 3) and g.actuator_points_m.shape == (4, 3)


# --------------------------------------------------------------------------- mismatch

def test_wall_mismatch_raises_the_error_linearly():
    d = dual_design()
    eps = np.array([0.001, 0.005, 0.01, 0.02])
    sig = np.array([dual_tube.mismatch_sigma_dphi(d, e) for e in eps])
    slope = sig / eps
    assert np.max(slope) / np.min(slope) - 1 < 0.05, slope
    single = transfer.sigma_dphi(cached_model(single_tube_of(d)), *dual_tube.exp4_psd())
    assert dual_tube.mismatch_sigma_dphi(d, 0.0) <= 1e-6 * single
    assert dual_tube.wall_mismatch_slope(d) == pytest.approx(slope[2], rel=1e-6)


def test_added_mass_on_one_tube_lets_the_casing_in():
    d = dual_design()
    d = dataclasses.replace(d, pair=dataclasses.replace(d.pair, added_mass_at_m=0.14))
    s = [dual_tube.mismatch_sigma_dphi(d, 0.0, m) for m in (0.0, 1e-7, 2e-7)]
    assert s[1] > 1e6 * s[0]
    assert s[2] / s[1] == pytest.approx(2.0, rel=0.05)


def test_modes_reports_the_pair(capsys):
    from vmeter.cli import main

    assert main(["modes", "--design", str(_shipped("dual.toml")), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    p = out["pair"]
    assert [r["axis"] for r in p["axes"]] == ["ax", "ay", "az", "rx", "ry", "rz"]
    assert p["wall_mismatch_slope_rad"] > 0
    assert {m["tubes"] for m in out["modes"]} == {"in-phase", "anti-phase"}
    assert main(["modes", "--design", str(_shipped("dual.toml"))]) == 0
    text = capsys.readouterr().out
    assert "anti-phase" in text and "wall mismatch" in text and "rz" in text


def test_estimate_says_where_the_axes_are(capsys):
    from vmeter.cli import main

    assert main(["estimate", "--design", str(_shipped("dual.toml"))]) == 0
    assert "vmeter modes" in capsys.readouterr().out.splitlines()[-1]
    assert main(["estimate"]) == 0
    assert "dual-tube" not in capsys.readouterr().out


def _shipped(name):
    from importlib import resources

    return resources.files("vmeter").joinpath(f"designs/{name}")


# --------------------------------------------------------------------------- time domain

def test_meter_on_a_pair_reads_the_flow():
    """The time-domain meter on the shipped pair, water, still casing: Eq 12's S reads the flow."""
    from vmeter.instrument import MeterConfig, simulate

    d = dual_design().with_fluid("water")
    m = cached_model(d)
    flow = 0.1 * d.flow.nominal_max_kg_s
    s = simulate(d, 6.0, flow, model=m, config=MeterConfig(sensor_noise=False))
    assert abs(s.reading_mean_kg_s / flow - 1) < 1e-3


@pytest.mark.slow
def test_time_domain_on_a_mismatched_pair_matches_eq16():
    """Table 1 exp 4 (120 s) on the pair with tube B's wall 2 % thicker, sensor noise off (the
    mismatch's error, ~10 µrad, is below the sensors' noise floor): RMS of Δφ against Eq 16."""
    from vmeter.experiments.disturbances import table1_disturbances
    from vmeter.experiments.table1 import run_one

    d = with_pair_mismatch(dual_design(), 0.02)
    d = dataclasses.replace(d, sensors=dataclasses.replace(d.sensors, noise_density_m_rthz=0.0))
    dist = next(x for x in table1_disturbances() if x.experiment == 4)
    r = run_one(d, dist, model=cached_model(d), periods=6, no_range=False, progress=False)
    assert r.measure_s > 119.0
    assert abs(r.ratio - 1) < 0.05, (r.measured_rms_rad, r.model_rad)


def test_view_draws_both_tubes_moving(tmp_path, capsys):
    """``vmeter run --save`` on the pair: the 3-D tube is two line strips at rest and at every
    output instant, each tube its own, moving as its modal coordinates say."""
    from test_view_rrd import read_rrd

    from vmeter.cli import main
    from vmeter.view import layout as L

    rrd = tmp_path / "pair.rrd"
    assert main(["run", "--design", str(_shipped("dual.toml")), "--duration", "0.5",
                 "--no-record", "--save", str(rrd), "--json"]) == 0
    capsys.readouterr()
    data, static = read_rrd(rrd)
    g = cached_model(dual_design()).geometry()
    a, b = g.strips()
    rest = static["/" + L.tube_path("total", "rest")]["LineStrips3D:strips"][0]
    assert len(rest) == 2
    np.testing.assert_allclose(np.asarray(rest[0], float), g.node_xyz_m[a], atol=1e-7)
    np.testing.assert_allclose(np.asarray(rest[1], float), g.node_xyz_m[b], atol=1e-7)
    _, strips = data[("/" + L.tube_path("total", "line"), "LineStrips3D:strips")]
    assert len(strips) > 0 and all(len(s) == 2 for s in strips)
    moved = np.asarray(strips[-1][0], float) - g.node_xyz_m[a]
    moved_b = np.asarray(strips[-1][1], float) - g.node_xyz_m[b]
    # the drive mode moves the tubes against each other along y
    assert np.max(np.abs(moved[:, 1])) > 0
    assert np.dot(moved[:, 1], moved_b[:, 1]) < 0


# --------------------------------------------------------------------------- flexible manifolds

def flexible(design, k_n_m: float, k_n_m_rad: float, mass_kg: float = 0.05,
             inertia_kg_m2: float = 5e-6):
    return dataclasses.replace(design, pair=dataclasses.replace(
        design.pair, manifold_stiffness_n_m=(k_n_m,) * 3, manifold_stiffness_n_m_rad=(k_n_m_rad,) * 3,
        manifold_mass_kg=mass_kg, manifold_inertia_kg_m2=(inertia_kg_m2,) * 3))


def test_stiff_manifolds_are_the_rigid_ones():
    d = dual_design().with_fluid("water")
    rigid = cached_model(d)
    stiff = build_model(flexible(d, 1e9, 1e7))
    assert np.allclose(stiff.frequencies_hz, rigid.frequencies_hz, rtol=1e-6)
    assert transfer.sensitivity(stiff) == pytest.approx(transfer.sensitivity(rigid), rel=1e-6)


def test_manifold_springs_carry_the_whole_mass_at_dc():
    """A steady a_y: the manifolds' springs hold the pair's whole mass, tubes (steel and water),
    brace bars and manifolds (the design's dimensions, not the FE matrices)."""
    from vmeter.model.design import path_length_m
    from vmeter.model.fe import build_fe

    d = flexible(dual_design().with_fluid("water"), 1e4, 1e2)
    fe = build_fe(d)
    q = np.linalg.solve(fe.K, -fe.M @ fe.R[:, 1])        # a_y = 1 m/s², static
    mesh = fe.mesh
    k_y = d.pair.manifold_stiffness_n_m[1]
    first = len(mesh.nodes_m) - 2
    pos = {int(g): i for i, g in enumerate(fe.free)}
    force = sum(k_y * q[pos[6 * n + 1]] for n in (first, first + 1))
    t, mat = d.tube, d.material
    ro, ri = t.outer_diameter_m / 2, t.inner_diameter_m / 2
    per_m = mat.density_kg_m3 * np.pi * (ro**2 - ri**2) + d.fluid.density_kg_m3 * np.pi * ri**2
    bar = mat.density_kg_m3 * np.pi * d.pair.brace_bar_diameter_m**2 / 4 * d.pair.spacing_m
    total = 2 * per_m * path_length_m(d.path()) + 2 * bar + 2 * d.pair.manifold_mass_kg
    assert force == pytest.approx(-total, rel=1e-9)


def test_flexible_manifolds_keep_the_common_mode_out(tmp_path):
    d = flexible(dual_design(), 1e3, 10.0)
    m = build_model(d)
    single = cached_model(single_tube_of(d))
    f = np.linspace(10.0, 500.0, 2000)
    t_pair = np.abs(transfer.transmissibility(m, f, "ay", demod=False))
    t_single = np.abs(transfer.transmissibility(single, f, "ay", demod=False))
    assert np.max(t_pair) <= 1e-6 * np.max(t_single)
    # the manifolds' own modes (both tubes riding on them) are in-phase ones, in the band
    assert m.frequencies_hz[0] < 30.0 and m.modes[0].tubes == "in-phase"
    again = cached_model(d)
    assert np.array_equal(again.V, m.V)
    assert again.fe.mesh.n_manifold_nodes == 2 and loads_design(d.to_toml()) == d
    g = m.geometry()
    assert g.node_xyz_m.shape[0] == len(m.fe.mesh.nodes_m) - 2
    # the tubes' ends ride on the manifolds: in the manifolds' first mode they move
    ends = [s.start for s in g.strips()]
    assert np.max(np.abs(g.mode_shapes_xyz[0, ends])) > 0


@pytest.mark.parametrize("extra,key", [
    ("manifold_stiffness_n_m = [1e4, 1e4, 1e4]", "pair.manifold_stiffness_n_m"),
    ("manifold_stiffness_n_m = [1e4, 1e4]\nmanifold_stiffness_n_m_rad = [1, 1, 1]\n"
     "manifold_mass_kg = 0.1\nmanifold_inertia_kg_m2 = [1e-5, 1e-5, 1e-5]",
     "pair.manifold_stiffness_n_m"),
    ("manifold_stiffness_n_m = [1e4, 1e4, 1e4]\nmanifold_stiffness_n_m_rad = [1, 1, 1]",
     "pair.manifold_mass_kg"),
])
def test_bad_manifold_keys(extra, key):
    with pytest.raises(DesignError) as exc:
        loads_design(f"[tube]\ncount = 2\nspacing_m = 0.01\n[pair]\n{extra}\n", source="m.toml")
    assert str(exc.value).startswith(f"m.toml: {key}"), str(exc.value)
