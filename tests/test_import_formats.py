"""vmeter import: each format's round trip from the streams of a real virtual-meter run.

Step 1 writes a file with the format's own library (csv module, soundfile, npTDMS, pyuff, h5py,
mcap with mcap-ros2-support / mcap-protobuf-support / JSON) from a native recording; step 2
imports it through the CLI; step 3 compares the imported streams with the native ones (values,
times, rates).  The analysis comparison (``vmeter analyze`` on the import) is a separate test per
format, expected to fail until the offline analysis demodulates s1/s2 itself.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from vmeter.app import RunRequest, execute_run
from vmeter.cli import main as cli_main
from vmeter.frequency import transfer
from vmeter.io import Recorder, open_recording
from vmeter.model.design import default_design

DURATION_S = 2.5
FIELDS = {"s1": ("sensors", "s1_m"), "s2": ("sensors", "s2_m"), "ay": ("accel", "a0"),
          "drive": ("drive", "m_act_nm")}


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    """A real run of the default design (10 kHz), a_y flat 10-500 Hz 0.05 m/s² RMS, 0.5 g/s."""
    d = default_design()
    path = tmp_path_factory.mktemp("native") / "native.mcap"
    execute_run(RunRequest(design=d, duration_s=DURATION_S, flow_kg_s=5e-4,
                           psd=transfer.flat_psd(0.05), seed=4, record=path, progress=False))
    rec = open_recording(path)
    s = rec.stream("sensors")
    acc = rec.stream("accel")
    drv = rec.stream("drive")
    assert np.array_equal(s["t_ns"], acc["t_ns"]) and np.array_equal(s["t_ns"], drv["t_ns"])
    return {"path": path, "t_ns": s["t_ns"], "fs_hz": d.electronics.fs_hz,
            "s1": s["s1_m"].copy(), "s2": s["s2_m"].copy(), "ay": acc["a0"][:, 1].copy(),
            "drive": drv["m_act_nm"].copy()}


def _import(src, out, *args):
    rc = cli_main(["import", str(src), "--record", str(out), *args])
    assert rc == 0
    return open_recording(out)


def _values(rec, name):
    stream, fld = FIELDS[name]
    d = rec.stream(stream)
    return d["t_ns"], (d[fld][:, 1] if fld == "a0" else d[fld])


def _check(rec, native, names, rel, *, exact_times=True):
    """The imported streams equal the native ones within ``rel`` of each signal's peak."""
    for name in names:
        t, x = _values(rec, name)
        ref = native[name]
        assert x.shape == ref.shape, name
        err = np.max(np.abs(x - ref))
        assert err <= rel * np.max(np.abs(ref)), (name, err / np.max(np.abs(ref)))
        if exact_times:
            assert np.array_equal(t, native["t_ns"]), name
    topic = {"sensors": "/meter/sensors", "accel": "/casing/accel", "drive": "/meter/drive"}
    for name in names:
        assert rec.topics()[topic[FIELDS[name][0]]]["rate_hz"] == pytest.approx(native["fs_hz"],
                                                                               rel=1e-12)
    src = rec.config["source"]
    assert len(src["sha256"]) == 64 and set(src["mapping"]) == set(names)
    assert "design" in rec.config and rec.design_toml


# --- step 1 writers, one per format (the format's own library) ----------------------------------

def _write_csv(path, native, *, delimiter=",", decimal_comma=False):
    t_s = native["t_ns"] * 1e-9
    with open(path, "w", newline="") as f:
        w = csv.writer(f, delimiter=delimiter)
        w.writerow(["time_s", "s1 [m]", "s2 [m]", "ay [m/s2]", "drive"])
        for row in zip(t_s, native["s1"], native["s2"], native["ay"], native["drive"]):
            cells = [repr(float(v)) for v in row]
            if decimal_comma:
                cells = [c.replace(".", ",") for c in cells]
            w.writerow(cells)


