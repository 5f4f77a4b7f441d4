"""``vmeter experiment designs``: four designs under Table 1's five disturbances, Eq 16 against
the time-domain meter."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

from vmeter.cli import main
from vmeter.experiments.disturbances import table1_disturbances
from vmeter.frequency import transfer
from vmeter.model.design import loads_design, with_pair_mismatch
from vmeter.model.modal import build_model
from vmeter.paper import TABLE1, TABLE1_BAND_HZ

#: The isolated design's casing and mount as the report documents them, in TOML.
ISOLATOR_TOML = ("\n[casing]\nmass_kg = 2.0\ninertia_kg_m2 = [5e-3, 5e-3, 5e-3]\n"
                 "\n[mount]\ncorner_hz = 10.0\ndamping_ratio = 0.1\n")


def _shipped(name: str) -> str:
    return resources.files("vmeter").joinpath(f"designs/{name}").read_text()


def _run_designs(out, *extra):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["experiment", "designs", "--out", str(out), "--no-record", "--json", *extra])
    assert rc == 0
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """The step with 2 s measuring windows, into a temporary folder: (its JSON, the folder)."""
    out = tmp_path_factory.mktemp("designs")
    return _run_designs(out, "--duration", "2"), out


def _by(summary, design, experiment):
    return next(r for r in summary["rows"] if r["design"] == design and r["experiment"] == experiment)


def test_the_step_writes_its_page_figure_and_json(short_run):
    s, out = short_run
    for name in ("designs.md", "designs.json", "designs.png"):
        assert (out / name).stat().st_size > 500, name
    assert json.loads((out / "designs.json").read_text()) == s
    assert [d["design"] for d in s["designs"]] == ["single", "pair", "mismatched", "isolated"]
    assert len(s["rows"]) == 20
    codes = {w["code"] for w in s["warnings"]}
    assert "record_too_short" in codes and "noise_floor" in codes
    assert (out / "designs.md").read_text().count("\n| ") >= 20 + 4


def test_the_eq16_column_is_eq16_of_each_design_built_from_its_toml(short_run):
    """Eq 16 of each design, built here from the shipped TOML (the isolator appended as TOML)
    and the paper's spectra (flat 10-500 Hz at Table 1's RMS for experiments 3-5)."""
    s, _ = short_run
    single = loads_design(_shipped("default.toml"))
    pair = loads_design(_shipped("dual.toml"))
    mismatched = with_pair_mismatch(pair, 0.01)
    isolated = with_pair_mismatch(loads_design(_shipped("dual.toml") + ISOLATOR_TOML), 0.01)
    dists = {d.experiment: d for d in table1_disturbances()}
    rms = {r.experiment: r.disturbance_rms_m_s2 for r in TABLE1}
    for key, design in (("single", single), ("pair", pair), ("mismatched", mismatched),
                        ("isolated", isolated)):
        m = build_model(design)
        for e in range(1, 6):
            if e >= 3:
                f, p = transfer.flat_psd(rms[e], *TABLE1_BAND_HZ, n=20000)
            else:
                f, p = dists[e].psd()
            want = transfer.sigma_dphi(m, f, p)
            got = _by(s, key, e)["eq16_rad"]
            if key == "pair":  # the exact common mode: zero to rounding
                assert got < 1e-12 and want < 1e-12, (key, e, got, want)
            else:
                assert got == pytest.approx(want, rel=2e-3), (key, e)


def test_the_pair_rejects_the_common_mode_and_the_isolator_lowers_the_rest(short_run):
    s, _ = short_run
    for e in (3, 4, 5):
        single = _by(s, "single", e)
        pair = _by(s, "pair", e)
        mism = _by(s, "mismatched", e)
        iso = _by(s, "isolated", e)
        assert pair["eq16_rad"] < 1e-9 * single["eq16_rad"]
        # the time domain: the pair reads its sensor noise, the single tube the disturbance
        assert pair["measured_rad"] < 0.1 * single["measured_rad"]
        assert pair["measured_rad"] == pytest.approx(pair["noise_rad"], rel=0.1)
        assert mism["eq16_rad"] < 0.01 * single["eq16_rad"]
        assert iso["eq16_rad"] < 0.1 * mism["eq16_rad"]


@pytest.mark.slow
def test_the_time_domain_agrees_with_eq16_where_the_disturbance_dominates(tmp_path):
    """One multisine period per run: the single tube's experiments 3 and 4 (well above the
    sensor noise, not clipped) and the mismatched pair's 4 and 5 (below the noise, compared
    without it) hold Eq 16 within their 95 % intervals."""
    s = _run_designs(tmp_path / "d")
    assert "record_too_short" not in {w["code"] for w in s["warnings"]}
    for key, e in (("single", 3), ("single", 4), ("mismatched", 4), ("mismatched", 5)):
        r = _by(s, key, e)
        lo, hi = r["less_noise_ci95_rad"]
        assert lo <= r["eq16_rad"] <= hi, (key, e, r)
        assert r["agree"] is True
    for e in (3, 4):
        r = _by(s, "single", e)
        assert r["measured_rad"] == pytest.approx(r["eq16_rad"], rel=0.1)


@pytest.mark.parametrize("argv,needle", [
    (["--duration", "-5"], "--duration"),
    (["--duration", "1e12"], "292 years"),
    (["--periods", "0"], "--periods"),
])
def test_bad_arguments_are_one_line_and_exit_2(argv, needle, tmp_path, capsys):
    rc = main(["experiment", "designs", *argv, "--out", str(tmp_path / "x"), "--no-record"])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_the_sensor_noise_floor_is_the_same_noise_in_both_runs():
    """A still run with the seed of a disturbed run draws the same noise: with no disturbance
    reaching Δφ (the symmetric pair) the two RMS are equal to a part in 10^3."""
    from vmeter.experiments.table1 import run_one, still_rms

    pair = loads_design(_shipped("dual.toml"))
    m = build_model(pair)
    dist = next(d for d in table1_disturbances() if d.experiment == 3)
    r = run_one(pair, dist, model=m, measure_s=1.0, no_range=False, progress=False)
    n = still_rms(pair, 1.0, model=m, seed=3)
    assert np.isfinite(n) and n > 0
    assert r.measured_rms_rad == pytest.approx(n, rel=1e-3)
