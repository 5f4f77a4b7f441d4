"""Tolerance studies (``vmeter study --tolerances``): reproducible draws, the statistics against
independent computations, 1 vs 2 workers, a killed study resumed, bad specs."""

import csv
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from vmeter.model.design import default_design
from vmeter.studies.spec import StudySpecError
from vmeter.studies.tolerances import load_tolerance_spec, tolerance_spec_from_dict

BIN = Path(sys.executable).parent
E0 = 193e9

SPEC = """
name = "tol"
floor = "VC-C"
n = {n}
seed = 4
[limits]
max_sensitivity_deviation_rel = 0.01
[tolerances."tube.wall_m"]
dist = "normal"
sigma_rel = 0.02
[tolerances."material.youngs_modulus_pa"]
dist = "uniform"
half_width = 4e9
[tolerances."sensors.position_m"]
dist = "normal"
sigma = 1e-4
"""


def _spec(**kw):
    raw = {"floor": "VC-C", "n": 5, "seed": 1,
           "tolerances": {"material.youngs_modulus_pa": {"dist": "normal", "sigma_rel": 0.03}}}
    raw.update(kw)
    return tolerance_spec_from_dict(raw)


def test_draws_are_reproducible_and_per_sample():
    a = _spec(n=6).draws()
    assert a == _spec(n=6).draws()
    assert _spec(n=3).draws() == a[:3]  # sample i's draw does not depend on N
    assert _spec(n=6, seed=2).draws() != a
    # adding another tolerance leaves the draws of E as they were
    both = _spec(n=6, tolerances={
        "tube.wall_m": {"dist": "uniform", "half_width": 1e-6},
        "material.youngs_modulus_pa": {"dist": "normal", "sigma_rel": 0.03}}).draws()
    assert [d["material.youngs_modulus_pa"] for d in both] == [d["material.youngs_modulus_pa"] for d in a]
    # every sample's draws are distinct (no two samples share a stream)
    assert len({d["material.youngs_modulus_pa"] for d in a}) == 6


def test_drawn_values_follow_the_stated_distributions():
    spec = tolerance_spec_from_dict({"n": 3000, "seed": 9, "tolerances": {
        "material.youngs_modulus_pa": {"dist": "normal", "sigma_rel": 0.02},
        "tube.wall_m": {"dist": "uniform", "half_width": 2e-6},
        "sensors.position_m": {"dist": "normal", "sigma": 5e-5}}})
    d = spec.draws()
    e = np.array([x["material.youngs_modulus_pa"] for x in d])
    w = np.array([x["tube.wall_m"] for x in d])
    s1 = np.array([x["sensors.point1_shift_m"] for x in d])
    s2 = np.array([x["sensors.point2_shift_m"] for x in d])
    assert stats.kstest(e, stats.norm(E0, 0.02 * E0).cdf).pvalue > 1e-3
    assert stats.kstest(w, stats.uniform(1e-4 - 2e-6, 4e-6).cdf).pvalue > 1e-3
    assert np.all(np.abs(w - 1e-4) <= 2e-6)
    assert stats.kstest(s1, stats.norm(0, 5e-5).cdf).pvalue > 1e-3
    assert abs(np.corrcoef(s1, s2)[0, 1]) < 0.1  # each sensor its own draw


def test_a_shift_moves_one_point_along_the_top_bar():
    from vmeter.studies.spec import apply_overrides

    d0 = default_design()
    d = apply_overrides(d0, {"sensors.point1_shift_m": 1e-4, "actuator.point2_shift_m": -3e-5})
    (x1, y1, z1), p2 = d.sensors.points_m
    n1 = d0.sensors.points_m[0]
    assert abs(abs(x1 - n1[0]) - 1e-4) < 1e-12 and (y1, z1) == (n1[1], n1[2])
    assert p2 == d0.sensors.points_m[1]
    a2 = d.actuator.points_m[1]
    assert abs(abs(a2[0] - d0.actuator.points_m[1][0]) - 3e-5) < 1e-12
    assert d.actuator.points_m[0] == d0.actuator.points_m[0]


