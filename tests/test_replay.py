"""vmeter replay: recorded casing acceleration through a new virtual meter."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import design_2k, record_sweep
from mcap.writer import Writer

from vmeter import offline
from vmeter.app import RunRequest, execute_run
from vmeter.cli import main as cli_main
from vmeter.errors import RecordingError
from vmeter.frequency import transfer
from vmeter.instrument.block import synthetic_blocks
from vmeter.io import Recorder, open_recording, schema
from vmeter.model.design import default_design

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_SWEEP = ROOT / "recordings" / "sweep-35-100hz.mcap"
#: The ``vmeter`` command installed beside the running interpreter.
VMETER = Path(sys.executable).with_name("vmeter")



def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def shaken(tmp_path_factory):
    """A 2 kHz run shaken by a flat 10-500 Hz a_y PSD (the Table 1 kind), recorded."""
    path = tmp_path_factory.mktemp("replay") / "shaken.mcap"
    req = RunRequest(design=design_2k(), duration_s=12.0, psd=transfer.flat_psd(0.03),
                     seed=7, record=path, progress=False)
    result, meter, _ = execute_run(req)
    return path, result


@pytest.fixture(scope="module")
def sweep_rec(tmp_path_factory):
    """A recorded shaker sweep, 80 -> 96 Hz in 30 s on a_y after the drive has settled; the
    sweep law in the configuration the way tools/make_recordings.py writes it."""
    return record_sweep(tmp_path_factory.mktemp("sweep") / "sweep.mcap", seed=3)


def test_replay_through_the_recorded_design_is_bit_identical(shaken, tmp_path):
    """Same design, seed, flow and acceleration: the meter is deterministic, so the replayed
    reading is the recorded one exactly; the new file holds it and says what it replays."""
    path, result = shaken
    out = tmp_path / "again.mcap"
    res = offline.replay(path, record=out)
    assert res.difference["identical"] and res.difference["rms_kg_s"] == 0.0
    assert res.difference["recorded_kernel_target"] == res.difference["kernel_target"]
    assert res.difference["samples"] > 800
    assert res.replay == res.original
    # the run's own summary (computed in memory during the original run) agrees
    assert res.original["dphi_rms_rad"] == pytest.approx(result.summary.dphi_rms_rad, rel=1e-12)
    a, b = open_recording(path), open_recording(out)
    assert np.array_equal(a.stream("reading")["flow_reading_kg_s"],
                          b.stream("reading")["flow_reading_kg_s"])
    assert np.array_equal(a.acceleration()[1], b.acceleration()[1])
    assert b.config["replay"]["source"] == str(path)
    assert b.config["run"]["psd_rms_m_s2"] == pytest.approx(0.03, rel=1e-3)


def test_resample_accel_matches_the_analytic_signal():
    fs1, fs2, f = 2000.0, 10000.0, 37.0
    t1 = np.arange(4000) / fs1
    a = np.zeros((t1.size, 6))
    a[:, 1] = np.sin(2 * np.pi * f * t1)
    b = offline.resample_accel(a, fs1, fs2)
    t2 = np.arange(b.shape[0]) / fs2
    assert b.shape == (20000, 6)
    mid = slice(2000, 18000)  # away from the filter's edge transients
    np.testing.assert_allclose(b[mid, 1], np.sin(2 * np.pi * f * t2[mid]), atol=2e-3)
    assert np.all(b[:, 0] == 0)
    assert offline.resample_accel(a, fs1, fs1) is a
    with pytest.raises(Exception, match="rational"):
        offline.resample_accel(a, 2000.0, 2000.0 * np.pi)


def test_replay_through_another_design_resamples(shaken):
    """Design B = the 10 kHz default meter: the 2 kHz acceleration is resampled; the same floor
    gives the same error to within the noise (the two meters share S and T_Δφ,a0)."""
    path, _ = shaken
    res = offline.replay(path, design=default_design(), design_source="default", record=False)
    assert res.resampled and res.fs_hz == 10000.0 and res.fs_source_hz == 2000.0
    assert res.duration_s == pytest.approx(12.0)
    assert res.replay["dphi_rms_rad"] == pytest.approx(res.original["dphi_rms_rad"], rel=0.1)
    d = res.difference
    assert d["interpolated"] and d["samples"] > 800
    assert d["dphi_rms_rad"] < 0.3 * res.original["dphi_rms_rad"]


def test_replayed_sweep_gives_the_model_transmissibility(sweep_rec, tmp_path):
    """Fig 8 from a replayed sweep against the frequency-domain model (Eq 14 with the
    demodulator's low-pass): within 2 dB over 83-93 Hz."""
    res = offline.replay(sweep_rec, record=tmp_path / "r.mcap")
    sw = res.sweep
    assert sw is not None and sw.meta["frequency_source"] == "config"
    assert sw.freq_hz.min() < 82 and sw.freq_hz.max() > 94
    assert sw.max_abs_error_db((83, 93), "lockin") < 2.0
    assert sw.max_abs_error_db((83, 93), "h1") < 2.0
    # the paper's RMS ratio: fine away from f_drive, biased where |f - f3| < 1/window
    assert sw.max_abs_error_db((83, 93), "rms", exclude_hz=1.0) < 2.0
    # the replay's recording carries the sweep law: offline analysis of it gives the same
    again = offline.analyze(res.written)
    assert again["sweep"]["max_deviation_db_83_93_hz"]["lockin"] < 2.0
    # without the law of the configuration, the chirp is detected from the acceleration
    found = offline.analyze(sweep_rec, recorded_sweep_law=False)["_arrays"]["sweep"]
    assert found.meta["frequency_source"] == "measured"
    assert found.max_abs_error_db((83, 93), "lockin") < 2.0


def test_cli_replay_prints_the_comparison(shaken, tmp_path, capsys):
    path, _ = shaken
    out = tmp_path / "cli.mcap"
    assert cli_main(["replay", str(path), "--record", str(out)]) == 0
    text = capsys.readouterr().out
    assert "bit-identical" in text and str(out) in text and "RMS error" in text
    before = _sha(out)
    assert cli_main(["replay", str(path), "--record", str(out)]) == 2  # exists, no --force
    err = capsys.readouterr().err
    assert "exists" in err and err.count("\n") == 1
    assert _sha(out) == before
    assert cli_main(["replay", str(path), "--record", str(path), "--force"]) == 2
    assert "being replayed" in capsys.readouterr().err
    assert cli_main(["replay", str(path), "--no-record", "--json"]) == 0
    import json

    doc = json.loads(capsys.readouterr().out)
    assert doc["written"] is None and doc["difference"]["identical"] is True


def _only_reading(path):
    spec = schema.STREAMS["reading"]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(spec.schema_name, "protobuf", schema.schema_bytes())
        cid = w.register_channel(spec.topic, "protobuf", sid)
        vals = {"seq": 0, "t0_ns": 0, "dt_ns": 10_000_000, "dphi_rad": np.zeros(5),
                "flow_reading_kg_s": np.zeros(5)}
        w.add_message(cid, log_time=0, data=b"".join(schema.encode(spec, vals)), publish_time=0)
        w.finish()
    return path


def test_replay_bad_input_one_line_exit_2_file_unchanged(tmp_path, shaken, capsys):
    path, _ = shaken
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "garbage.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 50)
    (tmp_path / "text.mcap").write_text("hello\n")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:300])  # header records only, no chunk
    bad_design = tmp_path / "bad.toml"
    bad_design.write_text("[tube]\nouter_diameter_m = -1\n")
    neg_seed = tmp_path / "negseed.mcap"  # a seed numpy cannot take (was its traceback)
    with Recorder(neg_seed, config={}, design_toml=default_design().to_toml(), seed=-5) as r:
        for b in synthetic_blocks(n_blocks=2):
            r.write(b)
    cases = [
        ([str(_only_reading(tmp_path / "noaccel.mcap"))], "no casing acceleration"),
        ([str(tmp_path / "empty.mcap")], "empty"),
        ([str(tmp_path / "garbage.mcap")], ""),
        ([str(tmp_path / "text.mcap")], "not an MCAP file"),
        ([str(tmp_path / "missing.mcap")], "no such file"),
        ([str(cut)], ""),
        ([str(path), "--design", str(bad_design)], "bad.toml"),
        ([str(path), "--design", str(tmp_path / "nope.toml")], "no such design file"),
        ([str(neg_seed)], "negseed.mcap: its seed -5"),
    ]
    for args, match in cases:  # in-process: an uncaught exception would fail the test
        target = Path(args[0])
        before = _sha(target) if target.is_file() else None
        rc = cli_main(["replay", *args, "--no-record"])
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ": warning:" not in ln]
        assert rc == 2, (args, err)
        assert len(lines) == 1 and match in lines[0], (args, err)
        if before is not None:
            assert _sha(target) == before
    # and the installed command, once: one line, exit 2, no traceback
    proc = subprocess.run([str(VMETER), "replay", cases[0][0][0]],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "no casing acceleration" in proc.stderr


def test_replay_api_no_acceleration(tmp_path):
    with pytest.raises(RecordingError, match="nothing to replay"):
        offline.replay(_only_reading(tmp_path / "r.mcap"), record=False)


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED_SWEEP.exists(), reason="shipped sweep not generated")
def test_shipped_sweep_replay_reproduces_fig8():
    """Done-when of the issue: the shipped sweep replayed gives the model transmissibility
    within 2 dB over 83-93 Hz, and the 42 Hz Coriolis peak stands out of the noise floor."""
    before = _sha(SHIPPED_SWEEP)
    res = offline.replay(SHIPPED_SWEEP, record=False)
    sw = res.sweep
    d = res.difference
    if d["recorded_kernel_target"] == d["kernel_target"]:
        assert d["identical"]  # the same numba on the same kind of CPU: the same bits
    else:  # another CPU kind (vector width) or numba: the closed loop drifts in the last bits
        assert not d["interpolated"] and d["dphi_relative"] < 1e-2, d
    assert sw.max_abs_error_db((83, 93), "lockin") < 2.0
    assert sw.max_abs_error_db((83, 93), "rms", exclude_hz=1.0) < 2.0
    f, t = sw.freq_hz, sw.magnitude
    peak = np.max(t[(f > 41.5) & (f < 42.6)])
    floor = np.nanmedian(t[((f > 37) & (f < 40)) | ((f > 45) & (f < 50))])  # NaN: ν at the output Nyquist
    assert peak > 4 * floor  # > 12 dB
    model_peak = np.max(sw.model[(f > 41.5) & (f < 42.6)])
    assert 0.3 < peak / model_peak < 3  # within 10 dB of the model's peak (smeared by the sweep)
    assert _sha(SHIPPED_SWEEP) == before
