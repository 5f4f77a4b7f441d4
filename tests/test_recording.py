"""MCAP recordings: round trip, independent decoders (protobuf + mcap, Rerun), truncation, errors."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.writer import Writer

from vmeter.cli import main as cli_main
from vmeter.errors import RecordingError
from vmeter.instrument.block import MeterEvent, synthetic_blocks
from vmeter.io import (
    Recorder,
    RecoveredRecordingWarning,
    default_recording_path,
    info,
    open_recording,
    schema,
)

CONFIG = {"design": {"tube": {"od_m": 0.7e-3, "wall_m": 1e-4}, "name": "défaut"},
          "fs_hz": 10_000.0, "list": [1, 2.5, None, True], "n_modes": np.int64(12)}
DESIGN = '[tube]\nod_m = 0.0007  # "quoted" ü\n'


def _blocks():
    """Synthetic blocks plus one with no output samples, special floats and several events."""
    blocks = synthetic_blocks(n_blocks=5, n=1000)
    last = blocks[-1]
    t0 = last.t0_ns + last.n_samples * last.dt_ns
    s1 = np.array([-0.0, np.nan, np.inf, -np.inf, 5e-324, 1.0, -1.0, 0.0])
    n = s1.size
    special = dataclasses.replace(
        last, seq=5, t0_ns=t0, s1_m=s1, s2_m=s1[::-1].copy(), m_act_nm=np.zeros(n),
        a0=np.arange(6.0 * n).reshape(n, 6) - 7.0, flow_true_kg_s=np.full(n, -0.0),
        out_t0_ns=t0 + 1234, drive_freq_hz=np.empty(0), drive_gain_nm=np.empty(0),
        locked=np.empty(0, bool), y_act=np.empty(0, complex), y_cor=np.empty(0, complex),
        dphi_rad=np.empty(0), flow_reading_kg_s=np.empty(0), z_modal=np.empty((0, 12)),
        density_kg_m3=np.empty(0),
        events=(MeterEvent(t0, "lock_lost", "phase error > 0.5 rad"),
                MeterEvent(t0 + 100, "lock_acquired"), MeterEvent(t0 + 200, "fluid_change", "ü")))
    # a block with a locked=False sample and -0.0 in the phasors
    b3 = blocks[3]
    locked = b3.locked.copy()
    locked[::3] = False
    y_act = b3.y_act.copy()
    y_act[0] = complex(-0.0, -0.0)
    blocks[3] = dataclasses.replace(b3, locked=locked, y_act=y_act)
    return blocks + [special]


def _record(path, blocks, **kw):
    kw.setdefault("config", CONFIG)
    kw.setdefault("design_toml", DESIGN)
    kw.setdefault("seed", 42)
    kw.setdefault("command", "vmeter run --seed 42")
    with Recorder(path, **kw) as rec:
        for b in blocks:
            rec.write(b)
    return path


def _same_array(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _assert_same_block(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert _same_array(x, y), f.name
        else:
            assert x == y, f.name


@pytest.fixture(scope="module")
def blocks():
    return _blocks()


@pytest.fixture(scope="module")
def rec_path(tmp_path_factory, blocks):
    return _record(tmp_path_factory.mktemp("rec") / "run.mcap", blocks)


# --- round trip ---------------------------------------------------------------------------------

def test_round_trip_bit_for_bit(rec_path, blocks):
    before = rec_path.read_bytes()
    rec = open_recording(rec_path)
    assert rec.complete and rec.recovered_note is None
    got = list(rec.blocks())
    assert len(got) == len(blocks)
    for a, b in zip(blocks, got):
        _assert_same_block(a, b)
    assert rec.config == json.loads(json.dumps({**CONFIG, "n_modes": 12}))
    assert rec.design_toml == DESIGN
    assert rec.seed == 42 and rec.command == "vmeter run --seed 42"
    from vmeter import __version__
    assert rec.version == __version__
    assert rec_path.read_bytes() == before  # reading never changes the file


def test_streams_concatenate_blocks(rec_path, blocks):
    rec = open_recording(rec_path)
    s = rec.stream("sensors")
    assert _same_array(s["s1_m"], np.concatenate([b.s1_m for b in blocks]))
    assert _same_array(s["t_ns"], np.concatenate([b.t_ns() for b in blocks]))
    assert _same_array(rec.stream("/casing/accel")["a0"], np.concatenate([b.a0 for b in blocks]))
    d = rec.stream("demod")
    assert _same_array(d["y_act"], np.concatenate([b.y_act for b in blocks]))
    assert _same_array(d["t_ns"], np.concatenate([b.out_t_ns() for b in blocks]))
    z = rec.stream("modal")["z_modal"]
    assert _same_array(z, np.concatenate([b.z_modal for b in blocks[:-1]]))
    ev = rec.stream("events")
    want = [(b.seq, e) for b in blocks for e in b.events]
    assert list(ev["kind"]) == [e.kind for _, e in want]
    assert list(ev["seq"]) == [s for s, _ in want]
    assert list(ev["t_ns"]) == [e.t_ns for _, e in want]
    t, a0, fs = rec.acceleration()
    assert fs == 10_000.0 and a0.shape == (t.size, 6)


def test_topics_counts_and_rates(rec_path, blocks):
    tops = open_recording(rec_path).topics()
    assert set(tops) == {s.topic for s in schema.STREAMS.values()}
    n = sum(b.n_samples for b in blocks)
    m = sum(b.n_out for b in blocks)
    assert tops["/meter/sensors"]["samples"] == n and tops["/meter/sensors"]["messages"] == 6
    assert tops["/meter/reading"]["samples"] == m
    assert tops["/meter/sensors"]["rate_hz"] == 10_000.0
    assert tops["/meter/demod"]["rate_hz"] == 100.0
    assert tops["/meter/events"]["samples"] == 4
    assert tops["/casing/accel"]["t1_ns"] == blocks[-1].t_ns()[-1]


# --- independent decoders -----------------------------------------------------------------------

def _message_classes(schema_data: bytes):
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return lambda name: message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_independent_protobuf_reader(rec_path, blocks):
    """Decode with mcap's own reader and protobuf classes built from the file's schemas only."""
    seen = {}
    with open(rec_path, "rb") as f:
        reader = make_reader(f)
        for sch, ch, msg in reader.iter_messages():
            assert sch.encoding == "protobuf" and ch.message_encoding == "protobuf"
            cls = _message_classes(sch.data)(sch.name)
            seen.setdefault(ch.topic, []).append(cls.FromString(msg.data))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        att = {a.name: a for a in reader.iter_attachments()}
    assert json.loads(meta["vmeter"]["config_json"])["design"]["name"] == "défaut"
    assert att["design.toml"].data.decode() == DESIGN
    assert att["design.toml"].media_type == "application/toml"
    sensors = seen["/meter/sensors"]
    assert [m.seq for m in sensors] == [b.seq for b in blocks]
    for m, b in zip(sensors, blocks):
        assert m.t0_ns == b.t0_ns and m.dt_ns == b.dt_ns
        assert _same_array(np.array(m.s1_m), b.s1_m) and _same_array(np.array(m.s2_m), b.s2_m)
    for m, b in zip(seen["/casing/accel"], blocks):
        assert _same_array(np.array(m.rz_rad_s2), b.a0[:, 5])
    for m, b in zip(seen["/meter/drive_status"], blocks):
        assert list(m.locked) == list(b.locked)
    for m, b in zip(seen["/meter/demod"], blocks):
        assert _same_array(np.array(m.y_act_im_m), b.y_act.imag)
    for m, b in zip(seen["/meter/modal"], blocks):
        assert m.n_modes == 12
        assert _same_array(np.array(m.z_modal).reshape(-1, 12), b.z_modal)
    ev = seen["/meter/events"]
    assert [(e.t_ns, e.kind, e.detail) for e in ev] == [
        (e.t_ns, e.kind, e.detail) for b in blocks for e in b.events]


def test_codec_matches_protobuf_library():
    """Our encoder's bytes parse with protobuf; protobuf's bytes decode with our decoder."""
    rng = np.random.default_rng(1)
    spec = schema.STREAMS["modal"]
    cls = _message_classes(schema.schema_bytes())(spec.schema_name)
    z = rng.standard_normal(36)
    ours = b"".join(schema.encode(spec, {"seq": 2**40, "t0_ns": -5, "dt_ns": 100, "n_modes": 3,
                                         "z_modal": z}))
    m = cls.FromString(ours)
    assert (m.seq, m.t0_ns, m.dt_ns, m.n_modes) == (2**40, -5, 100, 3)
    assert _same_array(np.array(m.z_modal), z)
    theirs = cls(seq=7, t0_ns=-(2**62), dt_ns=0, n_modes=3, z_modal=list(z)).SerializeToString()
    d = schema.decode(spec, theirs)
    assert (d["seq"], d["t0_ns"], d["dt_ns"], d["n_modes"]) == (7, -(2**62), 0, 3)
    assert _same_array(d["z_modal"], z)
    ev = schema.STREAMS["events"]
    e = _message_classes(schema.schema_bytes())(ev.schema_name)(seq=1, t_ns=9, kind="saturation",
                                                                detail="s1 ✓")
    assert schema.decode(ev, e.SerializeToString())["detail"] == "s1 ✓"
    with pytest.raises(schema.DecodeError):
        schema.decode(spec, ours[:-3])


def test_rerun_opens_the_file(rec_path, blocks, tmp_path):
    import rerun.chunk as rc

    rows = []
    for chunk in rc.McapReader(rec_path, decoders=["protobuf"]).stream():
        if chunk.entity_path == "/meter/sensors" and not chunk.is_static:
            rb = chunk.to_record_batch()
            rows += [x for row in rb.column("vmeter.SensorBlock:message").to_pylist() for x in row]
    assert [r["seq"] for r in rows] == [b.seq for b in blocks]
    for r, b in zip(rows, blocks):
        assert _same_array(np.array(r["s1_m"], dtype=float), b.s1_m)

    exe = Path(sys.executable).with_name("rerun")
    rrd = tmp_path / "run.rrd"
    subprocess.run([str(exe), "mcap", "convert", str(rec_path), "-o", str(rrd)], check=True,
                   capture_output=True, timeout=120)
    paths = {c.entity_path for c in rc.RrdReader(rrd).stream()}
    # the optional compensation topics have no messages in a run without compensation
    assert {s.topic for s in schema.STREAMS.values() if s.stream not in schema.COMPENSATION} <= paths


# --- truncated files ----------------------------------------------------------------------------

def test_truncated_files_read_up_to_last_complete_chunk(tmp_path):
    blocks = synthetic_blocks(n_blocks=6, n=1000)  # 0.1 s per block
    path = _record(tmp_path / "full.mcap", blocks, flush_data_s=0.1)  # one chunk per block
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    assert len(chunks) == len(blocks)
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    first = chunks[0].chunk_start_offset
    cuts = [first, first + 40, ends[0] - 1, ends[0], ends[0] + 5, ends[2] + 3,
            (ends[3] + ends[4]) // 2, ends[-1] + 2, len(data) - 1, len(data) - 30]
    for cut in cuts:
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        # a chunk counts once its record is whole (its message indexes may be cut)
        n_ok = sum(c.chunk_start_offset + c.chunk_length <= cut for c in chunks)
        if not n_ok:  # the schemas and channels are in the first chunk
            with warnings.catch_warnings(), pytest.raises(
                    RecordingError, match="no vmeter topics .empty or truncated before any data"):
                warnings.simplefilter("ignore")
                open_recording(p)
            continue
        with pytest.warns(RecoveredRecordingWarning, match=r"recovered \d+\.\d{3} s of data, "
                                                           r"\d+ messages"):
            rec = open_recording(p)
        assert not rec.complete
        got = list(rec.blocks())
        assert len(got) == n_ok, cut
        for a, b in zip(blocks, got):
            _assert_same_block(a, b)
        assert math.isclose(rec.duration_s(), 0.1 * n_ok)
        assert f"{0.1 * n_ok:.3f} s" in rec.recovered_note
        assert rec.config["fs_hz"] == 10_000.0 and rec.design_toml == DESIGN
        assert p.read_bytes() == data[:cut]
    # cut inside the header: no channels at all
    p = tmp_path / "head.mcap"
    p.write_bytes(data[:30])
    with warnings.catch_warnings(), pytest.raises(RecordingError, match="no vmeter topics"):
        warnings.simplefilter("ignore")
        open_recording(p)


def test_wall_clock_flush_without_further_writes(tmp_path):
    """A chunk is written after flush_interval_s even when the meter stops calling write."""
    path = tmp_path / "slow.mcap"
    blocks = synthetic_blocks(n_blocks=2, n=1000)
    rec = Recorder(path, config={}, design_toml=None, seed=None, flush_interval_s=0.2,
                   flush_data_s=100.0)
    try:
        rec.write(blocks[0])
        snap = tmp_path / "snap.mcap"
        deadline = time.monotonic() + 10
        got = 0
        while time.monotonic() < deadline and got == 0:
            time.sleep(0.1)
            shutil.copy(path, snap)  # what a kill now would leave
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecoveredRecordingWarning)
                try:
                    got = len(list(open_recording(snap).blocks()))
                except RecordingError as exc:  # before the first chunk: no topics yet
                    assert "truncated before any data" in str(exc)
        assert got == 1
    finally:
        rec.close()
    r = open_recording(path)
    assert r.complete and r.seed is None and r.design_toml is None


# --- bad input ----------------------------------------------------------------------------------

def _foreign(path, topic="/camera", schema_name="foo.Bar", encoding="protobuf", data=b"",
             msg=b"\x08\x01"):
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(schema_name, encoding, data)
        cid = w.register_channel(topic, encoding, sid)
        w.add_message(cid, log_time=1, data=msg, publish_time=1)
        w.finish()
    return path


def test_bad_files_raise_one_line_errors(tmp_path, rec_path):
    cases = {}
    cases["missing"] = (tmp_path / "nope.mcap", "no such file")
    (tmp_path / "empty.mcap").write_bytes(b"")
    cases["empty"] = (tmp_path / "empty.mcap", "empty")
    (tmp_path / "garbage.mcap").write_bytes(b"not an mcap file at all\n" * 10)
    cases["garbage"] = (tmp_path / "garbage.mcap", "not an MCAP file")
    cases["folder"] = (tmp_path, "not a regular file")
    cases["foreign"] = (_foreign(tmp_path / "foreign.mcap"), r"not a vmeter recording.*/camera")
    cases["wrong schema name"] = (
        _foreign(tmp_path / "ws.mcap", topic="/meter/sensors", data=schema.schema_bytes()),
        r"/meter/sensors has schema 'foo.Bar'")
    cases["json encoding"] = (
        _foreign(tmp_path / "js.mcap", topic="/meter/sensors", schema_name="vmeter.SensorBlock",
                 encoding="jsonschema", data=b"{}"), "expected vmeter.SensorBlock")
    fds = schema.file_descriptor_set()
    msg = next(m for m in fds.file[0].message_type if m.name == "SensorBlock")
    msg.field[3].type = descriptor_pb2.FieldDescriptorProto.TYPE_FLOAT
    cases["changed field"] = (
        _foreign(tmp_path / "cf.mcap", topic="/meter/sensors", schema_name="vmeter.SensorBlock",
                 data=fds.SerializeToString()), "field 's1_m' of vmeter.SensorBlock differs")
    for name, (path, match) in cases.items():
        with pytest.raises(RecordingError, match=match) as exc:
            open_recording(path)
        assert "\n" not in str(exc.value), name
    # a message that does not parse with its schema
    bad = _foreign(tmp_path / "bm.mcap", topic="/meter/sensors",
                   schema_name="vmeter.SensorBlock", data=schema.schema_bytes(), msg=b"\x22\x09ab")
    with pytest.raises(RecordingError, match="does not decode"):
        open_recording(bad).stream("sensors")
    with pytest.raises(RecordingError, match="unknown stream"):
        open_recording(rec_path).stream("nonsense")


def test_missing_topics(tmp_path):
    """A file with only casing acceleration: acceleration() works, the rest says what's missing."""
    path = tmp_path / "accel.mcap"
    spec = schema.STREAMS["accel"]
    a0 = np.random.default_rng(3).standard_normal((500, 6))
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(spec.schema_name, "protobuf", schema.schema_bytes())
        cid = w.register_channel(spec.topic, "protobuf", sid)
        for k in range(2):
            vals = {"seq": k, "t0_ns": k * 250 * 200_000, "dt_ns": 200_000}
            vals.update({name: a0[k * 250:(k + 1) * 250, i] for i, (name, _) in
                         enumerate(spec.fields[3:])})
            w.add_message(cid, log_time=vals["t0_ns"], data=b"".join(schema.encode(spec, vals)),
                          publish_time=0)
        w.finish()
    rec = open_recording(path)
    t, got, fs = rec.acceleration()
    assert fs == 5000.0 and _same_array(got, a0)
    assert _same_array(t, np.arange(500) * 200_000)
    with pytest.raises(RecordingError, match="has no topic /meter/sensors"):
        rec.stream("sensors")
    with pytest.raises(RecordingError, match="has no topic"):
        list(rec.blocks())
    reading_only = _foreign(tmp_path / "r.mcap", topic="/meter/reading",
                            schema_name="vmeter.ReadingBlock", data=schema.schema_bytes(), msg=b"")
    with pytest.raises(RecordingError, match="has no topic /casing/accel"):
        open_recording(reading_only).acceleration()


