"""vmeter analyze: offline analysis of recordings against independent references."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from dsp.generators import BandlimitedWhiteNoise, ExpSweep
from vmeter import offline
from vmeter.app import RunRequest, execute_run
from vmeter.cli import main as cli_main
from vmeter.floor import classify_psd
from vmeter.frequency import transfer
from vmeter.io import RecoveredRecordingWarning
from vmeter.model.design import default_design

ROOT = Path(__file__).resolve().parents[1]
RMS = 0.03


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def table1_like(tmp_path_factory):
    """A Table-1 experiment: flat 10-500 Hz a_y PSD of 0.03 m/s² RMS, 20 s, 2 kHz meter."""
    d = default_design()
    d = dataclasses.replace(d, electronics=dataclasses.replace(d.electronics, fs_hz=2000.0),
                            model=dataclasses.replace(d.model, n_modes=11))
    path = tmp_path_factory.mktemp("analyze") / "exp.mcap"
    req = RunRequest(design=d, duration_s=20.0, psd=transfer.flat_psd(RMS), seed=11,
                     record=path, progress=False)
    result, meter, _ = execute_run(req)
    return path, result, meter


@pytest.fixture(scope="module")
def analysed(table1_like):
    return offline.analyze(table1_like[0])


def test_channels_and_rates(analysed):
    ch = analysed["channels"]
    assert ch["/meter/sensors"]["rate_hz"] == pytest.approx(2000.0)
    assert ch["/casing/accel"]["samples"] == 40000
    assert ch["/meter/reading"]["rate_hz"] == pytest.approx(100.0)
    assert ch["/meter/reading"]["samples"] == 2000
    assert analysed["complete"] and analysed["sweep"] is None


def test_psd_and_vc_class_against_the_input_spectrum(analysed):
    """The recorded a_y PSD integrates to the RMS that was asked for; its VC class is the one
    of the input spectrum itself (classify_psd on the flat PSD)."""
    acc = analysed["accel"]
    assert acc["axes_excited"] == ["ay"] and acc["dominant_axis"] == "ay"
    assert acc["psd_rms_m_s2"] == pytest.approx(RMS, rel=0.05)
    assert acc["rms"]["ay"] == pytest.approx(RMS, rel=0.05)
    f, p = transfer.flat_psd(RMS)
    assert acc["vc_class"] == classify_psd(np.concatenate([[1.0, 9.99], f]),
                                           np.concatenate([[0.0, 0.0], p]))[0]


def test_measured_error_beside_eq16(analysed, table1_like):
    """Table 1 in miniature: the Δφ error the meter recorded vs Eq 16 from the recorded PSD,
    and Eq 16 from the recorded PSD vs Eq 16 from the spectrum that drove the run."""
    _, result, meter = table1_like
    er, est = analysed["error"], analysed["estimate"]
    # the offline numbers are the run's own (computed in memory while it ran)
    assert er["dphi_rms_rad"] == pytest.approx(result.summary.dphi_rms_rad, rel=1e-9)
    assert er["rms_error_kg_s"] == pytest.approx(result.summary.reading_rms_error_kg_s,
                                                 rel=1e-9)
    f, p = transfer.flat_psd(RMS)
    truth = transfer.sigma_dphi(meter.model, f, p, "ay")
    assert est["sigma_dphi_rad"] == pytest.approx(truth, rel=0.1)
    assert est["measured_over_estimate"] == pytest.approx(1.0, abs=0.15)
    assert est["sigma_flow_kg_s"] == pytest.approx(
        est["sigma_dphi_rad"] / analysed["sensitivity_rad_s_kg"])
    # Parseval: the measured cumulative RMS ends at the (detrended) RMS
    cum = er["cumulative_rms_rad_at_hz"]
    assert cum["10"] == pytest.approx(er["dphi_rms_rad"], rel=0.1)
    assert cum["0.5"] < cum["2"] < cum["10"]


def test_sweep_config_variants():
    law = offline.sweep_from_config({"run": {"excitation": {
        "kind": "sweep", "f1_hz": 10, "f2_hz": 200, "duration_s": 600, "start_s": 5}}})
    assert (law.f1_hz, law.f2_hz, law.duration_s, law.start_s, law.axis) == (
        10.0, 200.0, 600.0, 5.0, "ay")
    # Eq 15 at t = T/2 is the geometric mean; outside the sweep: NaN
    assert law.frequency_hz(5 + 300) == pytest.approx(math.sqrt(10 * 200))
    assert np.isnan(law.frequency_hz(1.0)) and np.isnan(law.frequency_hz(606.0))
    alt = offline.sweep_from_config({"sweep": {"f1_hz": 80, "f2_hz": 96, "T_s": 30,
                                               "amplitude": 0.1, "axis": "ax"}})
    assert (alt.f2_hz, alt.duration_s, alt.amplitude_m_s2, alt.axis) == (96.0, 30.0, 0.1, "ax")
    assert offline.sweep_from_config({"run": {"excitation": {"kind": "psd"}}}) is None
    assert offline.sweep_from_config({"sweep": {"f1_hz": 0, "f2_hz": 5, "T_s": 1}}) is None
    assert offline.sweep_from_config({}) is None


def test_detect_sweep_only_finds_chirps():
    fs = 2000.0
    sw = ExpSweep(30.0, 120.0, 40.0, 0.05, fs)
    x = sw.generate(int(40 * fs))
    t, f = offline.detect_sweep(x, fs)
    np.testing.assert_allclose(f, sw.instantaneous_frequency(t), rtol=0.01, atol=0.15)
    assert f.size > 30
    noise = BandlimitedWhiteNoise(10.0, 500.0, 0.05, fs, seed=1).generate(int(40 * fs))
    assert offline.detect_sweep(noise, fs) is None
    tone = np.sin(2 * np.pi * 88.0 * np.arange(int(40 * fs)) / fs)
    assert offline.detect_sweep(tone, fs) is None
    assert offline.detect_sweep(np.zeros(int(40 * fs)), fs) is None


def test_cli_text_json_figures(table1_like, tmp_path, capsys):
    path = table1_like[0]
    before = _sha(path)
    assert cli_main(["analyze", str(path)]) == 0
    text = capsys.readouterr().out
    assert "Eq 16" in text and "/casing/accel" in text and "class" in text
    assert cli_main(["analyze", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) >= {"channels", "accel", "error", "estimate", "sweep", "complete"}
    out = tmp_path / "figs"
    assert cli_main(["analyze", str(path), "--out", str(out)]) == 0
    capsys.readouterr()
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == ["exp-error.png", "exp-psd.png"]
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    saved = json.loads((out / "exp-analysis.json").read_text())
    assert saved["estimate"]["sigma_dphi_rad"] == doc["estimate"]["sigma_dphi_rad"]
    stamp = _sha(out / "exp-psd.png")
    assert cli_main(["analyze", str(path), "--out", str(out)]) == 2  # no --force
    assert "exists" in capsys.readouterr().err
    assert _sha(out / "exp-psd.png") == stamp
    # two recordings: one Table-1 summary
    assert cli_main(["analyze", str(path), str(path)]) == 0
    assert "Table 1" in capsys.readouterr().out
    assert _sha(path) == before


def test_truncated_recording_is_analysed_with_a_warning(table1_like, tmp_path, capsys):
    src = table1_like[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src[: len(src) // 2])
    before = _sha(cut)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = offline.analyze(cut)
    assert any(issubclass(w.category, RecoveredRecordingWarning) for w in caught)
    assert not r["complete"] and 5.0 < r["duration_s"] < 15.0
    assert r["error"]["samples"] > 100
    assert cli_main(["analyze", str(cut)]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning" in err and "recovered" in err
    assert _sha(cut) == before


def test_bad_input_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "junk.mcap").write_bytes(bytes(range(256)) * 8)
    for name, match in (("empty.mcap", "empty"), ("junk.mcap", "not an MCAP file"),
                        ("missing.mcap", "no such file")):
        p = tmp_path / name
        before = _sha(p) if p.exists() else None
        assert cli_main(["analyze", str(p)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and match in err, err
        if before:
            assert _sha(p) == before
    assert cli_main(["analyze", str(tmp_path / "empty.mcap"), "--window", "0"]) == 2
    assert "--window" in capsys.readouterr().err
    # a window that does not fit the recording (it once asked numpy for 14.6 TiB), or inf
    shipped = ROOT / "recordings" / "table1-exp1.mcap"
    for window, match in (("1e9", "longer than the recording"), ("inf", "--window")):
        assert cli_main(["analyze", str(shipped), "--window", window]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and match in err and "Traceback" not in err, err


@pytest.mark.parametrize("i", [1, 2, 3, 4, 5])
def test_shipped_table1_reproduces_the_table(i):
    """Done-when of the issue: on each shipped Table 1 recording, at the paper's disturbance
    RMS, the measured Δφ RMS agrees with Eq 16 from the recorded PSD as in the paper:
    experiments 2-5 within 15 %; experiment 1 sits on the meter's noise floor (the paper:
    measured 0.041 mrad, Eq 16 0.022 mrad), so there the measurement exceeds the estimate."""
    path = ROOT / "recordings" / f"table1-exp{i}.mcap"
    if not path.exists():
        pytest.skip("shipped recordings not generated")
    before = _sha(path)
    r = offline.analyze(path)
    paper_rms = (0.0072, 0.0113, 0.0377, 0.1492, 0.2977)[i - 1]
    assert r["accel"]["psd_rms_m_s2"] == pytest.approx(paper_rms, rel=0.05)
    ratio = r["estimate"]["measured_over_estimate"]
    if i == 1:
        assert 1.3 < ratio < 3.0
    else:
        assert ratio == pytest.approx(1.0, abs=0.15)
    assert _sha(path) == before
