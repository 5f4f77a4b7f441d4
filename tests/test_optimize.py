"""`vmeter optimize` (issue 7): a design with >= 2x lower vibration error at equal or higher S,
confirmed by a time-domain run; the written design re-evaluated independently."""

import json
import subprocess
import sys

import pytest

from vmeter.floor import floor_curve
from vmeter.frequency import transfer
from vmeter.model import build_model, default_design, load_design


@pytest.mark.slow
def test_optimize_halves_the_vibration_error_and_the_time_domain_agrees(tmp_path):
    out = tmp_path / "best.toml"
    r = subprocess.run(
        [sys.executable, "-m", "vmeter.cli", "optimize", "--spectrum", "VC-C", "--maxiter", "2",
         "--popsize", "4", "--seed", "0", "--check-duration", "30", "--workers", "2",
         "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(r.stdout)
    base, best = d["base"], d["best"]
    assert best["valid"]
    assert best["sensitivity_rad_s_kg"] >= base["sensitivity_rad_s_kg"]
    assert base["flow_error_kg_s"] / best["flow_error_kg_s"] >= 2.0
    td = d["time_domain"]
    assert abs(td["simulated_kg_s"] / td["predicted_kg_s"] - 1) < 0.15

    # independent re-evaluation of the written design and of the default
    f, psd = floor_curve("VC-C")

    def error(design):
        m = build_model(design)
        return transfer.sigma_dphi(m, f, psd) / transfer.sensitivity(m), transfer.sensitivity(m)

    e_best, s_best = error(load_design(out))
    e_base, s_base = error(default_design())
    assert s_best >= s_base
    assert e_base / e_best >= 2.0
    assert abs(e_best / best["flow_error_kg_s"] - 1) < 1e-6
