"""The recorder's bulk message encoder and its chunk compressions ("zstd" and uncompressed)."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader

from vmeter.cli import main as cli_main
from vmeter.instrument.block import CompensationBlock, MeterEvent, synthetic_blocks
from vmeter.io import Recorder, RecoveredRecordingWarning, open_recording, schema
from vmeter.io.fields import block_messages


def _blocks():
    """Blocks that take every path of the encoder: strided and Fortran-ordered arrays, empty
    output arrays, a missing density, compensation on, events, seq 0 and t0 0 (omitted
    proto3 defaults)."""
    rng = np.random.default_rng(3)
    blocks = synthetic_blocks(n_blocks=4, n=500, decim=50)
    b0, b1, b2, b3 = blocks
    n, m = b1.n_samples, b1.n_out
    blocks[1] = dataclasses.replace(
        b1, a0=np.asfortranarray(b1.a0), y_act=b1.y_act[::-1],  # not C-contiguous
        s1_m=np.repeat(b1.s1_m, 2)[::2], density_kg_m3=None,
        comp=CompensationBlock(kind="model", s1_pred_m=rng.standard_normal(n),
                               s2_pred_m=rng.standard_normal(n),
                               y_cor_residual_m=rng.standard_normal(n),
                               weights=rng.standard_normal((m, 6))),
        events=(MeterEvent(b1.t0_ns + 7, "lock_acquired", "é"),))
    blocks[2] = dataclasses.replace(
        b2, out_t0_ns=b2.t0_ns + 1, drive_freq_hz=np.empty(0), drive_gain_nm=np.empty(0),
        locked=np.empty(0, bool), y_act=np.empty(0, complex), y_cor=np.empty(0, complex),
        dphi_rad=np.empty(0), flow_reading_kg_s=np.empty(0), z_modal=np.empty((0, 12)),
        density_kg_m3=np.empty(0))
    locked = b3.locked.copy()
    locked[::2] = False
    blocks[3] = dataclasses.replace(b3, locked=locked, m_act_nm=np.zeros(n))
    return blocks


def _record(path, blocks, **kw):
    with Recorder(path, config={"x": 1}, design_toml="a = 1\n", seed=1, flush_data_s=0.01,
                  **kw) as rec:
        for b in blocks:
            rec.write(b)
    return path


def _reference_messages(blocks):
    """(topic, log_time, sequence, data) of every message, by the reference encoder."""
    out = []
    for b in blocks:
        t_out = b.out_t0_ns if b.n_out else b.t0_ns
        for spec, t0_ns, dt_ns, fields in block_messages(b):
            fields.update(seq=b.seq, t0_ns=t0_ns, dt_ns=dt_ns)
            out.append((spec.topic, b.t0_ns if spec.rate == "full" else t_out, b.seq,
                        b"".join(schema.encode(spec, fields))))
        ev = schema.STREAMS["events"]
        for e in b.events:
            out.append((ev.topic, e.t_ns, b.seq, b"".join(schema.encode(
                ev, {"seq": b.seq, "t_ns": e.t_ns, "kind": e.kind, "detail": e.detail}))))
    return out


@pytest.mark.parametrize("compression,big", [("zstd", False), ("", False), ("zstd", True)])
def test_bulk_encoder_writes_the_reference_bytes(tmp_path, compression, big):
    """Every message is byte for byte :func:`schema.encode` of :func:`block_messages`, in
    order; the mcap package reads the file (checking the chunk CRCs) and finds our compression.
    ``big``: blocks of 2.5 MB, beyond the writer's first chunk buffer (it grows)."""
    blocks = synthetic_blocks(n_blocks=2, n=30_000) if big else _blocks()
    path = _record(tmp_path / "r.mcap", blocks, compression=compression)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        got = [(ch.topic, msg.log_time, msg.sequence, msg.data)
               for _, ch, msg in reader.iter_messages(log_time_order=False)]
        chunks = reader.get_summary().chunk_indexes
    assert got == _reference_messages(blocks)
    assert {c.compression for c in chunks} == {compression}
    if compression == "":
        assert all(c.compressed_size == c.uncompressed_size for c in chunks)