def test_csv_round_trip(native, tmp_path):
    src = tmp_path / "log.csv"
    _write_csv(src, native)
    rec = _import(src, tmp_path / "csv.mcap")  # columns named like NAMEs map themselves
    _check(rec, native, ["s1", "s2", "ay", "drive"], 1e-9)
    assert rec.config["source"]["time_column"] == "time_s"
    assert rec.config["source"]["units"]["s1"] == "m"


def test_tsv_decimal_comma_round_trip(native, tmp_path):
    src = tmp_path / "log.tsv"
    _write_csv(src, native, delimiter="\t", decimal_comma=True)
    rec = _import(src, tmp_path / "tsv.mcap")
    _check(rec, native, ["s1", "s2", "ay", "drive"], 1e-9)


def test_semicolon_decimal_comma_with_fs(native, tmp_path):
    src = tmp_path / "log.csv"
    with open(src, "w", newline="") as f:
        w = csv.writer(f, delimiter=";")
        w.writerow(["Kanal1", "Kanal2"])
        for a, b in zip(native["s1"] * 1e3, native["s2"] * 1e3):  # mm
            w.writerow([repr(float(a)).replace(".", ","), repr(float(b)).replace(".", ",")])
    rec = _import(src, tmp_path / "semi.mcap", "--map", "s1=Kanal1", "--map", "s2=Kanal2",
                  "--unit", "s1=mm", "--unit", "s2=mm", "--fs", "10000")
    _check(rec, native, ["s1", "s2"], 1e-9)


@pytest.mark.parametrize("subtype,rel", [("DOUBLE", 1e-9), ("FLOAT", 2**-23),
                                         ("PCM_24", 2**-23), ("PCM_16", 2**-15)])
def test_wav_round_trip(native, tmp_path, subtype, rel):
    sf = pytest.importorskip("soundfile")
    names = ["s1", "s2", "ay", "drive"]
    full = {n: float(1.05 * np.max(np.abs(native[n]))) for n in names}  # full scale per channel
    x = np.column_stack([native[n] / full[n] for n in names])
    src = tmp_path / f"log-{subtype}.wav"
    sf.write(src, x, int(native["fs_hz"]), subtype=subtype)
    args = []
    for i, n in enumerate(names):
        args += ["--map", f"{n}={i + 1}", "--scale", f"{n}={full[n]!r}"]
    rec = _import(src, tmp_path / "wav.mcap", *args)
    # stated precision: one step of the format at full scale (16/24-bit PCM, float32's mantissa)
    _check(rec, native, names, rel * 1.05)


def test_tdms_round_trip(native, tmp_path):
    nptdms = pytest.importorskip("nptdms")
    src = tmp_path / "log.tdms"
    props = {"wf_increment": 1.0 / native["fs_hz"], "wf_start_offset": 0.0}
    units = {"s1": "mm", "s2": "mm", "ay": "g", "drive": "N*m"}
    factor = {"s1": 1e3, "s2": 1e3, "ay": 1 / 9.80665, "drive": 1.0}
    n = native["t_ns"].size
    with nptdms.TdmsWriter(src) as w:  # several segments, as a logger writes them
        for a in range(0, n, 7000):
            w.write_segment([nptdms.ChannelObject(
                "meter", name, native[name][a:a + 7000] * factor[name],
                properties={**props, "unit_string": units[name]}) for name in units])
    rec = _import(src, tmp_path / "tdms.mcap", *[f"--map={k}=meter/{k}" for k in units])
    _check(rec, native, list(units), 1e-9)
    assert rec.config["source"]["units"] == units  # taken from unit_string


