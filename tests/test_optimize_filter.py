"""`vmeter optimize` with the demodulation filter as a design variable: the Pareto front of
σΔφ against the reading's rise time (checked against a brute-force dominance test), the
rise-time bound, the time-domain flow step against the prediction, bad input as one line."""

import dataclasses
import json
import subprocess
import sys

import pytest

from vmeter.floor import floor_curve
from vmeter.frequency.reading_response import reading_rise_time_s
from vmeter.model import build_model, default_design, load_design
from vmeter.studies.optimize import DEFAULT_BOUNDS, FilterSpace, Problem, filter_front


def _cli(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "vmeter.cli", "optimize", *args],
                          capture_output=True, text=True, timeout=timeout)


def _dominated(r, rows, col):
    return any(o is not r and o["rise_time_s"] <= r["rise_time_s"] and o[col] <= r[col]
               and (o["rise_time_s"] < r["rise_time_s"] or o[col] < r[col]) for o in rows)


def test_filter_front_is_the_set_no_filter_beats_in_both():
    d = default_design()
    f, psd = floor_curve("VC-C")
    problem = Problem(base=d, keys=tuple(DEFAULT_BOUNDS), bounds=tuple(DEFAULT_BOUNDS.values()),
                      spectrum=("VC-C", f, psd, None), filter=FilterSpace((3.0, 8.0), (2, 3), 1),
                      max_rise_s=0.07)
    rows, front = filter_front(problem, d, n_cutoffs=3)
    col = "flow_error_kg_s:VC-C"
    assert len(rows) == 3 * 2 * 2
    valid = [r for r in rows if r["valid"]]
    brute = [r for r in valid if not _dominated(r, valid, col)]
    assert sorted(map(id, front)) == sorted(map(id, brute))
    assert [r["rise_time_s"] for r in front] == sorted(r["rise_time_s"] for r in front)
    assert all(r["within_max_rise"] == (r["rise_time_s"] <= 0.07) for r in rows)
    # each row's rise time is that of the design built afresh with its filter
    for r in front[:2]:
        e = dataclasses.replace(d.electronics, lpf_cutoff_hz=r["lpf_cutoff_hz"],
                                lpf_order=r["lpf_order"], lpf_notches_hz=tuple(r["lpf_notches_hz"]),
                                lpf_notch_q=5.0)
        fresh = build_model(dataclasses.replace(d, electronics=e))
        assert abs(reading_rise_time_s(fresh) / r["rise_time_s"] - 1) < 1e-9


@pytest.mark.parametrize("args,word", [
    (["--max-rise-s", "-0.1"], "--max-rise-s"),
    (["--max-rise-s", "0"], "--max-rise-s"),
    (["--cutoff-range", "8,3"], "--cutoff-range"),
    (["--cutoff-range", "1,60"], "--cutoff-range"),
    (["--order-range", "2.5,4"], "--order-range"),
    (["--notches", "-1"], "--notches"),
    (["--notch-q", "nan"], "--notch-q"),
    ("notch", "lpf_notches_hz"),
    ("key", "lpf_notch_width"),
])
def test_bad_filter_input_is_one_line_and_exit_2(tmp_path, args, word):
    if isinstance(args, str):
        text = default_design().to_toml()
        extra = "lpf_notches_hz = [5000.0]" if args == "notch" else "lpf_notch_width = 3.0"
        base = tmp_path / "base.toml"
        base.write_text(text.replace("[electronics]\n", f"[electronics]\n{extra}\n"))
        args = ["--base", str(base)]
    r = _cli(*args, "--out", str(tmp_path / "out.toml"), timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out.toml").exists()


@pytest.mark.slow
def test_optimize_with_the_filter_reports_its_front_and_the_step_agrees(tmp_path):
    out = tmp_path / "best.toml"
    r = _cli("--spectrum", "VC-C", "--maxiter", "2", "--popsize", "3", "--seed", "1",
             "--cutoff-range", "3,8", "--order-range", "2,4", "--notches", "1",
             "--max-rise-s", "0.07", "--check-duration", "20", "--workers", "2",
             "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout)
    best, front = s["best"], s["pareto_front"]
    assert s["max_rise_s"] == 0.07 and isinstance(s["warnings"], list)
    assert best["valid"] and best["rise_time_s"] <= 0.07
    assert 3.0 <= best["lpf_cutoff_hz"] <= 8.0 and best["lpf_order"] in (2, 3, 4)
    col = "flow_error_kg_s"
    assert front and not any(_dominated(p, front, col) for p in front)
    # the written design: its filter, its rise time and error as reported
    d = load_design(out)
    assert d.electronics.lpf_cutoff_hz == best["lpf_cutoff_hz"]
    assert list(d.electronics.lpf_notches_hz) == best["lpf_notches_hz"]
    assert abs(reading_rise_time_s(build_model(d)) / best["rise_time_s"] - 1) < 1e-9
    step = s["step_response"]
    assert abs(step["simulated_rise_s"] / step["predicted_rise_s"] - 1) < 0.02
    assert abs(step["predicted_rise_s"] / best["rise_time_s"] - 1) < 1e-9
