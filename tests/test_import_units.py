"""vmeter import: units, scales, rates, resampling, trimming, metadata, --list, and `vmeter site`
on an imported floor log."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import sys

import numpy as np
import pytest

from dsp.generators import BandlimitedWhiteNoise
from vmeter.cli import main as cli_main
from vmeter.io import Recorder, open_recording
from vmeter.model.design import default_design

G = 9.80665


def _run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli_main(list(map(str, argv)))
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def floor():
    """30 s of floor acceleration, 2 kHz: a_y flat 10-500 Hz 0.02 m/s² RMS, a_x and a_z less."""
    fs = 2000.0
    n = int(30 * fs)
    a = np.column_stack([BandlimitedWhiteNoise(10.0, 500.0, r, fs, seed=s).generate(n)
                         for s, r in ((1, 0.005), (2, 0.02), (3, 0.01))])
    return fs, a


def _floor_csv(path, fs, a, unit_factor, header):
    t = np.arange(a.shape[0]) / fs
    with open(path, "w") as f:
        f.write(header + "\n")
        for k in range(a.shape[0]):
            f.write(",".join(repr(float(v)) for v in (t[k], *(a[k] / unit_factor))) + "\n")
    return path


def test_site_same_in_g_and_m_s2(floor, tmp_path):
    """A CSV in g with a time column gives `vmeter site` the same VC class and predicted error
    as the same data in m/s², and as a recording of the same samples written directly."""
    fs, a = floor
    csv_si = _floor_csv(tmp_path / "floor-si.csv", fs, a, 1.0, "time_s,ax,ay,az")
    csv_g = _floor_csv(tmp_path / "floor-g.csv", fs, a, G, "time,ax,ay,az")
    rc, _, err = _run("import", csv_si, "--record", tmp_path / "si.mcap")
    assert rc == 0, err
    rc, _, err = _run("import", csv_g, "--record", tmp_path / "g.mcap", "--unit", "ax=g",
                      "--unit", "ay=g", "--unit", "az=g")
    assert rc == 0, err
    direct = tmp_path / "direct.mcap"  # the reference: no importer involved
    d = default_design()
    with Recorder(direct, config={}, design_toml=d.to_toml(), seed=None) as rec:
        step = int(fs)
        for seq, k in enumerate(range(0, a.shape[0], step)):
            blk = a[k:k + step]
            rec.write_stream("accel", seq=seq, t0_ns=k * 500_000, dt_ns=500_000,
                             ax_m_s2=blk[:, 0], ay_m_s2=blk[:, 1], az_m_s2=blk[:, 2],
                             rx_rad_s2=np.zeros(len(blk)), ry_rad_s2=np.zeros(len(blk)),
                             rz_rad_s2=np.zeros(len(blk)))
    reps = {}
    for name in ("si", "g", "direct"):
        rc, out, err = _run("site", tmp_path / f"{name}.mcap", "--json")
        assert rc == 0, err
        reps[name] = json.loads(out)
    for name in ("si", "g"):
        r, ref = reps[name], reps["direct"]
        assert r["vc_class"] == ref["vc_class"]
        assert r["rms_m_s2"] == pytest.approx(ref["rms_m_s2"], rel=1e-12)
        got, want = r["designs"][0], ref["designs"][0]
        assert got["flow_error_g_h"] == pytest.approx(want["flow_error_g_h"], rel=1e-12)
        assert got["sigma_dphi_rad"] == pytest.approx(want["sigma_dphi_rad"], rel=1e-12)
    assert reps["si"]["rms_m_s2"] == pytest.approx(0.02, rel=0.05)  # the signal's own RMS


def test_units_from_file_and_scales(tmp_path):
    """Units of the file are used and said; --unit with --unit-override overrides one (said,
    and recorded); --scale multiplies after it."""
    h5py = pytest.importorskip("h5py")
    x = np.sin(np.arange(4000) * 0.01)
    src = tmp_path / "u.h5"
    with h5py.File(src, "w") as f:
        f.attrs["fs"] = 1000.0
        for name, unit in (("s1", "um"), ("s2", "mm"), ("ay", "mm/s2"), ("az", "V")):
            f[name] = x
            f[name].attrs["unit"] = unit
    out = tmp_path / "u.mcap"
    rc, _, err = _run("import", src, "--record", out, "--map", "s1=s1", "--map", "s2=s2",
                      "--map", "ay=ay", "--map", "az=az", "--scale", "az=2.5",
                      "--unit", "s2=m", "--scale", "s2=3", "--unit-override")
    assert rc == 0, err
    assert "s1: unit 'um' from the file" in err and "ay: unit 'mm/s2' from the file" in err
    rec = open_recording(out)
    s, acc = rec.stream("sensors"), rec.stream("accel")
    assert np.allclose(s["s1_m"], x * 1e-6, rtol=1e-15, atol=0)
    assert np.allclose(s["s2_m"], x * 3.0, rtol=1e-15, atol=0)
    assert np.allclose(acc["a0"][:, 1], x * 1e-3, rtol=1e-15, atol=0)
    assert np.allclose(acc["a0"][:, 2], x * 2.5, rtol=1e-15, atol=0)
    assert not acc["a0"][:, [0, 3, 4, 5]].any()  # unmapped axes are 0
    src_cfg = rec.config["source"]
    assert src_cfg["units"]["s2"] == "m" and src_cfg["scales"]["az"] == 2.5
    assert src_cfg["unit_overrides"] == {"s2": "unit m given overrides the file's mm"}
    assert src_cfg["file_units"] == {"s1": "um", "s2": "mm", "ay": "mm/s2", "az": "V"}
    assert src_cfg["sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()
    assert src_cfg["format"] == "hdf5" and src_cfg["mapping"]["s1"] == "/s1"
    assert set(rec.topics()) == {"/meter/sensors", "/casing/accel"}  # only what was mapped


def test_different_rates_are_resampled_and_lengths_trimmed(tmp_path):
    """a_y at 1 kHz and a_z at 250 Hz: a_z is interpolated onto 1 kHz (compared with
    numpy.interp of its own samples, and with the sine it samples); the longer channel is
    trimmed with a warning."""
    h5py = pytest.importorskip("h5py")
    f0 = 3.0
    ty = np.arange(5000) / 1000.0
    tz = np.arange(1100) / 250.0  # 4.4 s, shorter than a_y's 5 s
    src = tmp_path / "r.h5"
    with h5py.File(src, "w") as f:
        f["ay"] = np.sin(2 * np.pi * f0 * ty)
        f["ay"].attrs["fs"] = 1000.0
        f["az"] = np.cos(2 * np.pi * f0 * tz)
        f["az"].attrs["fs"] = 250.0
    out = tmp_path / "r.mcap"
    rc, _, err = _run("import", src, "--record", out, "--map", "ay=ay", "--map", "az=az")
    assert rc == 0, err
    assert "az: resampled by linear interpolation onto 1000 Hz" in err
    assert "channels end at different times" in err and "ay" in err
    rec = open_recording(out)
    acc = rec.stream("accel")
    t = acc["t_ns"] * 1e-9
    assert t[-1] == pytest.approx(tz[-1], abs=1e-9) and t.size == 4397
    assert np.array_equal(acc["a0"][:, 1], np.sin(2 * np.pi * f0 * ty)[:t.size])
    ref = np.interp(t, tz, np.cos(2 * np.pi * f0 * tz))
    assert np.max(np.abs(acc["a0"][:, 2] - ref)) < 1e-12
    assert np.max(np.abs(acc["a0"][:, 2] - np.cos(2 * np.pi * f0 * t))) < 1e-3  # linear interp
    assert rec.config["source"]["resampled"] == {"ay": False, "az": True}


def test_non_uniform_log_times_are_resampled(tmp_path):
    """An MCAP topic logged at 200 Hz with ±30 % jitter (of the interval, around the grid) is
    interpolated onto 200 Hz."""
    from mcap.writer import Writer

    rng = np.random.default_rng(5)
    k = np.arange(2000)
    t_ns = ((k + rng.uniform(-0.3, 0.3, k.size)) * 5e6).astype(np.int64) + 10**15
    t_s = (t_ns - t_ns[0]) * 1e-9
    y = np.sin(2 * np.pi * 1.5 * t_s)
    src = tmp_path / "j.mcap"
    with open(src, "wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel("/imu", "json", w.register_schema("x", "jsonschema", b"{}"))
        for t, v in zip(t_ns, y):
            w.add_message(cid, int(t), json.dumps({"acc": {"y": float(v)}}).encode(), int(t))
        w.finish()
    out = tmp_path / "j.mcap.out.mcap"
    rc, _, err = _run("import", src, "--record", out, "--map", "ay=/imu:acc.y")
    assert rc == 0, err
    assert "resampled by linear interpolation onto 200 Hz" in err
    rec = open_recording(out)
    acc = rec.stream("accel")
    assert rec.topics()["/casing/accel"]["rate_hz"] == pytest.approx(200.0)
    tg = acc["t_ns"] * 1e-9
    assert tg[-1] <= t_s[-1] + 1e-9 and tg.size == int(t_s[-1] * 200) + 1
    assert np.max(np.abs(acc["a0"][:, 1] - np.interp(tg, t_s, y))) < 1e-12
    # and --fs picks the grid
    rc, _, err = _run("import", src, "--record", tmp_path / "k.mcap", "--map", "ay=/imu:acc.y",
                      "--fs", "500")
    assert rc == 0, err
    assert open_recording(tmp_path / "k.mcap").topics()["/casing/accel"]["rate_hz"] == 500.0


def test_list_each_format(tmp_path):
    nptdms = pytest.importorskip("nptdms")
    src = tmp_path / "l.tdms"
    with nptdms.TdmsWriter(src) as w:
        w.write_segment([nptdms.ChannelObject("daq", "ay", np.zeros(123), properties={
            "wf_increment": 1e-3, "unit_string": "g"})])
    rc, out, err = _run("import", src, "--list")
    assert rc == 0, err
    assert "daq/ay" in out and "123" in out and "1000" in out and " g " in out
    rc, out, _ = _run("import", src, "--list", "--json")
    assert json.loads(out)["channels"] == [{"name": "daq/ay", "samples": 123, "fs_hz": 1000.0,
                                            "unit": "g", "note": ""}]


def test_missing_library_names_the_extra(tmp_path, monkeypatch, capsys):
    src = tmp_path / "x.tdms"
    src.write_bytes(b"TDSm" + bytes(100))
    monkeypatch.setitem(sys.modules, "nptdms", None)  # as if npTDMS were not installed
    rc = cli_main(["import", str(src), "--list"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0
    assert "npTDMS" in err and "vmeter[formats]" in err


@pytest.mark.slow
def test_replay_on_an_imported_floor_log(floor, tmp_path):
    """`vmeter replay` of an imported floor log (in g) runs a virtual meter on it; its Δφ RMS
    agrees with the Eq 16 prediction `vmeter site` gives for the same floor."""
    fs, a = floor
    src = _floor_csv(tmp_path / "floor.csv", fs, a, G, "time_s,ax [g],ay [g],az [g]")
    rec = tmp_path / "floor.mcap"
    rc, _, err = _run("import", src, "--record", rec)
    assert rc == 0, err
    assert "ay: unit 'g' from the file" in err
    rc, out, err = _run("replay", rec, "--no-record", "--json")
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["fs_source_hz"] == fs and rep["duration_s"] == pytest.approx(30.0)
    rc, out, err = _run("site", rec, "--json")
    assert rc == 0, err
    predicted = json.loads(out)["designs"][0]["sigma_dphi_rad"]
    # ~27 s of a random floor: the time-domain RMS scatters by several % around Eq 16
    assert rep["replay"]["dphi_rms_rad"] == pytest.approx(predicted, rel=0.15)


def test_view_shows_an_imported_log(tmp_path):
    """`vmeter view --save` of a recording holding only sensors and casing acceleration (an
    imported HDF5 log): the .rrd has the imported samples at their times, nothing made up."""
    h5py = pytest.importorskip("h5py")
    from test_view_rrd import read_rrd, scal

    from vmeter.view import layout as L

    fs, n = 1000.0, 2500
    t = np.arange(n) / fs
    s1 = 70e-6 * np.sin(2 * np.pi * 88 * t)
    ay = 0.01 * np.cos(2 * np.pi * 5 * t)
    src = tmp_path / "v.h5"
    with h5py.File(src, "w") as f:
        f.attrs["fs"] = fs
        f["s1"], f["s2"], f["ay"] = s1, -s1, ay
    rec = tmp_path / "v.mcap"
    assert _run("import", src, "--record", rec, "--map=s1=s1", "--map=s2=s2", "--map=ay=ay")[0] == 0
    rc, _, err = _run("view", rec, "--save", tmp_path / "v.rrd")
    assert rc == 0, err
    data, _ = read_rrd(tmp_path / "v.rrd")
    tr, raw = scal(data, L.RAW_S1)
    k = np.rint(tr * 1e-9 * fs).astype(int)
    assert k.size > 100 and np.allclose(raw[:, 0], s1[k] * 1e6, rtol=1e-12, atol=0)
    # the one recorded axis, about its mean (a real meter's log layout); no stand-in axes
    tc, acc = scal(data, L.casing_axis_path("ay"))
    kc = np.rint(tc * 1e-9 * fs).astype(int)
    assert np.allclose(acc[:, 0], ay[kc] - ay.mean(), rtol=1e-9, atol=1e-15)
    assert ("/" + L.CASING, "Scalars:scalars") not in data
    assert ("/" + L.casing_axis_path("ax"), "Scalars:scalars") not in data


def _peak_rss_kb_of_import(src, out, maps) -> int:
    """Peak RSS (VmHWM) of a fresh process that imports ``src``."""
    import os
    import subprocess
    from pathlib import Path

    code = ("import sys; from vmeter.cli import main; rc = main(sys.argv[1:]); "
            "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1],"
            " file=sys.stderr); sys.exit(rc)")
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-c", code, "import", str(src), "--record", str(out),
                        *maps], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(root)})
    assert p.returncode == 0, p.stderr
    return int(p.stderr.strip().splitlines()[-1])


@pytest.mark.slow
def test_memory_does_not_grow_with_length(tmp_path):
    """Importing 6x more data (4 channels, 10 kHz TDMS) costs no more memory: it streams."""
    pytest.importorskip("nptdms")
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "tools"))
    from make_long_log import write

    maps = ["--map=s1=meter/s1", "--map=s2=meter/s2", "--map=ay=casing/ay", "--map=az=casing/az"]
    short = _peak_rss_kb_of_import(write(tmp_path / "a.tdms", 30.0, 1e4), tmp_path / "a.mcap",
                                   maps)
    long = _peak_rss_kb_of_import(write(tmp_path / "b.tdms", 180.0, 1e4), tmp_path / "b.mcap",
                                  maps)
    # 180 s of 4 float64 channels is 58 MB of samples: a loaded file would add all of it
    assert long - short < 20_000, (short, long)