def test_recorder_never_overwrites(tmp_path, blocks):
    path = tmp_path / "a.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="exists"):
        Recorder(path, config={}, design_toml="", seed=0)
    assert path.read_bytes() == b"precious"
    _record(path, blocks[:2], force=True)
    assert len(list(open_recording(path).blocks())) == 2
    with pytest.raises(TypeError, match="not JSON"):
        Recorder(tmp_path / "b.mcap", config={"x": object()}, design_toml="", seed=0)
    assert not (tmp_path / "b.mcap").exists()
    with pytest.raises(ValueError, match="s2_m has shape"):
        with Recorder(tmp_path / "c.mcap", config={}, design_toml="", seed=0) as rec:
            rec.write(dataclasses.replace(blocks[0], s2_m=np.zeros(3)))
    assert open_recording(tmp_path / "c.mcap").complete  # closed cleanly by the with block


def test_default_recording_path(tmp_path, monkeypatch):
    monkeypatch.setenv("VMETER_RECORDINGS_DIR", str(tmp_path / "runs"))
    a, b = default_recording_path(), default_recording_path("sweep")
    assert a != b and a.parent == tmp_path / "runs" and a.suffix == ".mcap"
    assert b.name.startswith("sweep-") and not a.exists()
    with pytest.raises(ValueError):
        default_recording_path("../x")


