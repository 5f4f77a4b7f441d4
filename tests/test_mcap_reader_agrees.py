"""vmeter's hardened reader held to the mcap package's reader on sound files.

vmeter reads recordings with its own bounded parsers (:mod:`vmeter.io._mcap`, ``_scan``)
because mcap's readers stop at the first damaged record with errors of many kinds
(``docs/design/recording.md``, ``tools/fuzz_mcap_reader.py``).  On sound files the two must
agree: the same messages of the vmeter topics, in the same order, with the same log times,
sequence numbers and bytes; and every decoded array equal to what protobuf's own classes (via
``mcap-protobuf-support``'s decoder) give.  The files: recordings of the recorder in each chunk
compression, with events and compensation, an import written message by message, the shipped
recordings (written by earlier versions of the recorder: zstd chunks with frame checksums,
Schema and Channel records before the first chunk) and files of mcap's own Writer, chunked in
small chunks or not chunked at all, with a foreign topic between vmeter's.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory

from vmeter.instrument.block import CompensationBlock, MeterEvent, synthetic_blocks
from vmeter.io import Recorder, open_recording, schema

ROOT = Path(__file__).resolve().parents[1]


def _mcap_messages(path):
    """(topic, log_time, sequence, data) of the vmeter topics, by mcap's reader, file order."""
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.sequence, bytes(m.data))
                for _, ch, m in make_reader(f, validate_crcs=True).iter_messages(
                    log_time_order=False) if ch.topic in schema.BY_TOPIC]


def _check_agree(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a sound file: no recovery
        rec = open_recording(path)
    assert rec.complete
    ours = list(rec.raw_messages())
    theirs = _mcap_messages(path)
    assert ours == theirs
    assert len(ours) > 0
    # decoded: every array field of every message, by protobuf through mcap's decoder
    with open(path, "rb") as f:
        by_topic: dict[str, list] = {}
        for _, ch, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]
                                         ).iter_decoded_messages(topics=list(schema.BY_TOPIC),
                                                                 log_time_order=False):
            by_topic.setdefault(ch.topic, []).append(msg)
    for topic, msgs in by_topic.items():
        spec = schema.BY_TOPIC[topic]
        decoded = [schema.decode(spec, data) for t, _, _, data in ours if t == topic]
        assert len(decoded) == len(msgs)
        for d, m in zip(decoded, msgs):
            for name, kind in spec.fields:
                if name in schema.ADDED_FIELDS.get(spec.stream, ()) and not hasattr(m, name):
                    assert d[name].size == 0, (topic, name)  # a file from before the field
                    continue
                v = getattr(m, name)
                if kind == "double[]":
                    assert np.array_equal(np.array(list(v), np.float64).view(np.uint64),
                                          np.asarray(d[name]).view(np.uint64)), (topic, name)
                elif kind == "bool[]":
                    assert list(v) == d[name].tolist(), (topic, name)
                else:
                    assert v == d[name], (topic, name)
    return rec


def _blocks():
    """Blocks with events, compensation, an empty output, a missing density."""
    rng = np.random.default_rng(8)
    blocks = synthetic_blocks(n_blocks=5, n=800, decim=40, seed=9)
    b = blocks[1]
    blocks[1] = dataclasses.replace(
        b, density_kg_m3=None, events=(MeterEvent(b.t0_ns + 3, "lock_acquired", "ok ✓"),),
        comp=CompensationBlock(kind="model", s1_pred_m=rng.standard_normal(b.n_samples),
                               s2_pred_m=rng.standard_normal(b.n_samples),
                               y_cor_residual_m=rng.standard_normal(b.n_samples),
                               weights=rng.standard_normal((b.n_out, 4))))
    b = blocks[3]
    blocks[3] = dataclasses.replace(
        b, drive_freq_hz=np.empty(0), drive_gain_nm=np.empty(0), locked=np.empty(0, bool),
        y_act=np.empty(0, complex), y_cor=np.empty(0, complex), dphi_rad=np.empty(0),
        flow_reading_kg_s=np.empty(0), z_modal=np.empty((0, 12)), density_kg_m3=np.empty(0),
        events=(MeterEvent(b.t0_ns, "saturation", "s1"), MeterEvent(b.t0_ns + 9, "x", "")))
    return blocks