def test_youngs_modulus_only_against_direct_computations(tmp_path):
    """Only E varies: each sample's S and σ_Δφ equal a direct build of that design; S scales
    as E^-1/2 (all stiffnesses scale with E, the mode shapes do not change); the summary's
    median, P95 and fail share equal numpy's and the Clopper–Pearson beta quantiles of the
    directly computed values."""
    from vmeter.floor import floor_curve
    from vmeter.frequency.transfer import sensitivity, sigma_dphi
    from vmeter.model import build_model
    from vmeter.studies.tolerances import run_tolerance_study

    lim = 0.02
    spec = _spec(n=11, limits={"max_sensitivity_deviation_rel": lim})
    res = run_tolerance_study(spec, tmp_path / "out", workers=1, progress=False, plots=True)
    assert res.n_computed == 12 and (tmp_path / "out" / "tolerances.png").stat().st_size > 1000
    f, psd = floor_curve("VC-C")
    d0 = default_design()
    m0 = build_model(d0)
    s0 = sensitivity(m0)
    with open(tmp_path / "out" / "samples.csv", newline="") as fh:
        samples = list(csv.DictReader(fh))
    assert [int(r["sample"]) for r in samples] == list(range(11))
    s_direct, sig_direct = [], []
    for r in samples:
        e = float(r["material.youngs_modulus_pa"])
        d = dataclasses.replace(d0, material=dataclasses.replace(d0.material, youngs_modulus_pa=e))
        m = build_model(d)
        s_direct.append(sensitivity(m))
        sig_direct.append(sigma_dphi(m, f, psd))
        assert float(r["sensitivity_rad_s_kg"]) == pytest.approx(s_direct[-1], rel=1e-12)
        assert float(r["sigma_dphi_rad"]) == pytest.approx(sig_direct[-1], rel=1e-12)
        assert s_direct[-1] == pytest.approx(s0 * (e / E0) ** -0.5, rel=1e-6)
    rep = res.report()
    assert rep["nominal"]["sensitivity_rad_s_kg"] == pytest.approx(s0, rel=1e-12)
    assert rep["sensitivity_rad_s_kg"]["median"] == pytest.approx(np.median(s_direct), rel=1e-12)
    assert rep["sensitivity_rad_s_kg"]["p95"] == pytest.approx(np.percentile(s_direct, 95), rel=1e-12)
    assert rep["sigma_dphi_rad"]["median"] == pytest.approx(np.median(sig_direct), rel=1e-12)
    assert rep["sigma_dphi_rad"]["p95"] == pytest.approx(np.percentile(sig_direct, 95), rel=1e-12)
    # the median sample is the one of median E (S falls as E rises)
    e_all = [float(r["material.youngs_modulus_pa"]) for r in samples]
    assert rep["sensitivity_rad_s_kg"]["median"] == pytest.approx(
        s0 * (np.median(e_all) / E0) ** -0.5, rel=1e-6)
    k = sum(1 for e in e_all if abs((e / E0) ** -0.5 - 1) > lim)
    n = len(e_all)
    assert rep["fail"]["count"] == k and rep["fail"]["share"] == k / n
    lo = stats.beta.ppf(0.025, k, n - k + 1) if k else 0.0
    hi = stats.beta.ppf(0.975, k + 1, n - k) if k < n else 1.0
    assert rep["fail"]["ci95"] == pytest.approx([lo, hi], rel=1e-9, abs=1e-12)
    assert any(w["code"] == "few_samples" for w in rep["warnings"])


def test_one_and_two_workers_give_the_same_study(tmp_path):
    from vmeter.studies.tolerances import run_tolerance_study

    path = tmp_path / "tol.toml"
    path.write_text(SPEC.format(n=8))
    spec = load_tolerance_spec(path)
    one = run_tolerance_study(spec, tmp_path / "w1", workers=1, progress=False, plots=False)
    two = run_tolerance_study(spec, tmp_path / "w2", workers=2, progress=False, plots=False)
    assert (tmp_path / "w1" / "samples.csv").read_text() == (tmp_path / "w2" / "samples.csv").read_text()
    assert one.summary == two.summary
    pids = {r["pid"] for r in two.rows}
    assert len(pids) == 2  # both workers took samples


def _rows(path: Path) -> int:
    if not path.exists():
        return 0
    text = path.read_text()
    return max(0, text[: text.rfind("\n") + 1].count("\n") - 1)