# --- vmeter info --------------------------------------------------------------------------------

def test_info_cli_json_and_exit_codes(rec_path, blocks, tmp_path, capsys):
    assert cli_main(["info", str(rec_path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["complete"] is True
    assert math.isclose(d["duration_s"], sum(b.n_samples for b in blocks) * 1e-4)
    assert d["topics"]["/meter/sensors"]["samples"] == sum(b.n_samples for b in blocks)
    assert d["topics"]["/meter/events"]["messages"] == 4
    assert d == json.loads(json.dumps(info(rec_path)))

    assert cli_main(["info", str(rec_path)]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "/casing/accel" in out

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(rec_path.read_bytes()[:-100])
    assert cli_main(["info", str(cut), "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["complete"] is False
    assert "warning" in cap.err and "recovered" in cap.err

    garbage = tmp_path / "g.mcap"
    garbage.write_bytes(b"\x00" * 100)
    assert cli_main(["info", str(garbage)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an MCAP file" in err


def test_info_cli_subprocess(rec_path):
    exe = Path(sys.executable).with_name("vmeter")
    ok = subprocess.run([str(exe), "info", str(rec_path), "--json"], capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["topics"]["/meter/reading"]["messages"] == 6
    bad = subprocess.run([str(exe), "info", str(rec_path) + ".missing"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().count("\n") == 0


def test_bench_reports_medians(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    try:
        from bench_recording import bench_read_write
    finally:
        sys.path.pop(0)
    r = bench_read_write(data_s=0.2, block_samples=500, repeats=1, folder=tmp_path)
    assert r["samples"] == 2000 and r["write_samples_per_s"] > 0 and r["read_samples_per_s"] > 0


def test_bench_raw_sink_writes_the_four_streams(tmp_path):
    """The recording floor of tools/bench (RawSink) writes what it says, and no less: per block
    s1, s2, M_act and the moving casing axis as float64, padded to 4 KiB, read back here by
    numpy and compared with the blocks of the same run kept by a plain list sink."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    try:
        from bench_recording import RawSink
    finally:
        sys.path.pop(0)
    from vmeter.frequency import transfer
    from vmeter.instrument import MeterConfig, VirtualMeter, run_meter
    from vmeter.instrument.simulation import PsdCasing
    from vmeter.model import default_design

    class Keep:
        def __init__(self):
            self.blocks = []

        def write(self, b):
            self.blocks.append(b)

        def close(self):
            pass

    d = default_design()
    meter = VirtualMeter(d, MeterConfig(seed=3))
    f, p = transfer.flat_psd(0.1)
    keep, raw = Keep(), RawSink(tmp_path / "x.raw")
    run_meter(meter, 0.75, flow_kg_s=1e-4, casing=PsdCasing(f, p, meter.fs_hz, seed=3),
              sinks=(keep, raw), chunk_s=0.3, progress=False)
    raw.close()
    assert raw.mode in ("direct", "page cache")
    got = np.fromfile(tmp_path / "x.raw", "<f8")
    off = 0
    for b in keep.blocks:
        n = b.n_samples
        c = b.casing_chunk()
        assert len(c.axes) >= 1
        want = np.concatenate([b.s1_m, b.s2_m, b.m_act_nm, c.values[:, 0]])
        np.testing.assert_array_equal(got[off:off + 4 * n], want)
        off += -(-4 * n * 8 // 4096) * 4096 // 8
    assert off == got.size and len(keep.blocks) == 3


def _by_topic(path):
    """Message bytes per topic, read by the mcap package's own reader."""
    out: dict = {}
    with open(path, "rb") as f:
        for _sch, ch, msg in make_reader(f).iter_messages():
            out.setdefault(ch.topic, []).append(bytes(msg.data))
    return out


def test_write_stream_gives_the_messages_of_write(tmp_path, blocks):
    """write_stream with the schema's field names, spelled out here from the block attributes,
    writes byte for byte the messages write(block) writes."""
    a = _record(tmp_path / "a.mcap", blocks)
    with Recorder(tmp_path / "b.mcap", config=CONFIG, design_toml=DESIGN, seed=42) as rec:
        for b in blocks:
            full = {"seq": b.seq, "t0_ns": b.t0_ns, "dt_ns": b.dt_ns}
            out = {"seq": b.seq, "t0_ns": b.out_t0_ns, "dt_ns": b.out_dt_ns}
            rec.write_stream("sensors", **full, s1_m=b.s1_m, s2_m=b.s2_m)
            rec.write_stream("drive", **full, m_act_nm=b.m_act_nm)
            rec.write_stream("drive_status", **out, drive_freq_hz=b.drive_freq_hz,
                             drive_gain_nm=b.drive_gain_nm, locked=b.locked)
            rec.write_stream("accel", **full, ax_m_s2=b.a0[:, 0], ay_m_s2=b.a0[:, 1],
                             az_m_s2=b.a0[:, 2], rx_rad_s2=b.a0[:, 3], ry_rad_s2=b.a0[:, 4],
                             rz_rad_s2=b.a0[:, 5])
            rec.write_stream("demod", **out, y_act_re_m=b.y_act.real, y_act_im_m=b.y_act.imag,
                             y_cor_re_m=b.y_cor.real, y_cor_im_m=b.y_cor.imag)
            rec.write_stream("reading", **out, dphi_rad=b.dphi_rad,
                             flow_reading_kg_s=b.flow_reading_kg_s)
            rec.write_stream("flow_true", **full, flow_true_kg_s=b.flow_true_kg_s)
            rec.write_stream("modal", **out, z_modal=b.z_modal)
            rec.write_stream("density", **out, density_kg_m3=b.density_kg_m3)
    ma, mb = _by_topic(a), _by_topic(tmp_path / "b.mcap")
    assert set(ma) - set(mb) == {"/meter/events"} and set(mb) < set(ma)
    for topic, msgs in mb.items():
        assert msgs == ma[topic], topic
    with pytest.raises(ValueError, match="missing field"):
        with Recorder(tmp_path / "c.mcap", config={}, design_toml=None, seed=None) as rec:
            rec.write_stream("sensors", seq=0, t0_ns=0, dt_ns=100, s1_m=np.zeros(3))
    for bad, match in [(dict(dt_ns=0), "dt_ns > 0"), (dict(s2_m=np.zeros(4)), "unequal"),
                       (dict(bogus=1), "unknown field")]:
        kw = {"seq": 0, "t0_ns": 0, "dt_ns": 100, "s1_m": np.zeros(3), "s2_m": np.zeros(3),
              **bad}
        with Recorder(tmp_path / "d.mcap", config={}, design_toml=None, seed=None,
                      force=True) as rec:
            with pytest.raises(ValueError, match=match):
                rec.write_stream("sensors", **kw)
    with Recorder(tmp_path / "e.mcap", config={}, design_toml=None, seed=None) as rec:
        with pytest.raises(ValueError, match="event stream"):
            rec.write_stream("events", seq=0, t0_ns=0, dt_ns=1)


def test_partial_recording_from_write_stream(tmp_path, capsys):
    """Only /meter/sensors and /casing/accel: the reader, info and iter_stream say so."""
    rng = np.random.default_rng(7)
    n, dt = 2500, 100_000
    s = rng.standard_normal((n, 2))
    a = rng.standard_normal((n, 6))
    path = tmp_path / "lab.mcap"
    with Recorder(path, config={"import": True}, design_toml=None, seed=None, streams=(),
                  flush_data_s=0.05) as rec:
        for k, i in enumerate(range(0, n, 700)):
            j = min(n, i + 700)
            rec.write_stream("sensors", seq=k, t0_ns=i * dt, dt_ns=dt, s1_m=s[i:j, 0],
                             s2_m=s[i:j, 1])
            rec.write_stream("accel", seq=k, t0_ns=i * dt, dt_ns=dt,
                             **{name: a[i:j, c] for c, (name, _) in
                                enumerate(schema.STREAMS["accel"].fields[3:])})
    assert set(_by_topic(path)) == {"/meter/sensors", "/casing/accel"}
    r = open_recording(path)
    assert r.complete and r.streams == ("sensors", "accel")
    assert r.has_stream("sensors") and r.has_stream("/casing/accel")
    assert not r.has_stream("reading") and not r.has_stream("events")
    with pytest.raises(RecordingError, match="unknown stream"):
        r.has_stream("nonsense")
    with pytest.raises(RecordingError, match="has no topic /meter/reading"):
        r.stream("reading")
    with pytest.raises(RecordingError, match="has no topic"):
        r.blocks()
    assert r.acceleration_rate_hz() == 10_000.0
    got = list(r.iter_acceleration(1000))
    assert [x[0].size for x in got] == [1000, 1000, 500]
    assert _same_array(np.concatenate([x[1] for x in got]), a)
    assert _same_array(np.concatenate([x[0] for x in got]), np.arange(n) * dt)
    parts = list(r.iter_stream("sensors", 999))
    assert [p["t_ns"].size for p in parts] == [999, 999, 502]
    assert _same_array(np.concatenate([p["s2_m"] for p in parts]), s[:, 1])
    assert [p["t_ns"].size for p in r.iter_stream("sensors")] == [700, 700, 700, 400]
    d = info(path)
    assert d["streams"] == ["sensors", "accel"] and "reading" in d["missing_streams"]
    assert set(d["topics"]) == {"/meter/sensors", "/casing/accel"}
    assert cli_main(["info", str(path)]) == 0
    assert "missing" in capsys.readouterr().out


def test_iter_stream_equals_stream(rec_path, blocks):
    """Blocks of any size concatenate to stream(); every stream, including events."""
    rec = open_recording(rec_path)
    for name in schema.STREAMS:
        whole = rec.stream(name)
        for bs in (None, 1, 333, 10**6):
            parts = list(rec.iter_stream(name, bs))
            if bs is not None:
                assert all(p["t_ns"].size == bs for p in parts[:-1])
            for key, v in whole.items():
                cat = np.concatenate([p[key] for p in parts]) if parts else v
                assert cat.shape == v.shape and (cat.dtype == object or _same_array(cat, v)), \
                    (name, bs, key)
    with pytest.raises(ValueError):
        rec.iter_stream("sensors", 0)


def test_iter_stream_blocks_own_their_memory(tmp_path):
    """Yielded arrays are new: none is a view into a decompressed chunk (which would keep the
    chunk, and with a long block of an output-rate stream many chunks, in memory)."""
    path = _record(tmp_path / "many.mcap", synthetic_blocks(n_blocks=30, n=500),
                   flush_data_s=0.05)  # a chunk per block
    rec = open_recording(path)
    assert rec.n_chunks == 30
    for name in schema.STREAMS:
        for bs in (None, 7, 10**6):
            for part in rec.iter_stream(name, bs):
                for key, v in part.items():
                    b = v
                    while isinstance(b, np.ndarray):
                        b = b.base
                    assert b is None, (name, bs, key, type(b))
    # memory: one long block of an output-rate stream spans every chunk; what waits for the
    # next message must not keep its decompressed chunk (traced peak well below all chunks)
    with open(path, "rb") as f:
        raw = sum(c.uncompressed_size for c in make_reader(f).get_summary().chunk_indexes)
    import tracemalloc

    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        for name in ("reading", "drive_status", "modal"):
            for _ in rec.iter_stream(name, 10**6):
                pass
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert peak < raw / 3, (peak, raw)


# --- damage: every byte untrusted ---------------------------------------------------------------

def _chunks(path):
    """(offset, length) of every Chunk record, from the mcap package's own index."""
    with open(path, "rb") as f:
        return sorted((c.chunk_start_offset, c.chunk_length)
                      for c in make_reader(f).get_summary().chunk_indexes)


def _open_warned(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = open_recording(path)
    notes = [str(w.message) for w in caught if issubclass(w.category, RecoveredRecordingWarning)]
    assert len(notes) == 1 and "\n" not in notes[0], notes
    return rec, notes[0]


def test_damage_is_set_aside_or_recovered(tmp_path, blocks):
    src = _record(tmp_path / "src.mcap", blocks, flush_data_s=0.1)  # a chunk per block
    data = src.read_bytes()
    chunks = _chunks(src)
    assert len(chunks) == len(blocks)

    def flipped(at):
        b = bytearray(data)
        b[at] ^= 0x20
        return bytes(b)

    # a flipped byte in the design attachment: its CRC fails, the design is set aside
    p = tmp_path / "att.mcap"
    p.write_bytes(flipped(data.index(b"quoted")))
    rec, note = _open_warned(p)
    assert rec.design_toml is None and "design.toml" in note and "CRC" in note
    assert len(list(rec.blocks())) == len(blocks) and rec.config["fs_hz"] == 10_000.0

    # a flipped byte in the configuration JSON: the metadata CRC fails, the metadata is set aside
    p = tmp_path / "meta.mcap"
    p.write_bytes(flipped(data.index(b'"fs_hz"') + 2))
    rec, note = _open_warned(p)
    assert rec.config == {} and rec.seed is None and "metadata" in note
    assert rec.design_toml == DESIGN

    # a flipped byte inside the third chunk: read up to the second (the chunk crc32)
    off, length = chunks[2]
    p = tmp_path / "chunk.mcap"
    p.write_bytes(flipped(off + length // 2))
    rec, note = _open_warned(p)
    got = list(rec.blocks())
    assert len(got) == 2 and "stopped at" in note and "2 complete chunks" in note
    for a, b in zip(blocks, got):
        _assert_same_block(a, b)

    # a chunk record duplicated in place: its repeated messages go back in time and are skipped
    off, length = chunks[1]
    p = tmp_path / "dup.mcap"
    p.write_bytes(data[:off + length] + data[off:])
    rec, note = _open_warned(p)
    assert "skipped" in note
    got = list(rec.blocks())
    assert [b.seq for b in got] == [b.seq for b in blocks]
    for a, b in zip(blocks, got):
        _assert_same_block(a, b)

    # an absurd uncompressed size in a chunk header: refused before anything is allocated
    off, _ = chunks[1]
    b = bytearray(data)
    b[off + 9 + 16:off + 9 + 24] = (1 << 50).to_bytes(8, "little")
    p = tmp_path / "size.mcap"
    p.write_bytes(bytes(b))
    rec, note = _open_warned(p)
    assert "limit" in note and len(list(rec.blocks())) == 1

    # a record length running past the end of the file: a truncated file
    b = bytearray(data)
    b[chunks[2][0] + 1:chunks[2][0] + 9] = (1 << 62).to_bytes(8, "little")
    p = tmp_path / "len.mcap"
    p.write_bytes(bytes(b))
    rec, note = _open_warned(p)
    assert "cut off" in note and len(list(rec.blocks())) == 2


def test_impossible_messages_are_refused(tmp_path):
    """Messages whose header or arrays cannot be right: one line each."""
    spec = schema.STREAMS["sensors"]
    cases = {
        "dt": ({"seq": 0, "t0_ns": 0, "dt_ns": 0, "s1_m": np.ones(3), "s2_m": np.ones(3)},
               "impossible times"),
        "negative dt": ({"seq": 0, "t0_ns": 5, "dt_ns": -100, "s1_m": np.ones(3),
                         "s2_m": np.ones(3)}, "impossible times"),
        "huge t0": ({"seq": 0, "t0_ns": 2**63 - 1, "dt_ns": 100, "s1_m": np.ones(3),
                     "s2_m": np.ones(3)}, "impossible times"),
        "lengths": ({"seq": 0, "t0_ns": 0, "dt_ns": 100, "s1_m": np.ones(3), "s2_m": np.ones(2)},
                    "different lengths"),
    }
    for name, (vals, match) in cases.items():
        p = _foreign(tmp_path / f"{name}.mcap", topic=spec.topic, schema_name=spec.schema_name,
                     data=schema.schema_bytes(), msg=b"".join(schema.encode(spec, vals)))
        with pytest.raises(RecordingError, match=match) as exc:
            open_recording(p)
        assert "\n" not in str(exc.value), name
    spec = schema.STREAMS["modal"]
    p = _foreign(tmp_path / "modal.mcap", topic=spec.topic, schema_name=spec.schema_name,
                 data=schema.schema_bytes(), msg=b"".join(schema.encode(spec, {
                     "seq": 0, "t0_ns": 0, "dt_ns": 100, "n_modes": 4, "z_modal": np.ones(6)})))
    with pytest.raises(RecordingError, match="not a multiple of n_modes"):
        open_recording(p)


@pytest.mark.parametrize("compression", ["zstd", "none", "lz4"])
def test_files_of_the_mcap_writer_read_complete(tmp_path, compression):
    """Files from the mcap package's own Writer (its chunk CRCs, summary, attachments, metadata)
    read back complete, with no warning, in each chunk compression."""
    from mcap.writer import CompressionType

    if compression == "lz4":
        pytest.importorskip("lz4")
    spec = schema.STREAMS["accel"]
    a0 = np.random.default_rng(1).standard_normal((1000, 6))
    path = tmp_path / "w.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType[compression.upper()], chunk_size=2000)
        w.start()
        sid = w.register_schema(spec.schema_name, "protobuf", schema.schema_bytes())
        cid = w.register_channel(spec.topic, "protobuf", sid)
        for k in range(4):
            vals = {"seq": k, "t0_ns": k * 250 * 200_000, "dt_ns": 200_000}
            vals.update({name: a0[k * 250:(k + 1) * 250, i]
                         for i, (name, _) in enumerate(spec.fields[3:])})
            w.add_message(cid, log_time=vals["t0_ns"], publish_time=0,
                          data=b"".join(schema.encode(spec, vals)))
        w.add_attachment(create_time=0, log_time=0, name="x.bin", media_type="a/b", data=b"1")
        w.add_metadata("other", {"a": "b"})
        w.finish()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = open_recording(path)
    assert rec.complete and rec.n_chunks == 4 and rec.config == {}
    assert _same_array(rec.stream("accel")["a0"], a0)


@pytest.mark.parametrize("compensate", ["off", "model"])
def test_compensation_topics_only_when_the_meter_compensates(tmp_path, compensate, capsys):
    path = tmp_path / "run.mcap"
    assert cli_main(["run", "--duration", "0.5", "--compensate", compensate,
                     "--record", str(path)]) == 0
    capsys.readouterr()
    with open(path, "rb") as f:  # the mcap project's reader
        summary = make_reader(f).get_summary()
    counts = summary.statistics.channel_message_counts
    topics = {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}
    comp = {t for t in topics if t.startswith("/meter/comp/")}
    if compensate == "off":
        assert not comp
    else:
        assert comp == {"/meter/comp/residual", "/meter/comp/filter"}
        assert all(topics[t] > 0 for t in comp)
    assert topics["/meter/sensors"] > 0
    rec = open_recording(path)
    assert rec.has_stream("comp_residual") == (compensate != "off")
