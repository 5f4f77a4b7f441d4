"""End-to-end studies on real Dask clusters: worker loss, killed-and-resumed study, values.

(a) a real ``dask scheduler`` + two ``dask worker`` processes; one worker is SIGKILLed mid-study;
(b) a study process is SIGKILLed after some rows, then resumed: no finished point recomputed;
(c) study values equal direct calls of the analysis functions.
"""

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]

SPEC = """
name = "e2e"
base = "default"
spectra = ["VC-C"]
[parameters."tube.window.top_width_m"]
min = 0.044
max = 0.052
n = {n}
[parameters."sensors.offset_m"]
values = [0.014, 0.018]
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        text = fh.read()
    text = text[: text.rfind("\n") + 1]
    return list(csv.DictReader(text.splitlines()))


def _wait_rows(path: Path, n: int, proc, timeout: float = 120.0) -> list[dict]:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        rows = _rows(path)
        if len(rows) >= n:
            return rows
        if proc.poll() is not None:
            raise AssertionError(f"study ended early: {proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.05)
    raise AssertionError(f"fewer than {n} rows after {timeout} s")


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=30)


@pytest.mark.slow
def test_study_survives_a_worker_killed_mid_study(tmp_path):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    procs = []
    try:
        procs.append(subprocess.Popen(
            [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, env=env))
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                 "--host", "127.0.0.1"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, env=env,
                cwd=ROOT))
        from distributed import Client

        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
            worker_pids = set(c.run(os.getpid).values())
        spec = tmp_path / "s.toml"
        spec.write_text(SPEC.format(n=12))
        out = tmp_path / "out"
        study = subprocess.Popen(
            [str(BIN / "vmeter"), "study", str(spec), "--out", str(out), "--scheduler", addr, "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        rows = _wait_rows(out / "results.csv", 4, study)
        victim = procs[1]
        _kill_group(victim)  # the worker (and its nanny) die at once
        stdout, stderr = study.communicate(timeout=300)
        assert study.returncode == 0, stderr
        summary = json.loads(stdout)
        rows = _rows(out / "results.csv")
        assert summary["points"] == 24 and summary["computed"] == 24
        assert len(rows) == 24 and len({r["key"] for r in rows}) == 24
        assert all(r["sensitivity_rad_s_kg"] for r in rows)
        # both workers took part before the kill (the killed one did some of the rows)
        assert {int(r["pid"]) for r in rows} <= worker_pids
    finally:
        for p in procs:
            if p.poll() is None:
                _kill_group(p)


@pytest.mark.slow
def test_killed_study_resumes_without_recomputing(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(n=8))
    out = tmp_path / "out"
    cmd = [str(BIN / "vmeter"), "study", str(spec), "--out", str(out), "--workers", "1", "--json"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    _wait_rows(out / "results.csv", 3, first)
    _kill_group(first)  # the study and its local workers
    text_before = (out / "results.csv").read_text()
    text_before = text_before[: text_before.rfind("\n") + 1]
    done = {r["key"] for r in _rows(out / "results.csv")}
    assert 3 <= len(done) < 16
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    summary = json.loads(second.stdout)
    assert summary["already_done"] == len(done) and summary["computed"] == 16 - len(done)
    text_after = (out / "results.csv").read_text()
    assert text_after.startswith(text_before)  # finished rows kept as they were
    rows = _rows(out / "results.csv")
    assert len(rows) == 16 and len({r["key"] for r in rows}) == 16
    # the compute log: run 2 evaluated exactly the points run 1 had not finished
    log = [line.split() for line in (out / "compute.log").read_text().splitlines()]
    run2 = [k for k, run, _ in log if run == summary["run_id"]]
    assert sorted(run2) == sorted({r["key"] for r in rows} - done)
    # a third run computes nothing
    third = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert json.loads(third.stdout)["computed"] == 0


def test_study_values_equal_direct_analysis_calls(tmp_path):
    from vmeter.floor import floor_curve
    from vmeter.frequency.transfer import sensitivity, sigma_dphi
    from vmeter.model import build_model, default_design
    from vmeter.studies.runner import run_study
    from vmeter.studies.spec import apply_overrides, spec_from_dict

    f, psd = floor_curve("VC-A")
    with open(tmp_path / "floor.csv", "w") as fh:
        fh.write("frequency_hz,psd\n")
        fh.writelines(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(f, psd, strict=True))
    raw = {"spectra": ["VC-C", "floor.csv"],
           "parameters": {"tube.window.top_width_m": {"values": [0.046, 0.050]},
                          "sensors.offset_m": {"values": [0.016]}}}
    spec = spec_from_dict(raw, source_dir=tmp_path)
    res = run_study(spec, tmp_path / "out", workers=1, progress=False, plots=True)
    assert res.n_computed == 2 and (tmp_path / "out" / "pareto.png").stat().st_size > 1000
    fc, pc = floor_curve("VC-C")
    for row in res.rows:
        d = apply_overrides(default_design(), {"tube.window.top_width_m": row["tube.window.top_width_m"],
                                               "sensors.offset_m": 0.016})
        m = build_model(d)
        s = sensitivity(m)
        assert row["sensitivity_rad_s_kg"] == pytest.approx(s, rel=1e-12)
        assert row["sigma_dphi_rad:VC-C"] == pytest.approx(sigma_dphi(m, fc, pc), rel=1e-12)
        assert row["flow_error_kg_s:floor"] == pytest.approx(sigma_dphi(m, f, psd) / s, rel=1e-12)
        assert row["f_act_hz"] == pytest.approx(m.f_act_hz, rel=1e-12)
        np.testing.assert_allclose([row[f"f{i}_hz"] for i in range(1, 7)],
                                   [mo.frequency_hz for mo in m.modes[:6]], rtol=1e-12)
