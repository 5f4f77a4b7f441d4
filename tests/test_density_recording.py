"""The density topic of a recording: written from a real meter run, read back with mcap's own
reader and protobuf classes built from the file's schema alone, and an older recording without
the topic still reads (density None)."""

from __future__ import annotations

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.writer import Writer

from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import run_meter
from vmeter.io import Recorder, open_recording
from vmeter.model import default_design


def _classes(data: bytes):
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(fd)
    return lambda name: message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_density_topic_round_trip_and_optional(tmp_path):
    path = tmp_path / "run.mcap"
    blocks = []
    meter = VirtualMeter(default_design().with_fluid("water"), MeterConfig(seed=2))
    with Recorder(path, config={"test": True}, design_toml=None, seed=2) as rec:
        run_meter(meter, 2.5, sinks=(rec,), on_block=blocks.append, chunk_s=0.5)
    want = np.concatenate([b.density_kg_m3 for b in blocks])
    assert want.size == 250 and abs(np.mean(want[-50:]) / 998.0 - 1) < 2e-3

    got = []
    with open(path, "rb") as f:
        for sch, _ch, msg in make_reader(f).iter_messages(topics=["/meter/density"]):
            assert sch.name == "vmeter.DensityBlock"
            got.extend(_classes(sch.data)(sch.name).FromString(msg.data).density_kg_m3)
    np.testing.assert_array_equal(np.asarray(got), want)
    back = list(open_recording(path).blocks())
    np.testing.assert_array_equal(np.concatenate([b.density_kg_m3 for b in back]), want)

    # the same file without the density topic (as recorded before it existed)
    old = tmp_path / "old.mcap"
    with open(path, "rb") as f, open(old, "wb") as g:
        w = Writer(g)
        w.start()
        ids = {}
        for sch, ch, msg in make_reader(f).iter_messages():
            if ch.topic == "/meter/density":
                continue
            if ch.topic not in ids:
                sid = w.register_schema(sch.name, sch.encoding, sch.data)
                ids[ch.topic] = w.register_channel(ch.topic, ch.message_encoding, sid)
            w.add_message(ids[ch.topic], log_time=msg.log_time, data=msg.data,
                          publish_time=msg.publish_time)
        w.finish()
    old_blocks = list(open_recording(old).blocks())
    assert len(old_blocks) == len(back) and all(b.density_kg_m3 is None for b in old_blocks)
    np.testing.assert_array_equal(old_blocks[-1].flow_reading_kg_s, back[-1].flow_reading_kg_s)


def test_density_panel_in_rrd(tmp_path):
    """The viewer logs the density series at the output instants, read back with RrdReader."""
    from rerun.chunk import RrdReader

    from vmeter.instrument.block import synthetic_blocks
    from vmeter.view import layout as L
    from vmeter.view import open_view
    from vmeter.view.meter_view import merge_blocks

    blocks = synthetic_blocks(n_blocks=4, n=1000)
    path = tmp_path / "run.rrd"
    sink = open_view(save=path)
    sink.log_block(merge_blocks(blocks[:2]))  # the live view's merged blocks keep the density
    for b in blocks[2:]:
        sink.log_block(b)
    sink.close()
    t, v = [], []
    for ch in RrdReader(path).stream():
        if ch.entity_path != "/" + L.DENSITY or ch.is_static:
            continue
        rb = ch.to_record_batch()
        t.append(rb.column(L.TIMELINE).cast("int64").to_numpy())
        v.extend(x[0] for x in rb.column("Scalars:scalars").to_pylist())
    t = np.concatenate(t)
    order = np.argsort(t, kind="stable")
    np.testing.assert_array_equal(t[order], np.concatenate([b.out_t_ns() for b in blocks]))
    np.testing.assert_array_equal(np.asarray(v)[order],
                                  np.concatenate([b.density_kg_m3 for b in blocks]))