def test_a_killed_tolerance_study_resumes_to_the_same_result(tmp_path):
    path = tmp_path / "tol.toml"
    path.write_text(SPEC.format(n=10))
    whole = tmp_path / "whole"
    cmd = [str(BIN / "vmeter"), "study", "--tolerances", str(path), "--workers", "1", "--json",
           "--no-plots"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    ref = subprocess.run([*cmd, "--out", str(whole)], capture_output=True, text=True, timeout=600,
                         env=env)
    assert ref.returncode == 0, ref.stderr
    ref = json.loads(ref.stdout)
    out = tmp_path / "killed"
    first = subprocess.Popen([*cmd, "--out", str(out)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True, env=env)
    t0 = time.monotonic()
    while _rows(out / "results.csv") < 3:
        assert first.poll() is None, first.stderr.read()
        assert time.monotonic() - t0 < 300
        time.sleep(0.05)
    os.killpg(first.pid, signal.SIGKILL)  # the study and its local worker
    first.wait(timeout=30)
    done = _rows(out / "results.csv")
    assert 3 <= done < 11
    second = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True,
                            timeout=600, env=env)
    assert second.returncode == 0, second.stderr
    rep = json.loads(second.stdout)
    assert rep["already_done"] == done and rep["computed"] == 11 - done
    for k in ("sensitivity_rad_s_kg", "sensitivity_deviation_rel", "sigma_dphi_rad",
              "flow_error_kg_s", "fail", "nominal", "warnings"):
        assert rep[k] == ref[k], k
    assert (out / "samples.csv").read_text() == (whole / "samples.csv").read_text()


@pytest.mark.parametrize("raw, match", [
    ({"tolerances": {"tube.wall_m": {"dist": "normal", "sigma": 1e-6}}}, "n:"),
    ({"n": 0, "tolerances": {"tube.wall_m": {"dist": "normal", "sigma": 1e-6}}}, "n:"),
    ({"n": 5}, "tolerances"),
    ({"n": 5, "tolerances": {"tube.wall_m": {"dist": "lognormal", "sigma": 1e-6}}}, "dist"),
    ({"n": 5, "tolerances": {"tube.wall_m": {"dist": "normal", "half_width": 1e-6}}}, "half_width"),
    ({"n": 5, "tolerances": {"tube.wall_m": {"dist": "normal"}}}, "exactly one"),
    ({"n": 5, "tolerances": {"tube.wall_m": {"dist": "normal", "sigma": -1.0}}}, ">= 0"),
    ({"n": 5, "tolerances": {"tube.nope_m": {"dist": "normal", "sigma": 1e-6}}}, "tube.nope_m"),
    ({"n": 5, "tolerances": {"sensors.position_m": {"dist": "normal", "sigma_rel": 0.1}}}, "metres"),
    ({"n": 5, "tolerances": {"sensors.position_m": {"dist": "normal", "sigma": 1e-5},
                             "sensors.point1_shift_m": {"dist": "normal", "sigma": 1e-5}}}, "twice"),
    ({"n": 5, "limits": {"max_wobble": 1.0},
      "tolerances": {"tube.wall_m": {"dist": "normal", "sigma": 1e-6}}}, "limits.max_wobble"),
    ({"n": 5, "floor": ["VC-C", "VC-A"],
      "tolerances": {"tube.wall_m": {"dist": "normal", "sigma": 1e-6}}}, "floor"),
    ({"n": 5, "colour": 1, "tolerances": {"tube.wall_m": {"dist": "normal", "sigma": 1e-6}}}, "unknown key"),
    ({"n": 5, "base": "dual", "tolerances": {"tube.wall_m": {"dist": "normal", "sigma": 1e-6},
                                             "tubes.wall_m": {"dist": "normal", "sigma": 1e-6}}},
     "replaces the shared one"),
    ({"n": 5, "base": "dual", "tolerances": {
        "pair.wall_mismatch_rel": {"dist": "normal", "sigma_rel": 0.01}}}, "itself relative"),
])
def test_bad_tolerance_specs_name_the_key(raw, match):
    with pytest.raises(StudySpecError, match=match):
        tolerance_spec_from_dict(raw)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "vmeter.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_cli_bad_tolerance_specs_are_one_line_and_exit_2(tmp_path):
    cases = {
        "dist.toml": 'n = 5\n[tolerances."tube.wall_m"]\ndist = "gauss"\nsigma = 1e-6\n',
        "floor.toml": 'n = 5\nfloor = "VC-Q"\n[tolerances."tube.wall_m"]\ndist = "normal"\nsigma = 1e-6\n',
        "toml.toml": 'n = 5\n[tolerances."tube.wall_m"\n',
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        r = _cli("study", "--tolerances", str(tmp_path / name), "--out", str(tmp_path / "o"))
        assert r.returncode == 2, (name, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
        assert not (tmp_path / "o").exists()
    r = _cli("study", "--tolerances", str(tmp_path / "missing.toml"))
    assert r.returncode == 2 and "no such tolerance spec" in r.stderr
    r = _cli("study")
    assert r.returncode == 2 and "--tolerances" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    # a tolerance spec given as a study spec says how to run it
    r = _cli("study", str(Path(__file__).resolve().parents[1] / "examples/studies/tolerances.toml"))
    assert r.returncode == 2 and "--tolerances" in r.stderr and "Traceback" not in r.stderr


def test_shipped_tolerance_specs_load():
    ex = Path(__file__).resolve().parents[1] / "examples/studies"
    spec = load_tolerance_spec(ex / "tolerances.toml")
    assert spec.n == 1000 and spec.limits.given() and len(spec.draw(0)) == 7
    assert all(math.isfinite(v) for v in spec.draw(999).values())
    dual = load_tolerance_spec(ex / "tolerances-dual.toml")
    assert dual.base.pair is not None and len(dual.draw(0)) == 9
    assert {"tube_a.wall_m", "tube_b.wall_m"} <= set(dual.draw(0))


def test_per_tube_keys_and_the_mismatch_on_a_dual_tube_design():
    """``pair.wall_mismatch_rel`` makes the design the dual-tube model's own mismatch helper
    makes; ``tube_a.``/``tube_b.`` change one tube; ``tubes.`` draws each tube apart."""
    from vmeter.model.design import dual_design, with_pair_mismatch
    from vmeter.studies.spec import apply_overrides

    d = dual_design()
    assert apply_overrides(d, {"pair.wall_mismatch_rel": 0.013}) == with_pair_mismatch(d, wall_rel=0.013)
    a = apply_overrides(d, {"tube_a.wall_m": 1.02e-4})
    assert a.tube.wall_m == 1.02e-4 and a.pair.tube_b == d.tube
    b = apply_overrides(d, {"tube_b.outer_diameter_m": 0.71e-3, "tube.wall_m": 0.9e-4})
    assert b.tube.wall_m == 0.9e-4 and b.pair.tube_b.wall_m == 0.9e-4  # tube. keys: both, first
    assert b.tube.outer_diameter_m == 0.70e-3 and b.pair.tube_b.outer_diameter_m == 0.71e-3
    spec = tolerance_spec_from_dict({"base": "dual", "n": 400, "tolerances": {
        "tubes.wall_m": {"dist": "normal", "sigma_rel": 0.01},
        "pair.wall_mismatch_rel": {"dist": "uniform", "half_width": 0.004}}})
    dr = spec.draws()
    wa = np.array([x["tube_a.wall_m"] for x in dr])
    wb = np.array([x["tube_b.wall_m"] for x in dr])
    mm = np.array([x["pair.wall_mismatch_rel"] for x in dr])
    assert abs(np.corrcoef(wa, wb)[0, 1]) < 0.15 and np.all(np.abs(mm) <= 0.004)
    assert stats.kstest(wb, stats.norm(1e-4, 1e-6).cdf).pvalue > 1e-3
    for key in ("tubes.wall_m", "tube_b.wall_m", "pair.wall_mismatch_rel"):
        with pytest.raises(StudySpecError, match="dual-tube"):
            tolerance_spec_from_dict({"n": 2, "tolerances": {key: {"dist": "normal", "sigma": 1e-6}}})


@pytest.mark.slow
def test_dual_tube_tolerance_study_against_direct_computations(tmp_path):
    """A mismatch-only study of the shipped dual-tube design: each sample's S and σ_Δφ equal a
    direct build of the dual-tube model's own mismatched design, and the symmetric nominal
    pair is a valid meter whose σ_Δφ the mismatch raises."""
    from vmeter.floor import floor_curve
    from vmeter.frequency.transfer import sensitivity, sigma_dphi
    from vmeter.model import build_model
    from vmeter.model.design import dual_design, with_pair_mismatch
    from vmeter.studies.tolerances import run_tolerance_study

    spec = tolerance_spec_from_dict({"base": "dual", "n": 2, "seed": 3, "tolerances": {
        "pair.wall_mismatch_rel": {"dist": "normal", "sigma": 0.01}}})
    res = run_tolerance_study(spec, tmp_path / "out", workers=1, progress=False, plots=False)
    rep = res.report()
    assert rep["nominal"]["valid"] and rep["valid"] == 2
    f, psd = floor_curve("VC-C")
    for r in res.rows:
        m = build_model(with_pair_mismatch(dual_design(), wall_rel=r["pair.wall_mismatch_rel"]))
        assert r["sensitivity_rad_s_kg"] == pytest.approx(sensitivity(m), rel=1e-12)
        assert r["sigma_dphi_rad:VC-C"] == pytest.approx(sigma_dphi(m, f, psd), rel=1e-12)
        assert r["sigma_dphi_rad:VC-C"] > 1e3 * rep["nominal"]["sigma_dphi_rad"]
