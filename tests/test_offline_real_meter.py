"""Offline analysis of a real meter's log: only s1, s2 and the casing acceleration (no reading,
no demodulated stream, no drive, no run configuration), as an imported lab log holds.

The logs are real virtual-meter runs written to MCAP and then stripped with the mcap library
(tests/_strip.py); the references are the meter's own demodulated Δφ and drive frequency
(computed while it ran) and the native analysis of the unstripped recording.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal as ss
from _strip import strip_recording
from conftest import design_2k, record_sweep

from vmeter import offline
from vmeter.app import RunRequest, execute_run
from vmeter.cli import main as cli_main
from vmeter.frequency import transfer
from vmeter.instrument.meter import settle_time_s
from vmeter.io import open_recording
from vmeter.model.design import default_design

LOG_TOPICS = ["/meter/sensors", "/casing/accel"]



@pytest.fixture(scope="module")
def shaken(tmp_path_factory):
    """A 2 kHz run shaken by a flat 10-500 Hz a_y PSD, recorded; and its stripped logs."""
    tmp = tmp_path_factory.mktemp("realmeter")
    path = tmp / "native.mcap"
    req = RunRequest(design=design_2k(), duration_s=20.0, psd=transfer.flat_psd(0.03),
                     seed=21, record=path, progress=False)
    result, meter, _ = execute_run(req)
    log = strip_recording(path, tmp / "lab-log.mcap", LOG_TOPICS)
    floor = strip_recording(path, tmp / "floor-log.mcap", ["/casing/accel"])
    return {"native": path, "log": log, "floor": floor, "result": result, "meter": meter}


def test_real_meter_log_gives_the_meters_own_dphi_and_drive_frequency(shaken):
    native = offline.analyze(shaken["native"])
    log = offline.analyze(shaken["log"])
    res = shaken["result"]
    assert log["demodulation"]["source"].startswith("demodulated offline")
    assert native["demodulation"]["source"].startswith("recorded")
    # the same keys as for a simulated recording, plus the drive frequency and mean Δφ
    assert set(log) == set(native) and set(log["error"]) == set(native["error"])
    assert "dphi_mean_rad" in log["error"] and log["drive_frequency_hz"] is not None
    # Δφ RMS within 1 % of the meter's own demodulated Δφ (its in-memory run summary)
    assert log["error"]["dphi_rms_rad"] == pytest.approx(res.summary.dphi_rms_rad, rel=0.01)
    assert log["error"]["dphi_rms_rad"] == pytest.approx(native["error"]["dphi_rms_rad"],
                                                         rel=0.01)
    assert log["error"]["dphi_mean_rad"] == pytest.approx(native["error"]["dphi_mean_rad"],
                                                          abs=0.01 * res.summary.dphi_rms_rad)
    # the drive frequency within 0.01 Hz of the drive loop's own (its NCO, after settling)
    settle = settle_time_s(shaken["meter"].design)
    f_nco = float(np.median(res.drive_freq_hz[res.t_s >= settle]))
    assert abs(log["drive_frequency_hz"] - f_nco) < 0.01
    assert abs(native["drive_frequency_hz"] - f_nco) < 1e-9
    # the floor part is the same data, so the same numbers
    assert log["accel"] == native["accel"]
    assert log["estimate"]["sigma_dphi_rad"] == native["estimate"]["sigma_dphi_rad"]
    assert log["estimate"]["measured_over_estimate"] == pytest.approx(
        native["estimate"]["measured_over_estimate"], rel=0.01)
    rows, _ = offline.table_rows([native, log])
    assert rows[1][1:4] == rows[0][1:4]


def test_sensitivity_and_design_options(shaken, tmp_path, capsys):
    log = shaken["log"]
    assert cli_main(["analyze", str(log), "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    S = a["sensitivity_rad_s_kg"]
    assert cli_main(["analyze", str(log), "--json", "--sensitivity", str(2 * S)]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["sensitivity_rad_s_kg"] == 2 * S
    assert b["error"]["rms_error_kg_s"] == pytest.approx(a["error"]["rms_error_kg_s"] / 2,
                                                         rel=1e-12)
    assert b["error"]["dphi_rms_rad"] == a["error"]["dphi_rms_rad"]
    toml = tmp_path / "d.toml"
    toml.write_text(design_2k().to_toml())
    assert cli_main(["analyze", str(log), "--design", str(toml)]) == 0
    text = capsys.readouterr().out
    assert "drive frequency" in text and "demodulated here from s1, s2" in text
    for bad in ("0", "nan"):
        assert cli_main(["analyze", str(log), "--sensitivity", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--sensitivity" in err


def test_floor_log_gives_the_floor_part_only(shaken):
    r = offline.analyze(shaken["floor"])
    native = offline.analyze(shaken["native"])
    assert r["error"] is None and r["sweep"] is None and r["drive_frequency_hz"] is None
    assert r["accel"] == native["accel"] and r["estimate"]["sigma_dphi_rad"] == pytest.approx(
        native["estimate"]["sigma_dphi_rad"], rel=1e-12)
    assert any("floor only" in n for n in r["notes"])


def test_replay_of_a_floor_log_through_design_b(shaken, tmp_path, capsys):
    """How would design B (the 10 kHz default meter) do on this real floor: the log holds only
    the casing acceleration (and its design); the replay resamples and runs."""
    res = offline.replay(shaken["floor"], design=default_design(), design_source="B",
                         record=tmp_path / "b.mcap")
    assert res.original == {} and res.resampled and res.fs_hz == 10000.0
    assert res.duration_s == pytest.approx(20.0)
    # the acceleration went in streamed and resampled: what scipy's resample_poly gives at once
    a_src = open_recording(shaken["floor"]).acceleration()[1]
    a_new = open_recording(tmp_path / "b.mcap").acceleration()[1]
    np.testing.assert_allclose(a_new, ss.resample_poly(a_src, 5, 1, axis=0), rtol=0,
                               atol=1e-12 * np.max(np.abs(a_src)))
    assert res.replay["dphi_rms_rad"] == pytest.approx(
        shaken["result"].summary.dphi_rms_rad, rel=0.1)
    # through its own (recorded) design, streamed: the meter's reading again, bit for bit
    same = offline.replay(shaken["floor"], record=False)
    assert not same.resampled
    assert same.replay["dphi_rms_rad"] == pytest.approx(
        shaken["result"].summary.dphi_rms_rad, rel=1e-12)
    assert cli_main(["replay", str(shaken["floor"]), "--no-record"]) == 0
    assert "the recording has no reading" in capsys.readouterr().out


@pytest.fixture(scope="module")
def sweep_logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("realsweep")
    path = record_sweep(tmp / "sweep.mcap", seed=4)
    return path, strip_recording(path, tmp / "sweep-log.mcap", LOG_TOPICS)


def test_real_meter_sweep_gives_the_native_fig8(sweep_logs):
    """The stripped sweep log has no sweep law (no configuration): the chirp is detected from
    the acceleration, the s1/s2 demodulated here; its Fig 8 is the native analysis's within
    0.5 dB over 83-93 Hz."""
    native_path, log_path = sweep_logs
    native = offline.analyze(native_path)["_arrays"]["sweep"]
    r = offline.analyze(log_path)
    log = r["_arrays"]["sweep"]
    assert native.meta["frequency_source"] == "config"
    assert log.meta["frequency_source"] == "measured"
    assert abs(log.f_centre_hz - native.f_centre_hz) < 0.01
    sel = (log.freq_hz >= 83) & (log.freq_hz <= 93) & np.isfinite(log.magnitude)
    ok = np.isfinite(native.magnitude)
    ref = np.interp(log.freq_hz[sel], native.freq_hz[ok], native.magnitude[ok])
    diff_db = 20 * np.log10(log.magnitude[sel] / ref)
    assert sel.sum() > 100 and np.max(np.abs(diff_db)) < 0.5, np.max(np.abs(diff_db))
    # and both against the model (an independent reference): within 2 dB
    assert r["sweep"]["max_deviation_db_83_93_hz"]["lockin"] < 2.0


def test_many_recordings_on_a_local_dask_cluster(shaken, capsys):
    """`vmeter analyze A B` runs on a real local Dask cluster and gives what each gives alone."""
    paths = [str(shaken["native"]), str(shaken["log"])]
    assert cli_main(["analyze", *paths, "--json", "--workers", "2"]) == 0
    docs = json.loads(capsys.readouterr().out)
    assert [d["path"] for d in docs] == paths
    for p, d in zip(paths, docs):
        alone = offline.to_json(offline.analyze(p))
        assert d["error"] == alone["error"] and d["accel"] == alone["accel"]
    assert cli_main(["analyze", *paths, "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert cli_main(["analyze", paths[0], "/nonexistent.mcap"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_a_meter_driven_below_the_design_amplitude(shaken, tmp_path):
    """The same log with s1, s2 scaled by 0.3 (a meter driven at 21 µm where the design says
    70 µm): Δφ is a ratio and does not change; the start-up floor must not take over."""
    import mcap.reader
    from mcap.writer import Writer

    from vmeter.io import schema

    src = shaken["log"]
    dst = tmp_path / "small.mcap"
    spec = schema.STREAMS["sensors"]
    with open(src, "rb") as f, open(dst, "wb") as out:
        r = mcap.reader.make_reader(f)
        summ = r.get_summary()
        w = Writer(out)
        w.start()
        ids = {}
        for ch in summ.channels.values():
            sch = summ.schemas[ch.schema_id]
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                            w.register_schema(sch.name, sch.encoding, sch.data))
        for m in r.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for a in r.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for _s, ch, msg in r.iter_messages():
            data = msg.data
            if ch.topic == spec.topic:
                d = schema.decode(spec, data)
                d["s1_m"], d["s2_m"] = 0.3 * d["s1_m"], 0.3 * d["s2_m"]
                data = b"".join(schema.encode(spec, d))
            w.add_message(ids[ch.id], msg.log_time, data, msg.publish_time, msg.sequence)
        w.finish()
    a = offline.analyze(src)
    b = offline.analyze(dst)
    assert b["demodulation"]["y_act_amplitude_m"] == pytest.approx(
        0.3 * a["demodulation"]["y_act_amplitude_m"], rel=1e-9)
    assert b["error"]["dphi_rms_rad"] == pytest.approx(a["error"]["dphi_rms_rad"], rel=1e-6)
    assert b["drive_frequency_hz"] == pytest.approx(a["drive_frequency_hz"], abs=1e-9)


def test_a_notched_meters_log_is_demodulated_with_its_notches(tmp_path):
    """A meter with notches at its modes 1 and 2's leak offsets, shaken where those modes
    are (30–55 Hz along a_y): its stripped log, demodulated offline with the design, gives the
    meter's own Δφ RMS; the same log without the notches reads several times more."""
    import dataclasses

    from vmeter.frequency.demod_filter import leak_offsets_hz
    from vmeter.model import build_model

    d2k = design_2k()  # (sensors with room for the swing modes' resonant motion: no clipping)
    plain = dataclasses.replace(d2k, sensors=dataclasses.replace(d2k.sensors, range_m=2e-3))
    notches = leak_offsets_hz(build_model(plain))[:2]
    d = dataclasses.replace(plain, electronics=dataclasses.replace(
        plain.electronics, lpf_notches_hz=notches, lpf_notch_q=5.0))
    path = tmp_path / "native.mcap"
    req = RunRequest(design=d, duration_s=20.0, psd=transfer.flat_psd(0.3, 30.0, 55.0, 500),
                     seed=5, record=path, progress=False)
    result, _, _ = execute_run(req)
    log = strip_recording(path, tmp_path / "lab-log.mcap", LOG_TOPICS)
    got = offline.analyze(log, design=d)
    assert got["demodulation"]["lpf_notches_hz"] == list(notches)
    assert got["error"]["dphi_rms_rad"] == pytest.approx(result.summary.dphi_rms_rad, rel=0.01)
    without = offline.analyze(log, design=plain)
    assert without["error"]["dphi_rms_rad"] > 3 * got["error"]["dphi_rms_rad"]
