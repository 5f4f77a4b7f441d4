"""vmeter import of files as other programs' exporters write them.

Each file is written by the format's own library (pyuff, mcap-ros2-support, h5py, the csv
module) and then shaped byte for byte as the exporter writes it (HBM catman's 80-column UFF
lines, a ROS 2 Imu bag's header stamps, Sensor Logger's nanosecond epoch times, Excel's
``sep=`` line); the imported values are compared with the values written.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from vmeter.cli import main as cli_main
from vmeter.io import open_recording

G = 9.80665


def _run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli_main(list(map(str, argv)))
    return rc, out.getvalue(), err.getvalue()


def _refused(*argv) -> str:
    """The one-line refusal (exit code 2, no traceback) of a vmeter command."""
    rc, out, err = _run(*argv)
    assert rc == 2, (rc, out, err)
    lines = [ln for ln in err.splitlines() if ": error: " in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ---------------------------------------------------------------------------------------------
# UFF as HBM catman writes it: every line, the closing -1 lines too, padded to 80 columns

def _catman_pad(data: bytes, *, crlf: bool) -> bytes:
    """The -1 delimiter lines of a pyuff file padded with blanks to 80 columns (catman), and,
    for an ASCII file, CR LF line ends (catman is a Windows program)."""
    lines = data.split(b"\n")  # (in 58b the closing -1 follows the binary data directly)
    out = [ln + b" " * 74 if ln.endswith(b"    -1") else ln for ln in lines]
    return (b"\r\n" if crlf else b"\n").join(out)


def _uff_sets(pyuff, data: dict, fs: float, binary: int) -> list:
    n = len(next(iter(data.values())))
    return [pyuff.prepare_58(
        binary=binary, func_type=1, id1=name, rsp_node=1, rsp_dir=k + 2, ref_node=0,
        ref_dir=0, data=x, x=np.arange(n) / fs, abscissa_spacing=1, abscissa_min=0.0,
        abscissa_inc=1 / fs, abscissa_spec_data_type=17, ordinate_spec_data_type=12,
        ordinate_axis_units_lab="m/s^2", orddenom_spec_data_type=0, z_axis_spec_data_type=0)
        for k, (name, x) in enumerate(data.items())]


@pytest.mark.parametrize("binary,crlf", [(0, False), (0, True), (1, False)],
                         ids=["58-ascii", "58-ascii-crlf", "58b-binary"])
def test_uff_with_catman_padded_delimiters(tmp_path, binary, crlf):
    pyuff = pytest.importorskip("pyuff")
    fs, n = 1000.0, 1500
    t = np.arange(n) / fs
    data = {"ay": 0.3 * np.sin(2 * np.pi * 85.0 * t), "az": 0.1 * np.cos(2 * np.pi * 40.0 * t)}
    plain = tmp_path / "plain.uff"
    pyuff.UFF(str(plain)).write_sets(_uff_sets(pyuff, data, fs, binary), mode="add")
    src = tmp_path / "catman.uff"
    src.write_bytes(_catman_pad(plain.read_bytes(), crlf=crlf))
    assert src.read_bytes().rstrip(b"\r\n").endswith(b"    -1" + b" " * 74)
    rc, out, err = _run("import", src, "--list", "--json")
    assert rc == 0, err
    listed = {c["name"]: c["samples"] for c in json.loads(out)["channels"]}
    assert listed == {"ay": n, "az": n}
    rc, out, err = _run("import", src, "--record", tmp_path / "r.mcap", "--map", "ay=ay",
                        "--map", "az=az", "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["samples"] == listed["ay"] == res["source"]["samples_in"]["ay"]
    acc = open_recording(tmp_path / "r.mcap").stream("accel")
    for j, name in ((1, "ay"), (2, "az")):  # 58 ASCII keeps 12 significant digits
        np.testing.assert_allclose(acc["a0"][:, j], data[name], rtol=0, atol=1e-11)


def test_uff_cut_inside_its_last_record_is_still_refused(tmp_path):
    pyuff = pytest.importorskip("pyuff")
    """A file cut inside its last record, then padded with blanks, has no closing -1 line."""
    src = tmp_path / "cut.uff"
    pyuff.UFF(str(src)).write_sets(
        _uff_sets(pyuff, {"ay": np.linspace(-1.0, 1.0, 400)}, 1e3, 0), mode="add")
    data = src.read_bytes()
    cut = b"\n".join(data.split(b"\n")[:-3])
    assert not cut.rstrip().endswith(b"-1")
    src.write_bytes(cut + b" " * 200 + b"\n")
    line = _refused("import", src, "--record", tmp_path / "r.mcap", "--map", "ay=ay")
    assert "truncated" in line


# ---------------------------------------------------------------------------------------------
# MCAP as rosbag2 writes it: sensor_msgs/msg/Imu with the driver's header stamps

from test_import_formats import IMU_MSGDEF  # noqa: E402 - sensor_msgs/msg/Imu, written once

# rosidl's definition of a service's introspection events (example_interfaces/srv/AddTwoInts)
EVENT_MSGDEF = """service_msgs/ServiceEventInfo info
AddTwoInts{sep}Request[<=1] request
AddTwoInts{sep}Response[<=1] response
================================================================================
MSG: service_msgs/ServiceEventInfo
uint8 REQUEST_SENT = 0
uint8 REQUEST_RECEIVED = 1
uint8 RESPONSE_SENT = 2
uint8 RESPONSE_RECEIVED = 3
uint8 event_type
builtin_interfaces/Time stamp
char[16] client_gid
int64 sequence_number
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: example_interfaces/AddTwoInts{sep}Request
int64 a
int64 b
================================================================================
MSG: example_interfaces/AddTwoInts{sep}Response
int64 sum
"""

FS_IMU = 200.0
N_IMU = 2000  # 10 s: 370 whole periods of 37 Hz
A_IMU = 0.5


def _service_event_cdr(tmp_path) -> bytes:
    """One AddTwoInts request event in CDR, as rosbag2 records it (encoded by mcap-ros2-support
    under a name it accepts: CDR holds no names)."""
    from mcap.reader import make_reader
    from mcap_ros2.writer import Writer

    scratch = tmp_path / "scratch.mcap"
    with scratch.open("wb") as f:
        w = Writer(f)
        sch = w.register_msgdef("example_interfaces/msg/AddTwoIntsEvent",
                                EVENT_MSGDEF.format(sep=""))
        w.write_message("/e", sch, {
            "info": {"event_type": 0, "stamp": {"sec": 1, "nanosec": 0},
                     "client_gid": [0] * 16, "sequence_number": 1},
            "request": [{"a": 2, "b": 3}], "response": []}, log_time=1, publish_time=1)
        w.finish()
    with scratch.open("rb") as f:
        return next(iter(make_reader(f).iter_messages()))[2].data


def _ros2_imu_bag(path, tmp_path, *, jitter_s):
    """A rosbag2-like MCAP: /imu (sensor_msgs/msg/Imu, clean header stamps at 200 Hz, log times
    late by 0..``jitter_s``) and a service's /_service_event topic."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap_ros2.writer import Writer

    t0_ns = 1_735_000_000_000_000_000
    k = np.arange(N_IMU)
    stamp_ns = t0_ns + np.round(k * 1e9 / FS_IMU).astype(np.int64)
    late_ns = np.round(np.random.default_rng(5).uniform(0.0, jitter_s, N_IMU) * 1e9)
    log_ns = stamp_ns + late_ns.astype(np.int64)
    ay = A_IMU * np.sin(2 * np.pi * 37.0 * k / FS_IMU)
    event = _service_event_cdr(tmp_path)
    with path.open("wb") as f:
        w = Writer(f)
        imu = w.register_msgdef("sensor_msgs/msg/Imu", IMU_MSGDEF)
        zeros9 = [0.0] * 9
        for i in range(N_IMU):
            s = int(stamp_ns[i])
            w.write_message("/imu", imu, {
                "header": {"stamp": {"sec": s // 10**9, "nanosec": s % 10**9},
                           "frame_id": "imu_link"},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                "orientation_covariance": zeros9,
                "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.0},
                "angular_velocity_covariance": zeros9,
                "linear_acceleration": {"x": 0.0, "y": float(ay[i]), "z": G},
                "linear_acceleration_covariance": zeros9},
                log_time=int(log_ns[i]), publish_time=int(log_ns[i]))
        w.finish()
    # the service topic, under the schema name rosbag2 gives it, through mcap's own writer
    from mcap.writer import Writer as McapWriter

    with_events = path.with_name(path.stem + "-events.mcap")
    from mcap.reader import make_reader

    with path.open("rb") as f_in, with_events.open("wb") as f_out:
        r = make_reader(f_in)
        w = McapWriter(f_out)
        w.start(profile="ros2", library="rosbag2")
        sid = w.register_schema("sensor_msgs/msg/Imu", SchemaEncoding.ROS2, IMU_MSGDEF.encode())
        cid = w.register_channel("/imu", MessageEncoding.CDR, sid)
        eid = w.register_schema("example_interfaces/srv/AddTwoInts_Event", SchemaEncoding.ROS2,
                                EVENT_MSGDEF.format(sep="_").encode())
        ecid = w.register_channel("/add_two_ints/_service_event", MessageEncoding.CDR, eid)
        for i, (_, _, m) in enumerate(r.iter_messages()):
            w.add_message(cid, m.log_time, m.data, m.publish_time, sequence=i)
            if i == 10:
                w.add_message(ecid, m.log_time, event, m.log_time)
        w.finish()
    with_events.replace(path)
    return ay


def _rms(x):
    return float(np.sqrt(np.mean((x - x.mean()) ** 2)))


def test_ros2_imu_timed_by_header_stamp(tmp_path):
    pytest.importorskip("mcap_ros2")
    src = tmp_path / "imu_bag.mcap"
    ay = _ros2_imu_bag(src, tmp_path, jitter_s=3e-3)
    rc, out, err = _run("import", src, "--record", tmp_path / "stamp.mcap", "--map",
                        "ay=/imu:linear_acceleration.y", "--time", "header.stamp", "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["fs_hz"] == FS_IMU and res["samples"] == N_IMU
    assert res["source"]["time_column"] == "header.stamp"
    assert res["source"]["resampled"] == {"ay": False}
    got = open_recording(tmp_path / "stamp.mcap").stream("accel")["a0"][:, 1]
    assert np.array_equal(got, ay)  # the stamps are the grid: sample for sample
    assert _rms(got) == pytest.approx(A_IMU / np.sqrt(2), rel=1e-9)  # 370 whole periods
    # by log time (the jittered arrival) the same file is resampled and its RMS is wrong
    rc, out, err = _run("import", src, "--record", tmp_path / "log.mcap", "--map",
                        "ay=/imu:linear_acceleration.y", "--json")
    assert rc == 0, err
    assert json.loads(out)["source"]["resampled"] == {"ay": True}
    by_log = open_recording(tmp_path / "log.mcap").stream("accel")["a0"][:, 1]
    assert abs(_rms(by_log) / (A_IMU / np.sqrt(2)) - 1) > 0.02


def test_ros2_service_events_are_listed_as_such(tmp_path):
    pytest.importorskip("mcap_ros2")
    src = tmp_path / "imu_bag.mcap"
    _ros2_imu_bag(src, tmp_path, jitter_s=0.0)
    rc, out, err = _run("import", src, "--list", "--json")
    assert rc == 0, err
    chans = {c["name"]: c for c in json.loads(out)["channels"]}
    ev = chans["/add_two_ints/_service_event:"]
    assert ev["samples"] == 1
    assert ev["note"].startswith("service events of /add_two_ints"), ev
    assert "not a signal" in ev["note"] and "invalid" not in ev["note"]
    assert chans["/imu:linear_acceleration.y"]["samples"] == N_IMU
    rc, out, err = _run("import", src, "--list", "--time", "header.stamp", "--json")
    assert rc == 0, err
    notes = {c["name"]: c["note"] for c in json.loads(out)["channels"]}
    assert "timed by its field header.stamp" in notes["/imu:linear_acceleration.y"]


def test_time_field_that_is_not_a_time_is_refused(tmp_path):
    pytest.importorskip("mcap_ros2")
    src = tmp_path / "imu_bag.mcap"
    _ros2_imu_bag(src, tmp_path, jitter_s=0.0)
    out = tmp_path / "r.mcap"
    line = _refused("import", src, "--record", out, "--map", "ay=/imu:linear_acceleration.y",
                    "--time", "header.frame_id")
    assert "--time header.frame_id" in line and "not a time" in line
    line = _refused("import", src, "--record", out, "--map", "ay=/imu:linear_acceleration.y",
                    "--time", "header.nosuch")
    assert "/imu has no such field" in line
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# --unit against the unit a file stores: a phyphox "Acceleration without g" export

def _phyphox_csv(path, fs=500.0, seconds=20.0):
    """phyphox's CSV export (comma, every header cell quoted, units in parentheses)."""
    import csv

    n = int(fs * seconds)
    t = np.arange(n) / fs
    rng = np.random.default_rng(11)
    acc = 0.01 * rng.standard_normal((n, 3))
    with path.open("w", newline="") as f:
        w = csv.writer(f, quoting=csv.QUOTE_NONNUMERIC)
        w.writerow(["Time (s)", "Linear Acceleration x (m/s^2)",
                    "Linear Acceleration y (m/s^2)", "Linear Acceleration z (m/s^2)",
                    "Absolute acceleration (m/s^2)"])
        for i in range(n):
            w.writerow([float(f"{t[i]:.9E}"), *(float(f"{v:.9E}") for v in acc[i]),
                        float(f"{np.linalg.norm(acc[i]):.9E}")])
    return acc


def test_unit_that_contradicts_the_file_is_refused_or_overridden(tmp_path):
    src = tmp_path / "Raw Data.csv"
    acc = _phyphox_csv(src)
    out = tmp_path / "r.mcap"
    m = ["--map", "ay=Linear Acceleration y"]
    line = _refused("import", src, "--record", out, *m, "--unit", "ay=g")
    assert "--unit ay=g" in line and "m/s^2" in line and "--unit-override" in line, line
    assert not out.exists()
    # the same unit, spelled another way, is no contradiction
    rc, _, err = _run("import", src, "--record", out, *m, "--unit", "ay=m/s2")
    assert rc == 0, err
    rc, _, err = _run("import", src, "--record", out, *m, "--unit", "ay=g", "--unit-override",
                      "--force")
    assert rc == 0, err
    assert "ay: unit g given overrides the file's m/s^2" in err
    rec = open_recording(out)
    np.testing.assert_allclose(rec.stream("accel")["a0"][:, 1], acc[:, 1] * G, rtol=1e-8)
    src_cfg = rec.config["source"]
    assert src_cfg["unit_overrides"] == {"ay": "unit g given overrides the file's m/s^2"}
    assert src_cfg["units"] == {"ay": "g"} and src_cfg["file_units"] == {"ay": "m/s^2"}
    rc, stdout, err = _run("site", out, "--axis", "ay", "--json")
    assert rc == 0, err
    designs = json.loads(stdout)["designs"]
    assert designs and all("unit_override" in [w["code"] for w in d["warnings"]]
                           for d in designs), stdout
    rc, stdout, err = _run("site", out, "--axis", "ay")
    assert "unit g given overrides the file's m/s^2" in stdout + err


# ---------------------------------------------------------------------------------------------
# HDF5 as loggers and NWB write it: 2-D tables, rate attributes of other names, time datasets

def _accel(n, fs, seed=3):
    t = np.arange(n) / fs
    rng = np.random.default_rng(seed)
    return np.column_stack([0.02 * np.sin(2 * np.pi * 31.0 * t),
                            0.05 * np.sin(2 * np.pi * 87.0 * t) + 0.001 * rng.standard_normal(n),
                            G + 0.01 * np.cos(2 * np.pi * 12.0 * t)])


def _import_h5(src, tmp_path, *maps, extra=()):
    out = tmp_path / f"{src.stem}.mcap"
    rc, stdout, err = _run("import", src, "--record", out, *[f"--map={m}" for m in maps],
                           *extra, "--json")
    assert rc == 0, err
    return json.loads(stdout), open_recording(out).stream("accel")["a0"]


def test_hdf5_table_by_column_nwb_layout(tmp_path):
    """NWB's TimeSeries: /acquisition/<name>/data (N, 3), the rate on starting_time."""
    h5py = pytest.importorskip("h5py")
    fs, n = 500.0, 5000
    a = _accel(n, fs)
    src = tmp_path / "session.nwb.h5"
    with h5py.File(src, "w") as f:
        f.attrs["neurodata_type"] = "NWBFile"
        ts = f.create_group("acquisition/Accelerometer")
        ts.attrs["neurodata_type"] = "TimeSeries"
        d = ts.create_dataset("data", data=a, chunks=(1000, 3))
        d.attrs["unit"] = "m/s^2"
        d.attrs["conversion"] = 1.0
        st = ts.create_dataset("starting_time", data=0.0)
        st.attrs["rate"] = fs
        st.attrs["unit"] = "seconds"
    rc, out, err = _run("import", src, "--list", "--json")
    assert rc == 0, err
    listed = {c["name"]: c for c in json.loads(out)["channels"]}
    for j in range(3):
        c = listed[f"/acquisition/Accelerometer/data[:, {j}]"]
        assert c["samples"] == n and c["fs_hz"] == fs and c["unit"] == "m/s^2"
    res, a0 = _import_h5(src, tmp_path, "ax=acquisition/Accelerometer/data[:,0]",
                         "ay=/acquisition/Accelerometer/data[:, 1]",
                         "az=/acquisition/Accelerometer/data[:, 2]")
    assert res["fs_hz"] == fs and res["samples"] == n
    assert np.array_equal(a0[:, :3], a)


@pytest.mark.parametrize("attr,value", [("rate", 250.0), ("sample_rate", 250.0),
                                        ("delta", 1 / 250.0), ("increment", 1 / 250.0),
                                        ("wf_increment", 1 / 250.0), ("dt", 1 / 250.0)])
def test_hdf5_one_column_dataset_and_rate_attributes(tmp_path, attr, value):
    """An (N, 1) dataset (MATLAB's and pandas' column vectors) is one channel; its rate comes
    from any of the attributes loggers write."""
    h5py = pytest.importorskip("h5py")
    n = 2500
    a = _accel(n, 250.0)[:, 1:2]
    src = tmp_path / f"{attr}.h5"
    with h5py.File(src, "w") as f:
        ds = f.create_dataset("Untitled/ay", data=a)
        ds.attrs[attr] = value
        ds.attrs["unit_string"] = "m/s^2"
    rc, out, err = _run("import", src, "--list", "--json")
    assert rc == 0, err
    (c,) = json.loads(out)["channels"]
    assert c["name"] == "/Untitled/ay" and c["samples"] == n
    assert c["fs_hz"] == pytest.approx(250.0, rel=1e-12)
    res, a0 = _import_h5(src, tmp_path, "ay=/Untitled/ay")
    assert res["fs_hz"] == pytest.approx(250.0, rel=1e-12) and res["samples"] == n
    assert np.array_equal(a0[:, 1], a[:, 0])


def test_hdf5_timed_by_a_time_dataset(tmp_path):
    """A logger's group of datasets beside a time dataset in ms (no rate attribute)."""
    h5py = pytest.importorskip("h5py")
    fs, n = 1000.0, 4000
    a = _accel(n, fs)
    src = tmp_path / "logger.h5"
    with h5py.File(src, "w") as f:
        g = f.create_group("log")
        t = g.create_dataset("time", data=np.arange(n, dtype=np.int64))  # ms since start
        t.attrs["unit"] = "ms"
        for j, name in enumerate(("ax", "ay", "az")):
            g.create_dataset(name, data=a[:, j]).attrs["units"] = "m/s2"
    rc, out, err = _run("import", src, "--list", "--json")
    assert rc == 0, err
    listed = {c["name"]: c for c in json.loads(out)["channels"]}
    assert sorted(listed) == ["/log/ax", "/log/ay", "/log/az"]  # the time is no channel
    assert listed["/log/ay"]["note"] == "timed by dataset /log/time"
    res, a0 = _import_h5(src, tmp_path, "ay=log/ay", "az=log/az")
    assert res["fs_hz"] == fs and res["samples"] == n
    assert res["source"]["resampled"] == {"ay": False, "az": False}
    assert np.array_equal(a0[:, 1:3], a[:, 1:3])


# ---------------------------------------------------------------------------------------------
# CSV as phone apps and spreadsheets export it

def _r(v) -> str:
    """The shortest text that reads back to the same float64."""
    return repr(float(v))


def _sensor_logger_csv(path, fs=100.0, n=3000, t0_ns=1_698_765_432_123_456_789):
    """Sensor Logger's Accelerometer.csv: time (ns since 1970), seconds_elapsed, z, y, x."""
    import csv

    k = np.arange(n)
    t_ns = t0_ns + (k * round(1e9 / fs)).astype(np.int64)
    a = _accel(n, fs)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "seconds_elapsed", "z", "y", "x"])
        for i in range(n):
            w.writerow([int(t_ns[i]), _r(k[i] / fs), _r(a[i, 2]), _r(a[i, 1]), _r(a[i, 0])])
    return a


