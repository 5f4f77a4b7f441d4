"""The recorder's bulk message encoder and its chunk compressions ("lz4", "zstd" and none)."""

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


@pytest.mark.parametrize("compression,big", [("lz4", False), ("zstd", False), ("", False),
                                             ("lz4", True)])
def test_bulk_encoder_writes_the_reference_bytes(tmp_path, compression, big):
    """Every message is byte for byte :func:`schema.encode` of :func:`block_messages`, in
    order; the mcap package reads the file (checking the chunk CRCs) and finds our compression.
    ``big``: blocks of 2.5 MB, beyond the packed encoder's first buffers (they grow)."""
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
                 compression="brotli")
    assert not (tmp_path / "x.mcap").exists()


def _messages(path):
    """(topic, log_time, sequence, data) of every message, by the mcap package's reader."""
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.sequence, bytes(m.data))
                for _s, ch, m in make_reader(f).iter_messages()]


def test_recording_stops_before_the_disk_reserve_with_a_complete_file(tmp_path):
    """A recorder that may use only about three chunks' worth of the disk (its reserve set
    just below the free space) stops there: a DiskSpaceError names the data it kept, and the
    file is a complete recording (summary and footer: the mcap package's summary agrees with
    its messages) whose messages are exactly those of the first blocks of a whole recording."""
    import shutil

    from vmeter.errors import DiskSpaceError

    blocks = synthetic_blocks(n_blocks=20, n=20_000, decim=100, seed=5)  # ~1.6 MB each, raw
    whole = _messages(_record(tmp_path / "whole.mcap", blocks, min_free_bytes=0))
    raw_block = 80 * 20_000
    path = tmp_path / "stopped.mcap"
    free = shutil.disk_usage(tmp_path).free
    with pytest.raises(DiskSpaceError, match="recording stopped after .* the file is complete"
                       ) as err:
        _record(path, blocks, min_free_bytes=free - 3 * raw_block)
    got = _messages(path)
    assert 0 < len(got) < len(whole)
    assert got == whole[:len(got)]  # whole blocks, in order: the file's first k blocks
    n_blocks = len({m[2] for m in got})
    assert len(got) == sum(1 for m in whole if m[2] < n_blocks)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == len(got)
    assert err.value.data_s == pytest.approx(n_blocks * 20_000 / 10_000.0)
    r = open_recording(path)  # vmeter's reader: complete, no recovery needed
    assert r.stream("sensors")["t_ns"].size == n_blocks * 20_000


def test_recording_reserve_when_nothing_fits(tmp_path):
    """A reserve above the free space: no data is written and the file is still a valid empty
    recording; a negative reserve is refused."""
    import shutil

    from vmeter.errors import DiskSpaceError

    blocks = synthetic_blocks(n_blocks=3, n=2000, decim=100, seed=6)
    path = tmp_path / "none.mcap"
    with pytest.raises(DiskSpaceError, match=r"after 0\.000 s of data"):
        _record(path, blocks, min_free_bytes=shutil.disk_usage(tmp_path).free + (1 << 40))
    assert _messages(path) == []
    assert open_recording(path).stream("sensors")["t_ns"].size == 0
    with pytest.raises(ValueError, match="min_free_bytes"):
        _record(tmp_path / "neg.mcap", blocks, min_free_bytes=-1)


def test_run_on_a_small_disk_stops_with_one_line_and_a_complete_file(small_disk):
    """``vmeter run --duration 600`` recording to a 24 MiB disk (the run needs ~200 MB): one
    line and exit code 2 once the recording reaches the disk's reserve (half of it here), the
    disk is not filled, and the file reads back whole: the mcap package's summary agrees
    with its messages and ``vmeter info`` calls it complete."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).with_name("vmeter")
    path = small_disk / "run.mcap"
    p = subprocess.run([str(exe), "run", "--duration", "600", "--record", str(path)],
                       capture_output=True, text=True, timeout=300)
    err = p.stderr.strip()
    assert p.returncode == 2 and "Traceback" not in err and err.count("\n") == 0, err
    assert "recording stopped after" in err and "the file is complete up to there" in err
    assert shutil.disk_usage(small_disk).free > 8 << 20  # about half kept free
    got = _messages(path)
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(got) > 0
    info = subprocess.run([str(exe), "info", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert info.returncode == 0 and "complete" in info.stdout.splitlines()[0]


def test_import_on_a_small_disk_writes_nothing(small_disk, tmp_path):
    """``vmeter import`` of a log bigger than the disk's room (a 300 s, 3-axis WAV written by
    soundfile, ~100 MB as a recording): one line naming the output and the disk space, exit
    code 2, and no file (not even the part file) left on the disk."""
    import subprocess
    import sys
    from pathlib import Path

    import soundfile as sf

    src = tmp_path / "big.wav"
    x = np.random.default_rng(0).standard_normal((300 * 10_000, 3)).astype(np.float32) * 0.1
    sf.write(src, x, 10_000, subtype="FLOAT")
    exe = Path(sys.executable).with_name("vmeter")
    out = small_disk / "imp.mcap"
    p = subprocess.run([str(exe), "import", str(src), "--map", "ax=1", "--map", "ay=2",
                        "--map", "az=3", "--unit", "ax=m/s2", "--unit", "ay=m/s2",
                        "--unit", "az=m/s2", "--record", str(out)],
                       capture_output=True, text=True, timeout=300)
    err = p.stderr.strip()
    assert p.returncode == 2 and "Traceback" not in err and err.count("\n") == 0, err
    assert f"{out}: not enough disk space" in err and "nothing was written" in err
    assert list(small_disk.iterdir()) == []


def test_metadata_at_close_holds_the_config_given_last(tmp_path):
    """A recorder that writes its metadata at the close (an import, whose source digest is
    known only then) stores the configuration given last: mcap's own reader and
    open_recording both read it, after the data; without the option the record is written
    first and cannot be changed."""
    import json

    blocks = synthetic_blocks(n_blocks=3, n=200, decim=20)
    path = tmp_path / "late.mcap"
    with Recorder(path, config={"sha256": None}, design_toml=None, seed=None,
                  metadata_at_close=True) as rec:
        for b in blocks:
            rec.write(b)
        rec.update_config({"sha256": "ab" * 32})
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        metas = list(reader.iter_metadata())
        chunk_ends = [c.chunk_start_offset + c.chunk_length
                      for c in reader.get_summary().chunk_indexes]
        meta_offsets = [m.offset for m in reader.get_summary().metadata_indexes]
    assert [m.name for m in metas] == ["vmeter"]
    assert json.loads(metas[0].metadata["config_json"]) == {"sha256": "ab" * 32}
    assert min(meta_offsets) >= max(chunk_ends)  # after the data
    assert open_recording(path).config == {"sha256": "ab" * 32}
    with Recorder(tmp_path / "early.mcap", config={}, design_toml=None, seed=None) as rec:
        with pytest.raises(ValueError, match="metadata_at_close"):
            rec.update_config({"x": 1})
