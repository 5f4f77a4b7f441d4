"""Study machinery: specs, overrides, keys, Pareto front, results table, CLI errors (fast)."""

import math
import subprocess
import sys

import numpy as np
import pytest

from vmeter.errors import DesignError
from vmeter.model.design import default_design
from vmeter.studies.pareto import pareto_front
from vmeter.studies.runner import ResultsTable, StudyRunError
from vmeter.studies.spec import StudySpecError, apply_overrides, point_key, spec_from_dict


def test_sensor_offset_moves_both_points_on_the_top_bar():
    base = default_design()
    d = apply_overrides(base, {"sensors.offset_m": 0.012})
    w = base.tube.window
    z = w.leg_height_m + w.height_m
    assert d.sensors.points_m == ((0.012, 0.0, z), (-0.012, 0.0, z))
    assert d.actuator.points_m == base.actuator.points_m
    # a taller window carries the points with the top bar
    d2 = apply_overrides(base, {"tube.window.height_m": 0.050})
    assert d2.tube.window.height_m == 0.050
    assert all(p[2] == pytest.approx(w.leg_height_m + 0.050) for p in d2.sensors.points_m + d2.actuator.points_m)
    assert apply_overrides(base, {"damping.ratio": 0.01}).damping.ratio == (0.01,)
    with pytest.raises(DesignError, match="not on the tube"):  # beyond the top bar
        apply_overrides(base, {"sensors.offset_m": 0.030})
    with pytest.raises(DesignError, match="unknown design key"):
        apply_overrides(base, {"tube.window.widht_m": 0.05})
    with pytest.raises(DesignError, match="must be > 0"):
        apply_overrides(base, {"tube.wall_m": -1.0})


def test_grid_and_random_points_and_keys():
    raw = {"parameters": {"tube.window.top_width_m": {"min": 0.04, "max": 0.05, "n": 3},
                          "sensors.offset_m": {"values": [0.015, 0.02]}}}
    spec = spec_from_dict(raw)
    pts = spec.points()
    assert len(pts) == 6 and pts[0] == {"tube.window.top_width_m": 0.04, "sensors.offset_m": 0.015}
    rnd = spec_from_dict({**raw, "sampling": {"method": "random", "n": 7, "seed": 3}})
    p1, p2 = rnd.points(), spec_from_dict({**raw, "sampling": {"method": "random", "n": 7, "seed": 3}}).points()
    assert p1 == p2 and len(p1) == 7
    assert all(0.04 <= p["tube.window.top_width_m"] <= 0.05 for p in p1)
    base = default_design()
    k = point_key(base, pts[0], ("curve:VC-C",), "ay", 10.0)
    assert k == point_key(base, dict(reversed(list(pts[0].items()))), ("curve:VC-C",), "ay", 10.0)
    assert k != point_key(base, pts[1], ("curve:VC-C",), "ay", 10.0)
    assert k != point_key(base, pts[0], ("curve:VC-A",), "ay", 10.0)
    assert k != point_key(base.with_fluid("water"), pts[0], ("curve:VC-C",), "ay", 10.0)


@pytest.mark.parametrize("raw, match", [
    ({"spectra": []}, "spectra"),
    ({"sampling": {"method": "sobol"}}, "sampling.method"),
    ({"sampling": {"method": "random"}}, "sampling.n"),
    ({"parameters": {"tube.window.top_width_m": {"min": 0.05, "max": 0.04}}}, "min <= max"),
    ({"parameters": {"tube.nope_m": {"min": 0.04, "max": 0.05}}}, "unknown design key"),
    ({"axis": "up"}, "axis"),
    ({"colour": 1}, "unknown key"),
    ({"sampling": {"method": "random", "n": 3, "seed": -1}}, "sampling.seed"),  # was numpy's traceback
])
def test_bad_specs_name_the_key(raw, match):
    with pytest.raises((StudySpecError, DesignError), match=match):
        spec_from_dict(raw)


def test_pareto_front_matches_brute_force():
    rng = np.random.default_rng(0)
    rows = [{"key": str(i), "valid": bool(rng.random() > 0.2), "sensitivity_rad_s_kg": float(rng.uniform(1, 100)),
             "flow_error_kg_s:X": float(rng.uniform(1e-7, 1e-5))} for i in range(300)]
    front = {r["key"] for r in pareto_front(rows, "X")}
    valid = [r for r in rows if r["valid"]]

    def dominated(r):
        return any(o["sensitivity_rad_s_kg"] >= r["sensitivity_rad_s_kg"] and o["flow_error_kg_s:X"] <= r["flow_error_kg_s:X"]
                   and o is not r for o in valid)
    assert front == {r["key"] for r in valid if not dominated(r)}
    assert len(front) >= 3