def test_sensor_logger_time_in_ns_since_1970(tmp_path):
    src = tmp_path / "Accelerometer.csv"
    a = _sensor_logger_csv(src)
    rc, out, err = _run("import", src, "--list", "--json")
    assert rc == 0, err
    notes = {c["name"]: c["note"] for c in json.loads(out)["channels"]}
    assert notes["y"] == "timed by column 'time' (nanoseconds since 1970)"
    rec_path = tmp_path / "sl.mcap"
    rc, out, err = _run("import", src, "--record", rec_path, "--map", "ay=y", "--map", "az=z",
                        "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["fs_hz"] == 100.0 and res["samples"] == 3000  # (was 1.2e8 s at 1e-7 Hz)
    said = [n for n in res["notes"] if n.startswith("time column 'time'")]
    assert said == ["time column 'time': nanoseconds since 1970-01-01 (the epoch), from "
                    "2023-10-31T15:17:12Z; times are counted from that first sample"]
    assert res["source"]["time_origin"] == "2023-10-31T15:17:12Z"
    acc = open_recording(rec_path).stream("accel")
    assert np.array_equal(acc["a0"][:, 1], a[:, 1]) and np.array_equal(acc["a0"][:, 2], a[:, 2])
    assert acc["t_ns"][0] == 0 and np.all(np.diff(acc["t_ns"]) == 10_000_000)
    rc, out, err = _run("info", rec_path)
    assert rc == 0, err


@pytest.mark.parametrize("header,stamp", [
    ("timestamp", lambda ns: np.datetime_as_string(ns.astype("datetime64[ns]"), unit="ns")
     .astype(str) + "Z"),
    ("Time", lambda ns: np.char.replace(np.datetime_as_string(
        ns.astype("datetime64[ns]"), unit="ms").astype(str), "T", " ")),
    ("time [ms]", lambda ns: (ns // 1_000_000).astype(str)),
    ("time_s", lambda ns: np.char.mod("%.3f", ns / 1e9)),
], ids=["iso-ns-Z", "iso-space-ms", "epoch-ms", "epoch-s"])
@pytest.mark.parametrize("comment", [False, True], ids=["", "comment"])
def test_epoch_and_iso_time_columns(tmp_path, header, stamp, comment):
    """Each clock reads the same by pyarrow's reader and, where a comment line makes the block
    go line by line, by the line reader."""
    import csv

    fs, n = 50.0, 1000
    ns = 1_709_633_730_000_000_000 + np.arange(n, dtype=np.int64) * 20_000_000
    ay = _accel(n, fs)[:, 1]
    src = tmp_path / "log.csv"
    cells = stamp(ns)
    with src.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow([header, "ay"])
        w.writerows(zip(cells[:500], map(_r, ay[:500])))
        if comment:
            f.write("# the logger paused its upload here\n")
        w.writerows(zip(cells[500:], map(_r, ay[500:])))
    rc, out, err = _run("import", src, "--record", tmp_path / "r.mcap", "--map", "ay=ay",
                        "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["fs_hz"] == fs and res["samples"] == n
    assert any(m.startswith(f"time column {header.split(' [')[0]!r}: ")
               for m in res["notes"]), res["notes"]
    assert res["source"]["time_origin"].startswith("2024-03-05")
    acc = open_recording(tmp_path / "r.mcap").stream("accel")
    assert np.array_equal(acc["a0"][:, 1], ay) and acc["t_ns"][0] == 0


def test_excel_sep_line_decimal_commas_and_an_empty_cell(tmp_path):
    """Excel's CSV in a German locale: a first line sep=;, CR LF, decimal commas."""
    fs, n = 200.0, 2000
    a = _accel(n, fs)
    lines = ["sep=;", "Zeit [s];ax [m/s2];ay [m/s2]"]
    lines += [f"{_r(k / fs)};{_r(a[k, 0])};{_r(a[k, 1])}".replace(".", ",") for k in range(n)]
    src = tmp_path / "Mappe1.csv"
    src.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    rc, out, err = _run("import", src, "--record", tmp_path / "x.mcap", "--map", "ax=ax",
                        "--map", "ay=ay", "--time", "Zeit", "--json")
    assert rc == 0, err
    assert json.loads(out)["fs_hz"] == fs
    acc = open_recording(tmp_path / "x.mcap").stream("accel")
    assert np.array_equal(acc["a0"][:, :2], a[:, :2])
    lines[1500] = lines[1500].rsplit(";", 1)[0] + ";"  # line 1501: its ay cell left empty
    src.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    line = _refused("import", src, "--record", tmp_path / "y.mcap", "--map", "ay=ay",
                    "--time", "Zeit")
    assert line.endswith("line 1501, column 3 ('ay'): an empty cell"), line


def test_csv_blocks_agree_with_numpy_and_name_lines_past_a_block(tmp_path):
    """A file of several parse blocks (~8 MB each) reads to the numbers numpy.loadtxt reads;
    a comment line and a bad cell deep in it are found at their file line numbers."""
    rng = np.random.default_rng(8)
    n = 260_000
    x = rng.standard_normal((n, 4)) * 10.0 ** rng.integers(-6, 3, (n, 4))
    t = np.arange(n) / 1000.0
    body = io.StringIO()
    np.savetxt(body, np.column_stack([t, x]), delimiter=",", fmt="%.17g")
    rows = body.getvalue().splitlines()
    src = tmp_path / "big.csv"
    head = "time_s,ax,ay,az,rx\n"
    src.write_text(head + "\n".join(rows) + "\n")
    assert src.stat().st_size > 2 * (1 << 23)
    ref = np.loadtxt(src, delimiter=",", skiprows=1)
    out = tmp_path / "big.mcap"
    rc, _, err = _run("import", src, "--record", out, "--map", "ax=ax", "--map", "ay=ay",
                      "--map", "az=az", "--map", "rx=rx")
    assert rc == 0, err
    a0 = open_recording(out).stream("accel")["a0"]
    assert np.array_equal(a0[:, :4], ref[:, 1:5])
    rows[200_000] = "# a note the logger wrote"
    bad = 230_000
    cells = rows[bad].split(",")
    cells[2] = "1.2.3"
    rows[bad] = ",".join(cells)
    src.write_text(head + "\n".join(rows) + "\n")
    line = _refused("import", src, "--record", tmp_path / "bad.mcap", "--map", "ay=ay")
    assert line.endswith(f"line {bad + 2}, column 3 ('ay'): '1.2.3' is not a number"), line


def test_csv_without_pyarrow_reads_the_same(tmp_path):
    """Without pyarrow (CSV needs no extra) every block is read line by line, to the same
    recording: a real process in which ``import pyarrow`` fails."""
    import subprocess
    import sys

    src = tmp_path / "Accelerometer.csv"
    _sensor_logger_csv(src, n=1500)
    runs = {}
    for arrow in (True, False):
        out = tmp_path / f"arrow{arrow}.mcap"
        code = ("import sys\n"
                + ("" if arrow else "sys.modules['pyarrow'] = None\n")
                + "from vmeter.cli import main\n"
                f"rc = main(['import', {str(src)!r}, '--record', {str(out)!r}, '--map', 'ay=y'])\n"
                "assert ('pyarrow' in sys.modules and sys.modules['pyarrow'] is not None) == "
                f"{arrow}\n"
                "sys.exit(rc)\n")
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 0, p.stderr
        assert "nanoseconds since 1970-01-01" in p.stderr
        acc = open_recording(out).stream("accel")
        runs[arrow] = (acc["t_ns"], acc["a0"])
    assert np.array_equal(runs[True][0], runs[False][0])
    assert np.array_equal(runs[True][1], runs[False][1])


def test_stamps_logged_out_of_order_fall_in_place(tmp_path):
    """A 1 kHz IMU whose messages are logged 0-5 ms late (so out of stamp order), over more
    than two reader blocks: timed by their stamps they import in stamp order, sample for
    sample."""
    from mcap.writer import Writer

    fs, n = 1000.0, 140_000
    k = np.arange(n)
    stamp_ns = 1_735_000_000_000_000_000 + k * 1_000_000
    late = np.random.default_rng(9).integers(0, 5_000_000, n)
    ay = 0.01 * np.sin(2 * np.pi * 87.0 * k / fs) + 1e-4 * np.cos(k)
    order = np.argsort(stamp_ns + late, kind="stable")  # the order they were logged in
    assert (np.diff(stamp_ns[order]) < 0).sum() > 1000
    src = tmp_path / "late.mcap"
    with src.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("Imu", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/imu", "json", sid)
        for i in order:
            s = int(stamp_ns[i])
            w.add_message(cid, s + int(late[i]), json.dumps(
                {"header": {"stamp": {"sec": s // 10**9, "nanosec": s % 10**9}},
                 "linear_acceleration": {"y": float(ay[i])}}).encode(), s + int(late[i]))
        w.finish()
    out = tmp_path / "r.mcap"
    rc, stdout, err = _run("import", src, "--record", out, "--map",
                           "ay=/imu:linear_acceleration.y", "--time", "header.stamp", "--json")
    assert rc == 0, err
    res = json.loads(stdout)
    assert res["fs_hz"] == fs and res["samples"] == n
    acc = open_recording(out).stream("accel")
    assert np.array_equal(acc["a0"][:, 1], ay)
    assert np.array_equal(acc["t_ns"], k * 1_000_000)