@pytest.mark.parametrize("compression", ["lz4", "zstd", ""])
def test_recorder_files(tmp_path, compression):
    path = tmp_path / "r.mcap"
    with Recorder(path, config={"a": 1}, design_toml="x = 1\n", seed=3, flush_data_s=0.05,
                  compression=compression) as rec:
        for b in _blocks():
            rec.write(b)
    r = _check_agree(path)
    assert r.n_chunks > 1


def test_imported_file(tmp_path):
    """Written message by message (:meth:`Recorder.write_stream`), only some topics."""
    rng = np.random.default_rng(2)
    path = tmp_path / "imp.mcap"
    with Recorder(path, config={}, design_toml=None, seed=None, streams=(),
                  flush_data_s=0.02) as rec:
        for k in range(6):
            a = rng.standard_normal((300, 6))
            rec.write_stream("accel", seq=k, t0_ns=k * 300 * 100_000, dt_ns=100_000,
                             **dict(zip(("ax_m_s2", "ay_m_s2", "az_m_s2", "rx_rad_s2",
                                         "ry_rad_s2", "rz_rad_s2"), a.T)))
            rec.write_stream("reading", seq=k, t0_ns=k * 300 * 100_000, dt_ns=1_000_000,
                             dphi_rad=rng.standard_normal(30),
                             flow_reading_kg_s=rng.standard_normal(30))
    _check_agree(path)


@pytest.mark.parametrize("name", ["table1-exp1.mcap", "sweep-35-100hz.mcap"])
def test_shipped_recordings(name):
    _check_agree(ROOT / "recordings" / name)


@pytest.mark.parametrize("chunking", [True, False])
def test_files_of_mcaps_writer(tmp_path, chunking):
    """Small chunks (several messages each, and messages split over chunks as the writer likes)
    or none; a foreign topic interleaved, which vmeter's reader leaves out."""
    rng = np.random.default_rng(5)
    path = tmp_path / "w.mcap"
    sensors, events = schema.STREAMS["sensors"], schema.STREAMS["events"]
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=3000, compression=CompressionType.LZ4, use_chunking=chunking)
        w.start()
        sid = w.register_schema(sensors.schema_name, "protobuf", schema.schema_bytes())
        cid = w.register_channel(sensors.topic, "protobuf", sid)
        eid = w.register_channel(events.topic, "protobuf",
                                 w.register_schema(events.schema_name, "protobuf",
                                                   schema.schema_bytes()))
        fid = w.register_channel("/camera/raw", "raw", 0)
        for k in range(12):
            t0 = k * 100 * 200_000
            vals = {"seq": k, "t0_ns": t0, "dt_ns": 200_000, "s1_m": rng.standard_normal(100),
                    "s2_m": rng.standard_normal(100)}
            w.add_message(cid, log_time=t0, publish_time=t0, sequence=k,
                          data=b"".join(schema.encode(sensors, vals)))
            w.add_message(fid, log_time=t0 + 1, publish_time=t0, data=bytes(range(50)))
            if k % 4 == 1:
                w.add_message(eid, log_time=t0 + 7, publish_time=t0 + 7, sequence=k,
                              data=schema.encode_pb(events, {"seq": k, "t_ns": t0 + 7,
                                                             "kind": "x", "detail": str(k)}))
        w.finish()
    _check_agree(path)


def test_fuzz_count_tool_runs():
    """tools/fuzz_mcap_reader.py (the counts in docs/design/recording.md) on a few mutations:
    every mutation has one outcome per reader, and the sound file reads whole with both."""
    import json
    import subprocess
    import sys

    tool = ROOT / "tools" / "fuzz_mcap_reader.py"
    p = subprocess.run([sys.executable, str(tool), "--n", "30", "--json"], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["mutations"] == 30 and 0 <= out["vmeter_accepts"] <= 30
    for r in ("seeking", "non_seeking"):
        counts = out[r]
        assert sum(counts.get(k, 0) for k in ("ok", "mcap_error", "other_error")) == 30
        assert counts["messages_in_sound_file"] > 0