def test_results_table_resumes_and_cuts_a_half_written_line(tmp_path):
    cols = ["key", "run_id", "valid", "reason", "x"]
    t = ResultsTable(tmp_path / "r.csv", cols)
    t.append({"key": "a", "run_id": "1", "valid": True, "reason": "", "x": 0.5})
    t.append({"key": "b", "run_id": "1", "valid": False, "reason": "too close, 3 Hz", "x": 1.5})
    with open(tmp_path / "r.csv", "a") as fh:
        fh.write("c,1,tr")  # killed mid-write
    t2 = ResultsTable(tmp_path / "r.csv", cols)
    assert set(t2.rows) == {"a", "b"} and t2.rows["b"]["reason"] == "too close, 3 Hz"
    assert t2.rows["a"]["valid"] is True and t2.rows["a"]["x"] == 0.5
    t2.append({"key": "c", "run_id": "2", "valid": True, "reason": "", "x": math.pi})
    assert ResultsTable(tmp_path / "r.csv", cols).rows["c"]["x"] == math.pi
    with pytest.raises(StudyRunError, match="different study"):
        ResultsTable(tmp_path / "r.csv", cols + ["y"])


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vmeter.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('spectra = ["VC-Q"]\n')
    r = _cli("study", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "VC-Q" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _cli("study", str(tmp_path / "missing.toml"))
    assert r.returncode == 2 and "no such study spec" in r.stderr
    r = _cli("study", "/dev/null")  # it exists: said "no such study spec"
    assert r.returncode == 2 and "not a regular file" in r.stderr
    csv = tmp_path / "floor.csv"
    csv.write_text("frequency_hz,psd\n10,1e-6\n5,1e-6\n")
    r = _cli("site", str(csv))
    assert r.returncode == 2 and "strictly increasing" in r.stderr and "Traceback" not in r.stderr
    existing = tmp_path / "opt.toml"
    existing.write_text("keep me")
    r = _cli("optimize", "--out", str(existing))
    assert r.returncode == 2 and "exists" in r.stderr and existing.read_text() == "keep me"
    # refused before the search starts (--max-f-act 0 was a ZeroDivisionError on every worker,
    # the others ran the whole search first)
    for flags, needle in ((["--max-f-act", "0"], "--max-f-act"),
                          (["--min-separation", "nan"], "--min-separation"),
                          (["--check-duration", "-1"], "--check-duration"),
                          (["--check-duration", "1e30"], "--check-duration")):
        r = _cli("optimize", "--out", str(tmp_path / "new.toml"), *flags)
        assert r.returncode == 2 and needle in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "new.toml").exists()


def test_example_specs_load():
    from pathlib import Path

    from vmeter.studies.spec import load_spec
    from vmeter.studies.tolerances import load_tolerance_spec

    specs = sorted((Path(__file__).resolve().parents[1] / "examples" / "studies").glob("*.toml"))
    assert specs
    for p in specs:
        if "[tolerances." in p.read_text():
            assert load_tolerance_spec(p).draws()
            continue
        spec = load_spec(p)
        assert spec.points()


def test_dominant_frequencies_of_a_known_cumulative_curve():
    from vmeter.studies.site import dominant_frequencies

    f = np.linspace(0.0, 200.0, 20001)
    # mean-square density: uniform on 80–90 Hz (3/4 of the total) and 100–110 Hz (1/4)
    dens = np.where((f >= 80) & (f < 90), 3.0, 0.0) + np.where((f >= 100) & (f < 110), 1.0, 0.0)
    c2 = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(f))])
    d = dominant_frequencies(f, np.sqrt(c2))
    assert d["f05_hz"] == pytest.approx(80.0 + 0.05 * 40 / 3, abs=0.02)
    assert d["f50_hz"] == pytest.approx(80.0 + 0.5 * 40 / 3, abs=0.02)
    assert d["f95_hz"] == pytest.approx(100.0 + (0.95 - 0.75) * 40, abs=0.02)
    assert 80 <= d["peak_hz"] <= 90
    assert d["bands"][0]["centre_hz"] == 80.0  # the 80 Hz band holds 71–89 Hz


def test_report_of_a_study_with_no_valid_design_warns_nothing(tmp_path):
    """Every design refused (e.g. bounds beyond any plausible size): the plots say so, and
    matplotlib is not left to warn about an empty legend."""
    import warnings

    from vmeter.studies.pareto import write_outputs

    rows = [{"key": str(i), "valid": False, "reason": "design: not a plausible size",
             "tube.wall_m": 1e-4, "sensitivity_rad_s_kg": math.nan,
             "flow_error_kg_s:VC-C": math.nan} for i in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pngs = write_outputs(tmp_path, rows, [], ["tube.wall_m"], ["VC-C"], "VC-C")
    assert [p.name for p in pngs][:1] == ["pareto.png"] and all(p.stat().st_size for p in pngs)