@pytest.mark.parametrize("binary", [0, 1], ids=["58-ascii", "58b-binary"])
def test_uff_round_trip(native, tmp_path, binary):
    pyuff = pytest.importorskip("pyuff")
    src = tmp_path / f"log{binary}.uff"
    names = {"s1": "m", "s2": "m", "ay": "m/s^2"}
    sets = [pyuff.prepare_58(
        binary=binary, func_type=1, id1=f"{name} sensor", rsp_node=1, rsp_dir=i + 1,
        ref_node=0, ref_dir=0, data=native[name], x=native["t_ns"] * 1e-9, abscissa_spacing=1,
        abscissa_min=0.0, abscissa_inc=1.0 / native["fs_hz"], abscissa_spec_data_type=17,
        ordinate_spec_data_type=12 if name == "ay" else 8, ordinate_axis_units_lab=unit,
        orddenom_spec_data_type=0, z_axis_spec_data_type=0)
        for i, (name, unit) in enumerate(names.items())]
    pyuff.UFF(str(src)).write_sets(sets, mode="add")
    rec = _import(src, tmp_path / "uff.mcap",
                  *[f"--map={k}={k} sensor" for k in names])
    # 58 ASCII holds 12 significant digits, 58b binary float64
    _check(rec, native, list(names), 1e-9)


@pytest.mark.parametrize("dtype,rel", [("f8", 1e-9), ("f4", 2**-24)])
def test_hdf5_round_trip(native, tmp_path, dtype, rel):
    h5py = pytest.importorskip("h5py")
    src = tmp_path / "log.h5"
    with h5py.File(src, "w") as f:
        g = f.create_group("daq")
        g.attrs["fs"] = native["fs_hz"]
        for name in ("s1", "s2", "ay", "drive"):
            ds = g.create_dataset(name, data=native[name].astype(dtype))
            ds.attrs["unit"] = {"ay": "m/s2", "drive": "N*m"}.get(name, "m")
    rec = _import(src, tmp_path / "h5.mcap", *[f"--map={k}=daq/{k}" for k in
                                               ("s1", "s2", "ay", "drive")])
    _check(rec, native, ["s1", "s2", "ay", "drive"], rel)


IMU_MSGDEF = """std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""


def write_ros2_imu(path, t_ns, ay, *, t_offset_ns=1_700_000_000_000_000_000):
    """A ROS 2 bag-like MCAP: sensor_msgs/msg/Imu on /imu, one message per sample."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("sensor_msgs/msg/Imu", IMU_MSGDEF)
        zeros9 = [0.0] * 9
        for t, a in zip(t_ns, ay):
            stamp = int(t) + t_offset_ns
            w.write_message("/imu", schema, {
                "header": {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9},
                           "frame_id": "imu"},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                "orientation_covariance": zeros9,
                "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.0},
                "angular_velocity_covariance": zeros9,
                "linear_acceleration": {"x": 0.0, "y": float(a), "z": 9.80665},
                "linear_acceleration_covariance": zeros9}, log_time=stamp, publish_time=stamp)
        w.finish()


def test_mcap_ros2_imu_round_trip(native, tmp_path):
    pytest.importorskip("mcap_ros2")
    src = tmp_path / "bag.mcap"
    n = 8000  # 0.8 s: one CDR message per sample
    write_ros2_imu(src, native["t_ns"][:n], native["ay"][:n])
    listed = json.loads(_capture_list(src))
    assert "/imu:linear_acceleration.y" in [c["name"] for c in listed["channels"]]
    rec = _import(src, tmp_path / "imu.mcap", "--map", "ay=/imu:linear_acceleration.y")
    t, x = _values(rec, "ay")
    assert np.array_equal(x, native["ay"][:n])  # float64 and uniform log times: exact
    assert np.array_equal(t, native["t_ns"][:n])
    assert rec.config["source"]["t0_s"] == 0.0  # times relative to the first message


