"""Foxglove opens the files: an independent, generic reader decodes every message.

Foxglove decodes a protobuf MCAP channel from the file alone: message encoding ``protobuf``,
schema encoding ``protobuf`` whose data is a serialized ``FileDescriptorSet`` and whose name is
the message's full name, log times in nanoseconds.  ``mcap_protobuf.decoder`` (the MCAP
project's own generic protobuf decoder, which knows nothing of vmeter) is held to the same rules
here, on a file that the real meter wrote and on a shipped recording.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap_protobuf")
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

from vmeter.io import open_recording  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _decode_all(path: Path) -> dict[str, list]:
    """Every message of the file through the generic decoder, by topic (with its log time)."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.message_encoding == "protobuf", channel.topic
            assert schema.encoding == "protobuf", channel.topic
            assert schema.name == decoded.DESCRIPTOR.full_name, (schema.name, channel.topic)
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


@pytest.fixture(scope="module")
def meter_recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    psd = tmp_path_factory.mktemp("psd") / "flat.csv"
    psd.write_text("frequency_hz,psd\n10,4.5e-5\n500,4.5e-5\n")
    r = subprocess.run([sys.executable, "-m", "vmeter.cli", "run", "--duration", "3", "--psd",
                        str(psd), "--record", str(path), "--seed", "3"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return path


def test_generic_protobuf_decoder_reads_a_meter_recording(meter_recording):
    topics = _decode_all(meter_recording)
    rec = open_recording(meter_recording)
    blocks = list(rec.blocks())
    assert len(topics["/meter/sensors"]) == len(blocks) > 0
    for (log_time, m), b in zip(topics["/meter/sensors"], blocks, strict=True):
        assert m.t0_ns == b.t0_ns == log_time and m.dt_ns == b.dt_ns
        np.testing.assert_array_equal(np.array(m.s1_m), b.s1_m)
        np.testing.assert_array_equal(np.array(m.s2_m), b.s2_m)
    for (_, m), b in zip(topics["/casing/accel"], blocks, strict=True):
        np.testing.assert_array_equal(np.array(m.ay_m_s2), b.a0[:, 1])
    for (_, m), b in zip(topics["/meter/reading"], blocks, strict=True):
        np.testing.assert_array_equal(np.array(m.dphi_rad), b.dphi_rad)
    # log times never run backwards on a channel (Foxglove's timeline)
    for topic, msgs in topics.items():
        t = [lt for lt, _ in msgs]
        assert t == sorted(t), topic


def test_generic_protobuf_decoder_reads_a_shipped_recording():
    path = ROOT / "recordings" / "table1-exp4.mcap"
    if not path.is_file():
        pytest.skip("no shipped recording")
    topics = _decode_all(path)
    assert {"/meter/sensors", "/meter/reading", "/casing/accel", "/meter/events"} <= set(topics)
    n = len(topics["/meter/sensors"])
    assert n > 0 and all(len(topics[t]) == n for t in ("/meter/reading", "/casing/accel"))