def test_block_with_still_axes_writes_the_bytes_of_its_full_a0(tmp_path):
    """A block whose casing is an AxisChunk (the meter's, with the still axes not built) is
    recorded byte for byte as the same block with its (n, 6) a0 (the reference encoder on
    the array), and its a0 is still not built; a chunk of the wrong length is refused."""
    from vmeter.instrument.block import AxisChunk

    blocks = synthetic_blocks(n_blocks=3, n=700, decim=70)
    rng = np.random.default_rng(4)
    lazy = []
    for b, axes in zip(blocks, ((1,), (0, 5), ())):
        vals = rng.standard_normal((b.n_samples, len(axes)))
        lazy.append(dataclasses.replace(b, a0=AxisChunk(axes, vals)))
    reference = _reference_messages([dataclasses.replace(b, a0=np.array(b.a0)) for b in lazy])
    fresh = [dataclasses.replace(b, a0=b.casing_chunk()) for b in lazy]
    path = _record(tmp_path / "r.mcap", fresh)
    assert all("a0" not in vars(b) for b in fresh)
    with open(path, "rb") as f:
        got = [(ch.topic, msg.log_time, msg.sequence, msg.data) for _, ch, msg in
               make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)]
    assert got == reference
    short = dataclasses.replace(blocks[0], a0=AxisChunk((2,), np.zeros((699, 1))))
    with Recorder(tmp_path / "s.mcap", config={}, design_toml=None, seed=1) as rec:
        with pytest.raises(ValueError, match=r"a0 has shape \(699, 1\) \(moving axes\), "
                                             r"expected \(700, 6\)"):
            rec.write(short)


def test_uncompressed_chunks_read_back_and_damage_is_detected(tmp_path):
    blocks = synthetic_blocks(n_blocks=4, n=500, decim=50)  # every stream in every block
    path = _record(tmp_path / "u.mcap", blocks, compression="")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = open_recording(path)
    assert rec.complete
    got = list(rec.blocks())
    assert [b.seq for b in got] == [b.seq for b in blocks]
    for a, b in zip(blocks, got):
        assert np.array_equal(a.s1_m, b.s1_m) and np.array_equal(a.a0, b.a0)
        assert np.array_equal(a.y_act, b.y_act) and np.array_equal(a.locked, b.locked)
        assert np.array_equal(a.z_modal, b.z_modal)

    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = sorted((c.chunk_start_offset, c.chunk_length)
                        for c in make_reader(f).get_summary().chunk_indexes)
    off, length = chunks[2]
    bad = bytearray(data)
    bad[off + length - 100] ^= 0x01  # a float's lowest bit: only the crc32 can tell
    p = tmp_path / "flip.mcap"
    p.write_bytes(bytes(bad))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = open_recording(p)
    notes = [str(w.message) for w in caught if issubclass(w.category, RecoveredRecordingWarning)]
    assert len(notes) == 1 and "CRC" in notes[0] and "\n" not in notes[0]
    assert rec.n_chunks == 2

    # seeded byte flips anywhere: info ends with 0 or 2 and one line on stderr, never a traceback
    rng = np.random.default_rng(11)
    for k in range(60):
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(0, len(b)))] ^= int(rng.integers(1, 256))
        p = tmp_path / f"m{k}.mcap"
        p.write_bytes(bytes(b))
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecoveredRecordingWarning)
                code = cli_main(["info", str(p)])
        assert code in (0, 2), (k, err.getvalue())
        assert "Traceback" not in err.getvalue()
        if code == 2:
            assert err.getvalue().strip().count("\n") == 0, err.getvalue()


def test_compression_is_checked(tmp_path):
    with pytest.raises(ValueError, match="compression"):
        Recorder(tmp_path / "x.mcap", config={}, design_toml=None, seed=None,
                 compression="lz4")
    assert not (tmp_path / "x.mcap").exists()