def test_mcap_json_and_protobuf_round_trip(native, tmp_path):
    pytest.importorskip("mcap_protobuf")
    from google.protobuf.wrappers_pb2 import DoubleValue
    from mcap.writer import Writer
    from mcap_protobuf.writer import Writer as PbWriter

    n = 5000
    t = native["t_ns"][:n] + 10**12
    src = tmp_path / "json.mcap"
    with open(src, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("daq", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/daq", "json", sid)
        for k in range(n):
            w.add_message(cid, int(t[k]), json.dumps(
                {"sensors": {"v": [float(native["s1"][k]), float(native["s2"][k])]}}).encode(),
                int(t[k]))
        w.finish()
    rec = _import(src, tmp_path / "j.mcap", "--map", "s1=/daq:sensors.v[0]",
                  "--map", "s2=/daq:sensors.v[1]")
    for name in ("s1", "s2"):
        tt, x = _values(rec, name)
        assert np.array_equal(x, native[name][:n]) and np.array_equal(tt, native["t_ns"][:n])
    src = tmp_path / "pb.mcap"
    with open(src, "wb") as f:
        w = PbWriter(f)
        for k in range(n):
            w.write_message("/ay", DoubleValue(value=float(native["ay"][k])), log_time=int(t[k]),
                            publish_time=int(t[k]))
        w.finish()
    rec = _import(src, tmp_path / "p.mcap", "--map", "ay=/ay:value")
    tt, x = _values(rec, "ay")
    assert np.array_equal(x, native["ay"][:n]) and np.array_equal(tt, native["t_ns"][:n])


def _capture_list(src):
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli_main(["import", str(src), "--list", "--json"]) == 0
    return buf.getvalue()


# --- step 3 with the analysis (needs the offline stream's demodulation of s1/s2) ----------------

@pytest.fixture(scope="module")
def reference(native, tmp_path_factory):
    """The native streams s1, s2, a_y written straight into a recording (no importer): what an
    import should analyse like."""
    path = tmp_path_factory.mktemp("ref") / "ref.mcap"
    d = default_design()
    t0 = 0
    dt = int(round(1e9 / native["fs_hz"]))
    with Recorder(path, config={"design": d.to_dict()}, design_toml=d.to_toml(), seed=None) as r:
        step = int(native["fs_hz"])
        for seq, a in enumerate(range(0, native["t_ns"].size, step)):
            sl = slice(a, a + step)
            n = native["s1"][sl].size
            r.write_stream("sensors", seq=seq, t0_ns=t0 + a * dt, dt_ns=dt,
                           s1_m=native["s1"][sl], s2_m=native["s2"][sl])
            acc = {f: np.zeros(n) for f in ("ax_m_s2", "az_m_s2", "rx_rad_s2", "ry_rad_s2",
                                            "rz_rad_s2")}
            r.write_stream("accel", seq=seq, t0_ns=t0 + a * dt, dt_ns=dt,
                           ay_m_s2=native["ay"][sl], **acc)
    return path


def _drive_frequency(result):
    """The drive frequency the analysis reports, wherever the offline stream puts it."""
    stack = [result]
    while stack:
        d = stack.pop()
        if isinstance(d, dict):
            for k, v in d.items():
                if "drive_freq" in k and isinstance(v, (int, float)):
                    return float(v)
                stack.append(v)
    raise AssertionError("analysis reports no drive frequency")




# 24-bit WAV: the quantisation error (q = full scale·2^-23, ~1e-11 m here, white) passes the
# 5 Hz low-pass of a 10 kHz demodulator by ~sqrt(10/10^4): it moves Δφ by ~2·q·0.03/70 µm
# ~ 1e-8 rad against a Δφ RMS of ~2e-4 rad, so 1e-5 relative is a safe bound on Δφ RMS.
@pytest.mark.parametrize("fmt,rel", [("csv", 1e-9), ("wav", 1e-5), ("tdms", 1e-9),
                                     ("hdf5", 1e-9)], ids=["csv", "wav24", "tdms", "hdf5"])
def test_import_analyses_like_native(native, reference, tmp_path, fmt, rel):
    from vmeter import offline

    names = ["s1", "s2", "ay"]
    if fmt == "csv":
        src = tmp_path / "log.csv"
        _write_csv(src, native)
        args = ["--map=s1=s1", "--map=s2=s2", "--map=ay=ay"]
    elif fmt == "wav":
        sf = pytest.importorskip("soundfile")
        full = {n: float(1.05 * np.max(np.abs(native[n]))) for n in names}
        src = tmp_path / "log.wav"
        sf.write(src, np.column_stack([native[n] / full[n] for n in names]),
                 int(native["fs_hz"]), subtype="PCM_24")
        args = [a for i, n in enumerate(names) for a in (f"--map={n}={i + 1}",
                                                         f"--scale={n}={full[n]!r}")]
    elif fmt == "tdms":
        nptdms = pytest.importorskip("nptdms")
        src = tmp_path / "log.tdms"
        with nptdms.TdmsWriter(src) as w:
            w.write_segment([nptdms.ChannelObject("g", n, native[n], properties={
                "wf_increment": 1 / native["fs_hz"]}) for n in names])
        args = [f"--map={n}=g/{n}" for n in names]
    else:
        h5py = pytest.importorskip("h5py")
        src = tmp_path / "log.h5"
        with h5py.File(src, "w") as f:
            f.attrs["fs"] = native["fs_hz"]
            for n in names:
                f[n] = native[n]
        args = [f"--map={n}=/{n}" for n in names]
    imported = tmp_path / f"{fmt}.mcap"
    _import(src, imported, *args)
    got, ref = offline.analyze(imported), offline.analyze(reference)
    assert got["error"]["dphi_rms_rad"] == pytest.approx(ref["error"]["dphi_rms_rad"], rel=rel)
    assert _drive_frequency(got) == pytest.approx(_drive_frequency(ref), rel=rel)


def _meter_dphi_rms_all(path) -> float:
    """The meter's own Δφ RMS over every recorded reading sample (its flow is constant): what
    the offline demodulation of a log without lock flags compares with.  ``analyze`` of the
    native recording leaves out the readings taken before the drive locked; a log of s1, s2
    alone cannot tell them, and these runs are shorter than the settling time."""
    return float(np.std(open_recording(path).stream("reading")["dphi_rad"]))


def test_reference_analysis_matches_the_virtual_meter(native, reference):
    """The offline demodulation of s1/s2 gives the meter's own Δφ RMS within 1 % and its drive
    frequency within 0.01 Hz (issue 12, a real-meter log)."""
    from vmeter import offline

    got = offline.analyze(reference)
    assert got["error"]["dphi_rms_rad"] == pytest.approx(_meter_dphi_rms_all(native["path"]),
                                                         rel=0.01)
    f_nat = float(np.median(open_recording(native["path"]).stream("drive_status")["drive_freq_hz"]))
    assert abs(_drive_frequency(got) - f_nat) < 0.01


def test_real_meter_log_in_volts(native, tmp_path):
    """A real-meter log: s1, s2 in volts (a 10 V/mm sensor gain, --scale) and a_y in g, no
    reading, no drive.  Analysed, Δφ RMS is within 1 % of the virtual meter's own and the drive
    frequency within 0.01 Hz (issue 12)."""
    from vmeter import offline

    gain_v_per_m = 1e4
    src = tmp_path / "lab.csv"
    with open(src, "w", newline="") as f:
        w = csv.writer(f, delimiter=";")
        w.writerow(["t [s]", "sensor A [V]", "sensor B [V]", "acc Y [g]"])
        for row in zip(native["t_ns"] * 1e-9, native["s1"] * gain_v_per_m,
                       native["s2"] * gain_v_per_m, native["ay"] / 9.80665):
            w.writerow([repr(float(v)).replace(".", ",") for v in row])
    out = tmp_path / "lab.mcap"
    rc = cli_main(["import", str(src), "--record", str(out), "--time", "t",
                   "--map", "s1=sensor A", "--map", "s2=sensor B", "--map", "ay=acc Y",
                   "--scale", f"s1={1 / gain_v_per_m!r}", "--scale", f"s2={1 / gain_v_per_m!r}"])
    assert rc == 0
    _check(open_recording(out), native, ["s1", "s2", "ay"], 1e-9)
    got = offline.analyze(out)
    assert got["error"]["dphi_rms_rad"] == pytest.approx(_meter_dphi_rms_all(native["path"]),
                                                         rel=0.01)
    f_nat = float(np.median(open_recording(native["path"]).stream("drive_status")["drive_freq_hz"]))
    assert abs(_drive_frequency(got) - f_nat) < 0.01
