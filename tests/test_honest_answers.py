"""Answers within their validity, with 95 % intervals, one answer per question.

The references are independent of the code under test: the Eq 16 value of the PSD that
generated a log (coverage of the interval), the band a log's sample rate can hold (Nyquist),
the mean and RMS that numpy computes from the samples themselves, and the other command's
answer for the same file (site vs analyze vs study).
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from dsp.generators import PsdNoise
from vmeter.assessment.floor_log import FloorLogBuilder, assess_design, segment_samples
from vmeter.cli import main as cli_main
from vmeter.frequency import transfer
from vmeter.io.importer import import_file
from vmeter.model import build_model, default_design

#: A smooth floor PSD (m/s²)²/Hz over 1–499 Hz: its Eq 16 value is the truth.
F0 = np.linspace(1.0, 499.0, 500)
P0 = 1e-6 / (1.0 + (F0 / 60.0) ** 2) + 2e-8


@pytest.fixture(scope="module")
def model():
    return build_model(default_design())


def _log(seed, T_s, fs_hz, model):
    x = PsdNoise(F0, P0, fs_hz, seed=seed).generate(int(T_s * fs_hz))
    b = FloorLogBuilder(fs_hz, segment_samples(fs_hz, [model]), ["ay"])
    b.update(x[:, None])
    return b.finish()["ay"]


def test_interval_covers_the_true_eq16_value_and_shrinks_as_one_over_sqrt_t(model):
    truth = transfer.sigma_dphi(model, F0, P0, "ay")
    widths = {}
    for T in (30.0, 120.0):
        hits, w = 0, []
        for seed in range(40):
            r = assess_design(_log(seed, T, 1000.0, model), model)
            lo, hi = r["sigma_dphi_ci95_rad"]
            assert lo < r["sigma_dphi_rad"] < hi
            hits += lo <= truth <= hi
            w.append((hi - lo) / truth)
        assert 0.88 <= hits / 40 <= 0.99, (T, hits)
        widths[T] = float(np.mean(w))
    # four times the record: half the width (1/√T), within 10 %
    assert widths[30.0] / widths[120.0] == pytest.approx(2.0, rel=0.1)


def test_welch_weights_reproduce_eq16(model):
    f = np.linspace(0.0, 500.0, 2001)
    p = np.random.default_rng(3).random(f.size) * 1e-6
    w = transfer.eq16_bin_weights(model, f, "ay")
    assert float(w @ p) == pytest.approx(transfer.sigma_dphi(model, f, p, "ay") ** 2, rel=1e-12)


def _write_csv(path, fs_hz, columns: dict, T_s):
    n = int(T_s * fs_hz)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", *columns])
        cols = [c(n) if callable(c) else c for c in columns.values()]
        for i in range(n):
            w.writerow([f"{i / fs_hz:.6f}", *(f"{c[i]:.9g}" for c in cols)])
    return path


def _import(tmp_path, name, fs_hz, columns, T_s):
    src = _write_csv(tmp_path / f"{name}.csv", fs_hz, columns, T_s)
    out = tmp_path / f"{name}.mcap"
    import_file(src, out, say=lambda *_: None)
    return out


def _site_json(capsys, *argv):
    capsys.readouterr()
    rc = cli_main(["site", *argv, "--json"])
    return rc, json.loads(capsys.readouterr().out)


def test_a_100_hz_phone_log_cannot_tell_the_error_and_says_which_band_it_lacks(tmp_path, capsys):
    rng = np.random.default_rng(1)
    rec = _import(tmp_path, "phone", 100.0, {"ax": rng.normal(0, 0.1, 6000),
                                              "ay": rng.normal(0, 0.1, 6000),
                                              "az": 9.81 + rng.normal(0, 0.1, 6000)}, 60.0)
    rc, doc = _site_json(capsys, str(rec))
    d = doc["designs"][0]
    assert rc == 0 and d["sigma_dphi_rad"] is None and d["flow_error_g_h"] is None
    assert d["flow_error_g_h_ci95"] is None
    codes = [w["code"] for w in d["warnings"]]
    assert "bandwidth" in codes
    msg = d["warnings"][codes.index("bandwidth")]["message"]
    assert "50 Hz" in msg and "lacks" in msg  # Nyquist of 100 Hz; the band above it
    # text: no number where it cannot tell; --strict: exit 3
    assert cli_main(["site", str(rec)]) == 0
    text = capsys.readouterr().out
    assert "cannot be told from this log" in text and "g/h RMS" not in text
    assert cli_main(["site", str(rec), "--strict"]) == 3


def test_an_axis_the_log_lacks_is_one_line_listing_the_ones_it_has(tmp_path, capsys):
    rng = np.random.default_rng(2)
    rec = _import(tmp_path, "only-az", 1000.0, {"az": rng.normal(0, 0.01, 20000)}, 20.0)
    capsys.readouterr()
    assert cli_main(["site", str(rec), "--axis", "ay"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no ay acceleration" in err[0] and "it has az" in err[0]
    rc, doc = _site_json(capsys, str(rec), "--axis", "az")
    assert rc == 0 and doc["axis"] == "az"
    assert doc["rms_m_s2"] > 0 and doc["designs"][0]["sigma_dphi_rad"] > 0


def test_rms_dominant_axis_and_class_use_the_signal_without_its_mean(tmp_path, capsys):
    rng = np.random.default_rng(4)
    n = 20000
    ax = rng.normal(0, 0.02, n)
    ay = rng.normal(0, 0.05, n)
    az = 9.80665 + rng.normal(0, 0.01, n)  # a raw accelerometer: 1 g on z
    rec = _import(tmp_path, "raw", 1000.0, {"ax": ax, "ay": ay, "az": az}, 20.0)
    capsys.readouterr()
    assert cli_main(["analyze", str(rec), "--json"]) == 0
    acc = json.loads(capsys.readouterr().out)["accel"]
    assert acc["dominant_axis"] == "ay"
    for name, x in (("ax", ax), ("ay", ay), ("az", az)):
        xs = np.asarray([float(f"{v:.9g}") for v in x])
        assert acc["rms"][name] == pytest.approx(np.std(xs), rel=1e-6)
        assert acc["mean"][name] == pytest.approx(np.mean(xs), rel=1e-6, abs=1e-9)
    rc, doc = _site_json(capsys, str(rec), "--axis", "az")
    assert doc["rms_m_s2"] == pytest.approx(np.std(az), rel=1e-5)
    assert doc["mean_m_s2"] == pytest.approx(9.80665, abs=1e-3)


def test_site_analyze_and_study_give_one_answer_for_one_recording(tmp_path, capsys, model):
    x = PsdNoise(F0, P0, 1000.0, seed=9).generate(30000)
    rec = _import(tmp_path, "floor", 1000.0, {"ay": x}, 30.0)
    rc, site = _site_json(capsys, str(rec))
    from vmeter import offline
    from vmeter.studies.evaluate import evaluate_design
    from vmeter.studies.floor_spectra import load_spectrum

    ana = offline.analyze(rec, design=default_design())
    s, a = site["designs"][0], ana["estimate"]
    assert a["per_axis_rad"]["ay"] == pytest.approx(s["sigma_dphi_rad"], rel=1e-9)
    assert a["per_axis_ci95_rad"]["ay"] == pytest.approx(s["sigma_dphi_ci95_rad"], rel=1e-9)
    assert ana["accel"]["rms"]["ay"] == pytest.approx(site["rms_m_s2"], rel=1e-9)
    assert ana["accel"]["rms_ci95"]["ay"] == pytest.approx(site["rms_ci95_m_s2"], rel=1e-9)
    assert ana["accel"]["vc_class"] == site["vc_class"]
    sp = load_spectrum(str(rec), "ay", (model,))
    row = evaluate_design(default_design(), [(sp.name, sp.f_hz, sp.psd, sp.log)], "ay")
    assert row[f"sigma_dphi_rad:{sp.name}"] == pytest.approx(s["sigma_dphi_rad"], rel=1e-9)
    assert [row[f"sigma_dphi_ci95_lo_rad:{sp.name}"], row[f"sigma_dphi_ci95_hi_rad:{sp.name}"]] \
        == pytest.approx(s["sigma_dphi_ci95_rad"], rel=1e-9)
    # and the truth (the generating PSD's Eq 16) lies inside the interval
    lo, hi = s["sigma_dphi_ci95_rad"]
    assert lo <= transfer.sigma_dphi(model, F0, P0, "ay") <= hi


def test_a_40_ms_log_is_too_short_to_tell(tmp_path, capsys):
    rng = np.random.default_rng(5)
    rec = _import(tmp_path, "short", 10000.0, {"ay": rng.normal(0, 0.1, 400)}, 0.04)
    rc, doc = _site_json(capsys, str(rec))
    d = doc["designs"][0]
    assert d["sigma_dphi_rad"] is None and d["full_scale_fraction"] is None
    codes = {w["code"] for w in d["warnings"]}
    assert "record_too_short" in codes
    assert cli_main(["site", str(rec), "--strict"]) == 3


def test_a_record_shorter_than_the_narrowest_mode_needs_says_what_length_would_do(
        tmp_path, capsys, model):
    rng = np.random.default_rng(6)
    # 1.5 s at 1 kHz: past the low-pass's 1 s, short of the 0.42 Hz mode's 2.4 s
    rec = _import(tmp_path, "brief", 1000.0, {"ax": rng.normal(0, 0.1, 1500)}, 1.5)
    rc, doc = _site_json(capsys, str(rec), "--axis", "ax")
    d = doc["designs"][0]
    assert d["sigma_dphi_rad"] is None
    w = [x for x in d["warnings"] if x["code"] == "resolution"]
    need = 1.0 / (2 * 0.005 * float(model.frequencies_hz[0]))
    assert w and f"{need:.3g} s" in w[0]["message"]


def test_measured_and_modelled_agree_within_their_intervals_on_a_simulated_run(tmp_path):
    from vmeter import offline
    from vmeter.app import RunRequest, execute_run

    d = default_design()
    import dataclasses

    d = dataclasses.replace(d, electronics=dataclasses.replace(d.electronics, fs_hz=2000.0),
                            model=dataclasses.replace(d.model, n_modes=11))
    path = tmp_path / "run.mcap"
    execute_run(RunRequest(design=d, duration_s=30.0, psd=transfer.flat_psd(0.149), seed=3,
                           record=path, progress=False))
    est = offline.analyze(path)["estimate"]
    lo, hi = est["measured_over_estimate_ci95"]
    assert lo < est["measured_over_estimate"] < hi and est["agree"] is True
    assert math.isfinite(est["dof"]) and est["dof"] > 100


def test_accelerometer_noise_mapped_as_sensors_is_no_drive_and_gives_no_flow(tmp_path, capsys):
    rng = np.random.default_rng(7)
    n = 40000
    rec = _import(tmp_path, "noise-as-sensors", 10000.0,
                  {"s1": rng.normal(0, 1e-6, n), "s2": rng.normal(0, 1e-6, n),
                   "ay": rng.normal(0, 0.01, n)}, 4.0)
    capsys.readouterr()
    assert cli_main(["analyze", str(rec), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["error"] is None and doc["drive_frequency_hz"] is None
    w = [x for x in doc["warnings"] if x["code"] == "implausible_drive"]
    assert w and "dB above the median" in w[0]["message"]
    assert doc["drive_check"]["ok"] is False and doc["drive_check"]["snr_db"] < 30
    assert cli_main(["analyze", str(rec), "--strict"]) == 3
    assert "no flow figure" in capsys.readouterr().out


def test_estimate_of_a_psd_that_misses_the_error_band_gives_no_number(tmp_path, capsys):
    psd = tmp_path / "low.csv"
    psd.write_text("frequency_hz,psd\n10,1e-4\n60,1e-4\n")
    capsys.readouterr()
    assert cli_main(["estimate", "--psd", str(psd), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["sigma_dphi_rad"] is None and doc["sigma_flow_kg_s"] is None
    assert [w["code"] for w in doc["warnings"]] == ["bandwidth"]
    assert cli_main(["estimate", "--psd", str(psd), "--strict"]) == 3
    # a PSD over the whole band: the number, as Eq 16 of it
    psd.write_text("frequency_hz,psd\n10,1e-4\n500,1e-4\n")
    capsys.readouterr()
    assert cli_main(["estimate", "--psd", str(psd), "--json", "--strict"]) == 0
    doc = json.loads(capsys.readouterr().out)
    m = build_model(default_design())
    assert doc["sigma_dphi_rad"] == pytest.approx(
        transfer.sigma_dphi(m, [10.0, 500.0], [1e-4, 1e-4], "ay"), rel=1e-9)


def test_replay_of_a_log_whose_nyquist_lies_below_the_error_band_cannot_tell(tmp_path, capsys):
    rng = np.random.default_rng(8)
    rec = _import(tmp_path, "phone2", 100.0, {"ay": rng.normal(0, 0.05, 500)}, 5.0)
    capsys.readouterr()
    assert cli_main(["replay", str(rec), "--no-record", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["replay"]["rms_error_kg_s"] is None
    w = [x for x in doc["warnings"] if x["code"] == "bandwidth"]
    assert w and "Nyquist frequency 50 Hz" in w[0]["message"]
    assert cli_main(["replay", str(rec), "--no-record", "--strict"]) == 3
    assert "cannot be told" in capsys.readouterr().out


def test_optimize_on_a_floor_that_cannot_tell_the_base_design_is_one_line(tmp_path, capsys):
    rng = np.random.default_rng(10)
    rec = _import(tmp_path, "phone3", 100.0, {"ay": rng.normal(0, 0.05, 3000)}, 30.0)
    capsys.readouterr()
    rc = cli_main(["optimize", "--spectrum", str(rec), "--out", str(tmp_path / "best.toml"),
                   "--maxiter", "1", "--popsize", "2", "--check-duration", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot tell the flow error" in err[0]
    assert "50 Hz" in err[0] and not (tmp_path / "best.toml").exists()


def test_a_40_ms_tdms_file_gets_no_flow_error(tmp_path, capsys):
    from nptdms import ChannelObject, TdmsWriter

    rng = np.random.default_rng(11)
    src = tmp_path / "short.tdms"
    with TdmsWriter(str(src)) as w:  # 40 ms at 10 kHz, as a LabVIEW logger writes it
        w.write_segment([ChannelObject("accel", "ay", rng.normal(0, 0.1, 400),
                                       properties={"wf_increment": 1e-4, "unit_string": "m/s^2"})])
    out = tmp_path / "short.mcap"
    import_file(src, out, mapping={"ay": "accel/ay"}, say=lambda *_: None)
    rc, doc = _site_json(capsys, str(out))
    d = doc["designs"][0]
    assert rc == 0 and d["sigma_dphi_rad"] is None and d["full_scale_fraction"] is None
    assert "record_too_short" in {w["code"] for w in d["warnings"]}


def test_a_clipped_log_and_a_resampled_log_say_so(tmp_path, capsys):
    rng = np.random.default_rng(12)
    x = np.clip(rng.normal(0, 1.0, 20000), -1.5, 1.5)  # a logger at its ±1.5 m/s² range
    rec = _import(tmp_path, "clipped", 1000.0, {"ay": x}, 20.0)
    rc, doc = _site_json(capsys, str(rec))
    codes = [w["code"] for w in doc["warnings"] + doc["designs"][0]["warnings"]]
    assert "clipped_input" in codes
    # times that stray from a uniform grid: the importer resamples, the answer says so
    n = 20000
    t = np.arange(n) / 1000.0 + rng.uniform(0, 4e-4, n)
    src = tmp_path / "jitter.csv"
    with open(src, "w") as fh:
        fh.write("t,ay\n")
        for ti, v in zip(t, rng.normal(0, 0.05, n)):
            fh.write(f"{ti:.7f},{v:.6g}\n")
    out = tmp_path / "jitter.mcap"
    import_file(src, out, say=lambda *_: None)
    rc, doc = _site_json(capsys, str(out))
    assert "time_irregular" in [w["code"] for w in doc["designs"][0]["warnings"]]
    assert doc["designs"][0]["sigma_dphi_rad"] is not None  # a caveat, not a refusal


def test_analyze_of_a_run_whose_drive_never_locked_gives_no_reading(tmp_path, capsys):
    rec = tmp_path / "unlocked.mcap"
    assert cli_main(["run", "--fluid", "water", "--flow", "1", "--duration", "5",
                     "--record", str(rec)]) == 0
    capsys.readouterr()
    assert cli_main(["analyze", str(rec), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["error"] is None and doc["locked_fraction"] == 0.0
    w = [x for x in doc["warnings"] if x["code"] == "drive_not_locked"]
    assert w and "no valid reading" in w[0]["message"]
    assert cli_main(["analyze", str(rec), "--strict"]) == 3


def test_the_vc_class_uses_only_the_bands_the_record_resolves(tmp_path, capsys):
    rng = np.random.default_rng(13)
    rec = _import(tmp_path, "short-vc", 10000.0, {"ay": rng.normal(0, 0.1, 400)}, 0.04)
    rc, doc = _site_json(capsys, str(rec))
    assert doc["vc_class"] is None  # 25 Hz bins: no one-third-octave band of 1–80 Hz
    assert "record_too_short" in [w["code"] for w in doc["warnings"]]
