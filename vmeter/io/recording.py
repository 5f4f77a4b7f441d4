"""MCAP recordings of a virtual meter: write :class:`~vmeter.instrument.block.MeterBlock` s, read
them back, describe them.

Topic names and message layouts are listed in :mod:`vmeter.io.schema`.  A recording holds

* one message per meter block on every sampled topic (``/meter/sensors``, ``/meter/drive``,
  ``/meter/drive_status``, ``/casing/accel``, ``/meter/demod``, ``/meter/reading``,
  ``/flow/true``, ``/meter/modal``) and one message per event (``/meter/events``), protobuf
  encoded, in zstd chunks;
* a Metadata record ``vmeter`` with ``config_json`` (the full resolved configuration),
  ``version``, ``seed``, ``command``, ``created_utc`` and ``format``;
* the design file as an attachment ``design.toml`` (media type ``application/toml``).

Kill safety.  The recorder writes to the final path and closes a chunk whenever the open chunk
holds ``flush_data_s`` of data time or has been open ``flush_interval_s`` of wall-clock time.  A
background thread compresses closed chunks and writes them to the operating system (no fsync: a
SIGKILL does not lose what the kernel has), and closes the open chunk by the clock even when
:meth:`Recorder.write` is not being called, so a killed run leaves a file that
:func:`open_recording` reads up to at most about one flush interval (0.5 s) before the kill.
Schema, Channel, Metadata and Attachment records are written unchunked before any data.  An existing file is never overwritten unless ``force=True``; then it is deleted before
the new one is created (a temporary file renamed at close would lose everything on a kill).

Reading.  A complete file is read with the indexed (seeking) reader of the ``mcap`` package.  A
file without a valid footer or summary -- a killed writer -- is read with the non-seeking stream
reader up to its last complete chunk, with a :class:`RecoveredRecordingWarning` saying how much
was recovered.  Files are opened read-only.
"""

from __future__ import annotations

import collections
import json
import os
import re
import secrets
import threading
import time
import warnings
from collections.abc import Iterator
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from vmeter import __version__
from vmeter.errors import RecordingError
from vmeter.instrument.block import MeterBlock, MeterEvent
from vmeter.io import schema as _schema
from vmeter.io._mcap import MAGIC, ChunkMessage, McapFileWriter, chunk_records, read_chunk_at
from vmeter.io.schema import BY_TOPIC, STREAMS, TopicSpec

__all__ = ["Recorder", "Recording", "RecoveredRecordingWarning", "default_recording_path",
           "info", "open_recording"]

METADATA_NAME = "vmeter"
DESIGN_ATTACHMENT = "design.toml"
_SAMPLED = tuple(s for s in STREAMS.values() if s.rate != "event")


class RecoveredRecordingWarning(UserWarning):
    """A recording was read from a truncated file (a killed writer): says what was recovered."""


def default_recording_path(kind: str = "run") -> Path:
    """A new, unique file name ``recordings/runs/<kind>-<UTC time>-<random>.mcap``.

    The folder (git-ignored) is created; the file is not.  ``$VMETER_RECORDINGS_DIR`` replaces
    ``recordings/runs`` of the source checkout (or of the working directory when vmeter is
    installed elsewhere).
    """
    if not re.fullmatch(r"[A-Za-z0-9_-]+", kind):
        raise ValueError(f"recording kind must be letters, digits, _ or -, not {kind!r}")
    env = os.environ.get("VMETER_RECORDINGS_DIR")
    if env:
        folder = Path(env)
    else:
        root = Path(__file__).resolve().parents[2]
        base = root if (root / "pyproject.toml").is_file() else Path.cwd()
        folder = base / "recordings" / "runs"
    folder.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    while True:
        path = folder / f"{kind}-{stamp}-{secrets.token_hex(3)}.mcap"
        if not path.exists():
            return path


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    raise TypeError(f"configuration value of type {type(obj).__name__} is not JSON-serialisable")


# ---------------------------------------------------------------------------------------------
# MeterBlock <-> message fields (the only place that maps block attributes to topics)

def _block_fields(b: MeterBlock) -> dict[str, dict]:
    """Field values of every sampled topic for one block (reference path; see _encode_block)."""
    full = {"seq": b.seq, "t0_ns": b.t0_ns, "dt_ns": b.dt_ns}
    out = {"seq": b.seq, "t0_ns": b.out_t0_ns, "dt_ns": b.out_dt_ns}
    a0 = np.asarray(b.a0)
    z = np.asarray(b.z_modal)
    y_act = np.asarray(b.y_act, dtype=np.complex128)
    y_cor = np.asarray(b.y_cor, dtype=np.complex128)
    return {
        "sensors": {**full, "s1_m": b.s1_m, "s2_m": b.s2_m},
        "drive": {**full, "m_act_nm": b.m_act_nm},
        "drive_status": {**out, "drive_freq_hz": b.drive_freq_hz,
                         "drive_gain_nm": b.drive_gain_nm, "locked": b.locked},
        "accel": {**full, **{name: a0[:, i] for i, name in enumerate(_AXES_FIELDS)}},
        "demod": {**out, "y_act_re_m": y_act.real, "y_act_im_m": y_act.imag,
                  "y_cor_re_m": y_cor.real, "y_cor_im_m": y_cor.imag},
        "reading": {**out, "dphi_rad": b.dphi_rad, "flow_reading_kg_s": b.flow_reading_kg_s},
        "flow_true": {**full, "flow_true_kg_s": b.flow_true_kg_s},
        "modal": {**out, "n_modes": z.shape[1] if z.ndim == 2 else 0, "z_modal": z.ravel()},
        "density": {**out, "density_kg_m3": _density(b)},
    }


def _density(b: MeterBlock) -> np.ndarray:
    """The block's density, NaN when its source has none (an imported log)."""
    return np.full(b.n_out, np.nan) if b.density_kg_m3 is None else b.density_kg_m3


_AXES_FIELDS = ("ax_m_s2", "ay_m_s2", "az_m_s2", "rx_rad_s2", "ry_rad_s2", "rz_rad_s2")


def _f8(a) -> bytes:
    return np.asarray(a, dtype="<f8").tobytes()


def _encode_block(b: MeterBlock) -> list[tuple[str, list]]:
    """(stream, message parts) of every sampled topic: the writer's fast path (same bytes as
    :func:`vmeter.io.schema.encode` of :func:`_block_fields`, with shared headers and one copy
    per array)."""
    enc = _schema.encode_arrays
    full = _schema.encode_header(b.seq, b.t0_ns, b.dt_ns)
    out = _schema.encode_header(b.seq, b.out_t0_ns, b.out_dt_ns)
    n = b.n_samples * 8
    a0 = memoryview(np.asarray(b.a0, dtype="<f8").T.tobytes())  # one copy, axis-major
    y_act = np.asarray(b.y_act, dtype=np.complex128)
    y_cor = np.asarray(b.y_cor, dtype=np.complex128)
    z = np.asarray(b.z_modal, dtype="<f8")
    modal_head = out + (b"\x20" + _schema._varint(z.shape[1]) if z.shape[1] else b"")
    return [
        ("sensors", enc(_SPEC_SENSORS, full, (("s1_m", _f8(b.s1_m)), ("s2_m", _f8(b.s2_m))))),
        ("drive", enc(_SPEC_DRIVE, full, (("m_act_nm", _f8(b.m_act_nm)),))),
        ("drive_status", enc(_SPEC_STATUS, out, (
            ("drive_freq_hz", _f8(b.drive_freq_hz)), ("drive_gain_nm", _f8(b.drive_gain_nm)),
            ("locked", np.asarray(b.locked, dtype=bool).tobytes())))),
        ("accel", enc(_SPEC_ACCEL, full, [(name, a0[i * n:(i + 1) * n])
                                          for i, name in enumerate(_AXES_FIELDS)])),
        ("demod", enc(_SPEC_DEMOD, out, (
            ("y_act_re_m", y_act.real.tobytes()), ("y_act_im_m", y_act.imag.tobytes()),
            ("y_cor_re_m", y_cor.real.tobytes()), ("y_cor_im_m", y_cor.imag.tobytes())))),
        ("reading", enc(_SPEC_READING, out, (
            ("dphi_rad", _f8(b.dphi_rad)), ("flow_reading_kg_s", _f8(b.flow_reading_kg_s))))),
        ("flow_true", enc(_SPEC_TRUE, full, (("flow_true_kg_s", _f8(b.flow_true_kg_s)),))),
        ("modal", enc(_SPEC_MODAL, modal_head, (("z_modal", z.tobytes()),))),
        ("density", enc(STREAMS["density"], out, (("density_kg_m3", _f8(_density(b))),))),
    ]


_SPEC_SENSORS, _SPEC_DRIVE, _SPEC_STATUS, _SPEC_ACCEL = (
    STREAMS["sensors"], STREAMS["drive"], STREAMS["drive_status"], STREAMS["accel"])
_SPEC_DEMOD, _SPEC_READING, _SPEC_TRUE, _SPEC_MODAL = (
    STREAMS["demod"], STREAMS["reading"], STREAMS["flow_true"], STREAMS["modal"])


def _complex(re_, im_) -> np.ndarray:
    out = np.empty(re_.shape, np.complex128)
    out.real = re_  # bit-exact (re + 1j*im would turn -0.0 into 0.0)
    out.imag = im_
    return out


def _stream_arrays(stream: str, d: dict) -> dict[str, np.ndarray]:
    """Decoded (possibly concatenated) fields of one stream -> arrays named like MeterBlock."""
    if stream == "sensors":
        return {"s1_m": d["s1_m"], "s2_m": d["s2_m"]}
    if stream == "drive":
        return {"m_act_nm": d["m_act_nm"]}
    if stream == "drive_status":
        return {k: d[k] for k in ("drive_freq_hz", "drive_gain_nm", "locked")}
    if stream == "accel":
        return {"a0": np.column_stack([d[k] for k in (
            "ax_m_s2", "ay_m_s2", "az_m_s2", "rx_rad_s2", "ry_rad_s2", "rz_rad_s2")])}
    if stream == "demod":
        return {"y_act": _complex(d["y_act_re_m"], d["y_act_im_m"]),
                "y_cor": _complex(d["y_cor_re_m"], d["y_cor_im_m"])}
    if stream == "reading":
        return {"dphi_rad": d["dphi_rad"], "flow_reading_kg_s": d["flow_reading_kg_s"]}
    if stream == "flow_true":
        return {"flow_true_kg_s": d["flow_true_kg_s"]}
    if stream == "modal":
        k = int(d["n_modes"])
        z = d["z_modal"]
        return {"z_modal": z.reshape(-1, k) if k else z.reshape(0, 0)}
    if stream == "density":
        return {"density_kg_m3": d["density_kg_m3"]}
    raise KeyError(stream)


def _check_block(b: MeterBlock) -> None:
    n, m = b.n_samples, b.n_out
    for name in ("s1_m", "s2_m", "m_act_nm", "flow_true_kg_s"):
        if np.shape(getattr(b, name)) != (n,):
            raise ValueError(f"block {b.seq}: {name} has shape {np.shape(getattr(b, name))}, "
                             f"expected ({n},)")
    if np.shape(b.a0) != (n, 6):
        raise ValueError(f"block {b.seq}: a0 has shape {np.shape(b.a0)}, expected ({n}, 6)")
    for name in ("drive_freq_hz", "drive_gain_nm", "locked", "y_act", "y_cor",
                 "flow_reading_kg_s"):
        if np.shape(getattr(b, name)) != (m,):
            raise ValueError(f"block {b.seq}: {name} has shape {np.shape(getattr(b, name))}, "
                             f"expected ({m},)")
    if b.density_kg_m3 is not None and np.shape(b.density_kg_m3) != (m,):
        raise ValueError(f"block {b.seq}: density_kg_m3 has shape {np.shape(b.density_kg_m3)}, "
                         f"expected ({m},)")
    if np.ndim(b.z_modal) != 2 or np.shape(b.z_modal)[0] != m:
        raise ValueError(f"block {b.seq}: z_modal has shape {np.shape(b.z_modal)}, "
                         f"expected ({m}, n_modes)")
    if b.t0_ns < 0 or (m and b.out_t0_ns < 0) or b.dt_ns <= 0:
        raise ValueError(f"block {b.seq}: times must be >= 0 ns and dt_ns > 0 (MCAP log "
                         "times are unsigned)")


# ---------------------------------------------------------------------------------------------
# writing

class Recorder:
    """Record meter blocks to an MCAP file; a context manager.

    Parameters
    ----------
    path : path-like
        The file to create.  Its folder is created if needed.
    config : dict
        The full resolved configuration, stored as JSON in the ``vmeter`` metadata record.
    design_toml : str or None
        The design file's text, stored as the attachment ``design.toml``.
    seed : int or None
        The run's random seed.
    command : str
        The command line that made the recording.
    force : bool
        Overwrite an existing file (it is deleted first; see the module notes).
    flush_interval_s : float
        Wall-clock time after which an open chunk is closed and written.
    flush_data_s : float
        Data time after which an open chunk is closed and written.
    zstd_level : int
        zstd level of the chunks.  The default -1 (zstd's fast mode) is ~3x faster than level 1
        and makes files ~3 % bigger: the float64 noise of a meter barely compresses (0.85 of
        the raw size at -1, 0.83 at 1, 0.80 at 3), and a full-rate recording must keep up with
        a meter running ~1000x real time.

    Raises
    ------
    RecordingError
        When ``path`` exists (and not ``force``), is a folder, or cannot be created.
    """

    def __init__(self, path, *, config: dict, design_toml: str | None, seed: int | None,
                 command: str = "", force: bool = False, flush_interval_s: float = 0.5,
                 flush_data_s: float = 0.5, zstd_level: int = -1):
        if not flush_interval_s > 0 or not flush_data_s > 0:
            raise ValueError("flush_interval_s and flush_data_s must be > 0")
        self.path = Path(path)
        self._flush_interval_s = float(flush_interval_s)
        self._flush_data_ns = int(flush_data_s * 1e9)
        config_json = json.dumps(config, default=_json_default)  # fail before touching a file
        if self.path.is_dir():
            raise RecordingError(f"{self.path} is a folder, not a recording file")
        if self.path.exists() or self.path.is_symlink():
            if not force:
                raise RecordingError(f"{self.path} exists; refusing to overwrite it "
                                     "(use --force / force=True)")
            self.path.unlink()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "xb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot create {self.path}: {exc.strerror}") from None
        self._w = McapFileWriter(self._file, zstd_level=zstd_level,
                                 library=f"vmeter {__version__}")
        self._w.add_metadata(METADATA_NAME, {
            "format": f"vmeter-mcap/{_schema.FORMAT_VERSION}",
            "version": __version__,
            "seed": "" if seed is None else str(int(seed)),
            "command": command,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "config_json": config_json,
        })
        if design_toml:
            self._w.add_attachment(DESIGN_ATTACHMENT, "application/toml",
                                   design_toml.encode("utf-8"))
        data = _schema.schema_bytes()
        self._cid = {}
        for spec in STREAMS.values():
            sid = self._w.add_schema(spec.schema_name, "protobuf", data)
            self._cid[spec.stream] = self._w.add_channel(spec.topic, "protobuf", sid)
        self._full = {self._cid[s.stream] for s in _SAMPLED if s.rate == "full"}
        self._file.flush()
        self._n_blocks = 0
        self._chunk_t0_ns = None  # data time of the open chunk's first block
        self._pending_since = None  # wall-clock time of the open chunk's first block
        self._queue: collections.deque = collections.deque()  # blocks and chunk ends, in order
        self._busy = False  # the writer thread is writing a chunk
        self._stop = False
        self._error: BaseException | None = None
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._writer_loop, name="vmeter-recorder",
                                        daemon=True)
        self._thread.start()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._w is None

    @property
    def n_blocks(self) -> int:
        """Blocks written so far."""
        return self._n_blocks

    def write(self, block: MeterBlock) -> None:
        """Append one block (all its streams and events).

        The block is checked here and queued; encoding, compression and the file write happen
        on the background thread (the meter's kernels release the GIL, so it runs beside
        them).  The block's arrays must not be changed afterwards (the meter hands out new
        arrays with every block).
        """
        _check_block(block)
        with self._cv:
            self._check_usable()
            self._queue.append(block)
            self._n_blocks += 1
            if self._chunk_t0_ns is None:
                self._chunk_t0_ns = block.t0_ns
                self._pending_since = time.monotonic()
            t_end = block.t0_ns + block.n_samples * block.dt_ns
            if t_end - self._chunk_t0_ns >= self._flush_data_ns:
                self._take_locked()
            self._cv.notify_all()
            while len(self._queue) > _MAX_QUEUED and self._error is None:
                self._cv.wait()  # back-pressure: the writer thread is behind
            self._check_usable()

    def flush(self) -> None:
        """Close the open chunk and hand everything to the operating system; wait for it."""
        with self._cv:
            self._check_usable()
            self._take_locked()
            while (self._queue or self._busy) and self._error is None:
                self._cv.wait()
            self._check_usable()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file.  Idempotent."""
        if self._w is None:
            return
        with self._cv:
            if self._error is None:
                self._take_locked()
            self._stop = True
            self._cv.notify_all()
        self._thread.join()
        try:
            if self._error is None:
                self._w.finish()
        except OSError as exc:
            self._error = exc
        finally:
            self._w = None
            self._file.close()
        if self._error is not None:
            raise RecordingError(f"writing {self.path} failed: {self._error}")

    # -- internals ---------------------------------------------------------------------------
    def _check_usable(self):
        if self._w is None:
            raise ValueError(f"recorder for {self.path} is closed")
        if self._error is not None:
            raise RecordingError(f"writing {self.path} failed: {self._error}")

    def _take_locked(self):
        """Queue the end of the open chunk (the writer thread takes and writes it)."""
        if self._chunk_t0_ns is not None:
            self._queue.append(_TAKE)
            self._cv.notify_all()
        self._chunk_t0_ns = None
        self._pending_since = None

    def _add_block(self, block: MeterBlock) -> None:
        """Encode one block into the open chunk (writer thread)."""
        w = self._w
        t_out = block.out_t0_ns if block.n_out else block.t0_ns
        for stream, parts in _encode_block(block):
            cid = self._cid[stream]
            w.add_message(cid, block.t0_ns if cid in self._full else t_out, parts, block.seq)
        ev_spec = STREAMS["events"]
        ev_cid = self._cid["events"]
        for e in block.events:
            parts = _schema.encode(ev_spec, {"seq": block.seq, "t_ns": e.t_ns, "kind": e.kind,
                                             "detail": e.detail})
            w.add_message(ev_cid, max(int(e.t_ns), 0), parts, block.seq)

    def _writer_loop(self):
        period = self._flush_interval_s / 4
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    if (self._pending_since is not None
                            and time.monotonic() - self._pending_since >= self._flush_interval_s):
                        self._take_locked()  # the meter is slow or stalled: flush by the clock
                        break
                    self._cv.wait(period)
                if not self._queue:
                    return  # stopped and drained
                item = self._queue.popleft()
                self._busy = True
                self._cv.notify_all()
            try:
                if item is _TAKE:
                    pc = self._w.take_chunk()
                    if pc is not None:
                        self._w.write_chunk(pc)
                else:
                    self._add_block(item)
            except BaseException as exc:  # noqa: BLE001 - reported by the next write/close
                with self._cv:
                    self._error = exc
                    self._busy = False
                    self._queue.clear()
                    self._cv.notify_all()
                return
            with self._cv:
                self._busy = False
                self._cv.notify_all()


#: Marks the end of a chunk in the writer thread's queue.
_TAKE = object()
#: Queued blocks and chunk ends before :meth:`Recorder.write` blocks (a few seconds of data).
_MAX_QUEUED = 16


# ---------------------------------------------------------------------------------------------
# reading

class _Loaded:
    def __init__(self):
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.messages: dict[int, list[Message]] = {}
        self.metadata: dict[str, dict] = {}
        self.attachments: dict[str, Attachment] = {}
        self.complete = False
        self.n_chunks = 0
        self.problem: str | None = None

    def add(self, rec) -> None:
        if isinstance(rec, (ChunkMessage, Message)):
            self.messages.setdefault(rec.channel_id, []).append(rec)
        elif isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
        elif isinstance(rec, Metadata):
            self.metadata[rec.name] = rec.metadata
        elif isinstance(rec, Attachment):
            self.attachments[rec.name] = rec


def _load_indexed(f) -> _Loaded | None:
    """Read a complete file through its summary; None when there is no valid footer/summary."""
    f.seek(-8, os.SEEK_END)
    if f.read(8) != MAGIC:
        return None
    f.seek(0)
    reader = SeekingReader(f, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        return None
    out = _Loaded()
    out.schemas = dict(summary.schemas)
    out.channels = dict(summary.channels)
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        msgs, other = read_chunk_at(f, ci.chunk_start_offset, ci.chunk_length)
        for r in other:
            out.add(r)
        for m in msgs:
            out.add(m)
    for m in reader.iter_metadata():
        out.add(m)
    for a in reader.iter_attachments():
        out.add(a)
    out.n_chunks = len(summary.chunk_indexes)
    n_msgs = sum(len(v) for v in out.messages.values())
    if n_msgs != summary.statistics.message_count:
        return None
    out.complete = True
    return out


def _load_stream(f, size: int) -> _Loaded:
    """Read records in order up to the first one that is cut off or corrupt."""
    out = _Loaded()
    records = iter(StreamReader(f, skip_magic=False, emit_chunks=True,
                                record_size_limit=size).records)
    while True:
        try:
            rec = next(records)
        except StopIteration:
            break
        except Exception as exc:  # noqa: BLE001 - a cut-off record can fail in many ways
            out.problem = f"{type(exc).__name__}: {exc}"
            break
        if isinstance(rec, Chunk):
            try:
                msgs, other = chunk_records(rec.compression, rec.data, rec.uncompressed_size,
                                            rec.uncompressed_crc, validate_crc=True)
            except Exception as exc:  # noqa: BLE001
                out.problem = f"partial chunk ({exc})"
                break
            out.n_chunks += 1
            for r in other:
                out.add(r)
            for m in msgs:
                out.add(m)
        elif isinstance(rec, Footer):
            out.complete = True  # provisionally: the closing magic must follow
        else:
            out.add(rec)
    if out.problem is not None:
        out.complete = False
    return out


def open_recording(path) -> Recording:
    """Open a recording for reading (read-only; the file is never changed).

    Raises
    ------
    RecordingError
        Missing, empty, not MCAP, not a vmeter recording, or a vmeter topic with another schema.

    Warns
    -----
    RecoveredRecordingWarning
        The file is truncated (a killed writer); it was read up to its last complete chunk.
    """
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if not p.is_file():
        raise RecordingError(f"{p}: not a regular file")
    size = p.stat().st_size
    if size == 0:
        raise RecordingError(f"{p}: empty file, not a recording")
    try:
        with open(p, "rb") as f:
            if f.read(8) != MAGIC:
                raise RecordingError(f"{p}: not an MCAP file (wrong magic bytes)")
            f.seek(0)
            try:
                loaded = _load_indexed(f)
            except Exception:  # noqa: BLE001 - a broken index: fall back to the stream reader
                loaded = None
            if loaded is None:
                f.seek(0)
                loaded = _load_stream(f, size)
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror}") from None
    rec = Recording(p, loaded)
    if not rec.complete:
        warnings.warn(rec.recovered_note, RecoveredRecordingWarning, stacklevel=2)
    return rec


class Recording:
    """A recording opened by :func:`open_recording`.

    Attributes
    ----------
    path : Path
    complete : bool
        False for a truncated file (no footer), read up to its last complete chunk.
    recovered_note : str or None
        For an incomplete file, what was recovered (seconds of data, messages, chunks).
    config : dict
        The resolved configuration of the run.
    design_toml : str or None
        The design file's text.
    seed : int or None
    version : str or None
        The vmeter version that wrote the file.
    command : str
    """

    def __init__(self, path: Path, loaded: _Loaded):
        self.path = path
        self._l = loaded
        self._by_stream: dict[str, int] = {}
        self._decoded: dict[str, list[dict]] = {}
        self._topics: dict | None = None
        self._validate()
        meta = loaded.metadata.get(METADATA_NAME, {})
        try:
            self.config: dict = json.loads(meta.get("config_json", "{}"))
        except ValueError:
            raise RecordingError(f"{path}: metadata config_json is not valid JSON") from None
        seed = meta.get("seed", "")
        self.seed: int | None = int(seed) if seed.lstrip("-").isdigit() else None
        self.version: str | None = meta.get("version")
        self.command: str = meta.get("command", "")
        self.created_utc: str | None = meta.get("created_utc")
        att = loaded.attachments.get(DESIGN_ATTACHMENT)
        self.design_toml: str | None = None if att is None else bytes(att.data).decode("utf-8")
        self.complete: bool = loaded.complete
        self.recovered_note: str | None = None
        if not self.complete:
            n_msgs = sum(len(v) for v in loaded.messages.values())
            self.recovered_note = (
                f"{path}: incomplete recording (no footer: was the writer killed?); recovered "
                f"{self.duration_s():.3f} s of data, {n_msgs} messages in {loaded.n_chunks} "
                "complete chunks")

    def _validate(self):
        ours, foreign = [], []
        for cid, ch in self._l.channels.items():
            spec = BY_TOPIC.get(ch.topic)
            if spec is None:
                foreign.append(ch.topic)
                continue
            sch = self._l.schemas.get(ch.schema_id)
            if (sch is None or ch.message_encoding != "protobuf" or sch.encoding != "protobuf"
                    or sch.name != spec.schema_name):
                got = "no schema" if sch is None else f"schema {sch.name!r} ({sch.encoding})"
                raise RecordingError(
                    f"{self.path}: topic {ch.topic} has {got}, message encoding "
                    f"{ch.message_encoding!r}; expected {spec.schema_name} (protobuf)")
            problem = _schema.check_schema(spec, bytes(sch.data))
            if problem:
                raise RecordingError(f"{self.path}: topic {ch.topic}: {problem}")
            self._by_stream[spec.stream] = cid
            ours.append(ch.topic)
        if not ours:
            if foreign:
                shown = ", ".join(sorted(foreign)[:5]) + (", ..." if len(foreign) > 5 else "")
                raise RecordingError(f"{self.path}: not a vmeter recording (topics: {shown})")
            raise RecordingError(f"{self.path}: no vmeter topics (empty or truncated before "
                                 "any data)")

    # -- decoding ----------------------------------------------------------------------------
    def _spec(self, name: str) -> TopicSpec:
        spec = STREAMS.get(name) or BY_TOPIC.get(name)
        if spec is None:
            raise RecordingError(f"unknown stream {name!r}; streams: {', '.join(STREAMS)}")
        if spec.stream not in self._by_stream:
            raise RecordingError(f"{self.path}: has no topic {spec.topic}")
        return spec

    def _messages(self, spec: TopicSpec) -> list[dict]:
        got = self._decoded.get(spec.stream)
        if got is None:
            got = []
            for i, msg in enumerate(self._l.messages.get(self._by_stream[spec.stream], [])):
                try:
                    d = _schema.decode(spec, msg.data)
                except ValueError as exc:
                    raise RecordingError(f"{self.path}: message {i} on {spec.topic} does not "
                                         f"decode: {exc}") from None
                if spec.rate != "event":
                    d["n"] = self._count(spec, d, i)
                got.append(d)
            self._decoded[spec.stream] = got
        return got

    def _count(self, spec: TopicSpec, d: dict, i: int) -> int:
        arrays = [name for name, kind in spec.fields if kind.endswith("[]")]
        if spec.stream == "modal":
            k = int(d["n_modes"])
            size = d["z_modal"].size
            if (k == 0 and size) or (k and size % k):
                raise RecordingError(f"{self.path}: message {i} on {spec.topic}: z_modal of "
                                     f"{size} values is not a multiple of n_modes={k}")
            return size // k if k else 0
        sizes = {d[a].size for a in arrays}
        if len(sizes) > 1:
            raise RecordingError(f"{self.path}: message {i} on {spec.topic}: arrays of "
                                 f"different lengths {sorted(sizes)}")
        return sizes.pop()

    @staticmethod
    def _times(msgs: list[dict]) -> np.ndarray:
        counts = np.array([m["n"] for m in msgs], dtype=np.int64)
        t0 = np.array([m["t0_ns"] for m in msgs], dtype=np.int64)
        dt = np.array([m["dt_ns"] for m in msgs], dtype=np.int64)
        start = np.cumsum(counts) - counts
        k = np.arange(int(counts.sum()), dtype=np.int64)
        if np.all(dt == dt[0]) and np.array_equal(t0, t0[0] + dt[0] * start):
            return t0[0] + dt[0] * k  # contiguous blocks: one ramp
        # sample k of message j is at t0_j + dt_j * (k - start_j)
        return np.repeat(t0 - dt * start, counts) + np.repeat(dt, counts) * k

    def stream(self, name: str) -> dict[str, np.ndarray]:
        """All samples of one stream, concatenated, plus their times ``t_ns``.

        ``name`` is a stream (``"sensors"``, ``"drive"``, ``"drive_status"``, ``"accel"``,
        ``"demod"``, ``"reading"``, ``"flow_true"``, ``"modal"``, ``"events"``) or its topic.
        Arrays are named like the attributes of :class:`MeterBlock` (``a0`` is (n, 6),
        ``y_act``/``y_cor`` complex, ``z_modal`` (m, n_modes)).  ``events`` gives ``t_ns``,
        ``seq``, ``kind`` and ``detail``.
        """
        spec = self._spec(name)
        msgs = self._messages(spec)
        if spec.rate == "event":
            return {"t_ns": np.array([m["t_ns"] for m in msgs], dtype=np.int64),
                    "seq": np.array([m["seq"] for m in msgs], dtype=np.int64),
                    "kind": np.array([m["kind"] for m in msgs], dtype=object),
                    "detail": np.array([m["detail"] for m in msgs], dtype=object)}
        cat = {}
        for fname, kind in spec.fields:
            if kind.endswith("[]"):
                dtype = bool if kind == "bool[]" else np.float64
                cat[fname] = (np.concatenate([m[fname] for m in msgs]) if msgs
                              else np.empty(0, dtype))
        if spec.stream == "modal":
            n_modes = {m["n_modes"] for m in msgs if m["n"]}
            if len(n_modes) > 1:
                raise RecordingError(f"{self.path}: n_modes changes within {spec.topic}")
            cat["n_modes"] = n_modes.pop() if n_modes else (msgs[-1]["n_modes"] if msgs else 0)
        out = {"t_ns": self._times(msgs) if msgs else np.empty(0, np.int64)}
        out.update(_stream_arrays(spec.stream, cat))
        return out

    def acceleration(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The casing acceleration: ``(t_ns, a0 (n, 6), fs_hz)``; columns as in ``AXES``."""
        spec = self._spec("accel")
        msgs = [m for m in self._messages(spec) if m["n"]]
        if not msgs:
            raise RecordingError(f"{self.path}: no casing acceleration samples")
        dts = {m["dt_ns"] for m in msgs}
        if len(dts) != 1 or msgs[0]["dt_ns"] <= 0:
            raise RecordingError(f"{self.path}: casing acceleration sample interval is not "
                                 f"constant ({sorted(dts)} ns)")
        d = self.stream("accel")
        return d["t_ns"], d["a0"], 1e9 / msgs[0]["dt_ns"]

    def blocks(self) -> Iterator[MeterBlock]:
        """Rebuild the meter blocks in order (blocks missing a topic's message are skipped)."""
        optional = {"density"}  # recordings made before it was a topic have none
        sampled = [s for s in _SAMPLED if s.stream not in optional or s.stream in self._by_stream]
        for spec in sampled:
            self._spec(spec.stream)
        per = {spec.stream: {m["seq"]: m for m in self._messages(spec)} for spec in sampled}
        events: dict[int, list[MeterEvent]] = {}
        if "events" in self._by_stream:
            for m in self._messages(STREAMS["events"]):
                events.setdefault(m["seq"], []).append(MeterEvent(m["t_ns"], m["kind"],
                                                                  m["detail"]))
        for m in self._messages(STREAMS["sensors"]):
            seq = m["seq"]
            if not all(seq in per[s] for s in per):
                continue
            f = {s: {**per[s][seq], **_stream_arrays(s, per[s][seq])} for s in per}
            o = f["reading"]
            yield MeterBlock(
                seq=seq, t0_ns=m["t0_ns"], dt_ns=m["dt_ns"],
                s1_m=m["s1_m"].copy(), s2_m=m["s2_m"].copy(),
                m_act_nm=f["drive"]["m_act_nm"].copy(), a0=f["accel"]["a0"],
                flow_true_kg_s=f["flow_true"]["flow_true_kg_s"].copy(),
                out_t0_ns=o["t0_ns"], out_dt_ns=o["dt_ns"],
                drive_freq_hz=f["drive_status"]["drive_freq_hz"].copy(),
                drive_gain_nm=f["drive_status"]["drive_gain_nm"].copy(),
                locked=f["drive_status"]["locked"].copy(),
                y_act=f["demod"]["y_act"], y_cor=f["demod"]["y_cor"],
                dphi_rad=o["dphi_rad"].copy(), flow_reading_kg_s=o["flow_reading_kg_s"].copy(),
                z_modal=f["modal"]["z_modal"].copy(),
                events=tuple(events.get(seq, ())),
                density_kg_m3=f["density"]["density_kg_m3"].copy() if "density" in f else None,
            )

    # -- description -------------------------------------------------------------------------
    def topics(self) -> dict[str, dict]:
        """Per topic: ``stream``, ``schema``, ``messages``, ``samples``, ``rate_hz``, ``t0_ns``,
        ``t1_ns`` (first and last sample) and ``duration_s`` (samples × interval)."""
        if self._topics is None:
            out = {}
            for stream, _cid in sorted(self._by_stream.items(), key=lambda kv: kv[1]):
                spec = STREAMS[stream]
                msgs = self._messages(spec)
                e = {"stream": stream, "schema": spec.schema_name, "messages": len(msgs)}
                if spec.rate == "event":
                    ts = [m["t_ns"] for m in msgs]
                    e.update(samples=len(msgs), rate_hz=None, t0_ns=min(ts, default=None),
                             t1_ns=max(ts, default=None), duration_s=None)
                else:
                    full = [m for m in msgs if m["n"]]
                    n = sum(m["n"] for m in full)
                    dt = full[0]["dt_ns"] if full else 0
                    e.update(samples=n, rate_hz=1e9 / dt if dt > 0 else None,
                             t0_ns=full[0]["t0_ns"] if full else None,
                             t1_ns=(full[-1]["t0_ns"] + full[-1]["dt_ns"] * (full[-1]["n"] - 1)
                                    if full else None),
                             duration_s=sum(m["n"] * m["dt_ns"] for m in full) / 1e9)
                out[spec.topic] = e
            self._topics = out
        return self._topics

    def time_range_ns(self) -> tuple[int, int] | None:
        """(start, end) of the full-rate data (of the output-rate data when there is none):
        first sample time, last sample time + interval."""
        spans = []
        present = [s for s in _SAMPLED if s.stream in self._by_stream]
        full_rate = [s for s in present if s.rate == "full"]
        for spec in full_rate or present:
            full = [m for m in self._messages(spec) if m["n"]]
            if full:
                last = full[-1]
                spans.append((full[0]["t0_ns"], last["t0_ns"] + last["dt_ns"] * last["n"]))
        if not spans:
            return None
        return min(s for s, _ in spans), max(e for _, e in spans)

    def duration_s(self) -> float:
        """Length of the recorded data, seconds (0 when there is none)."""
        span = self.time_range_ns()
        return 0.0 if span is None else (span[1] - span[0]) / 1e9


def info(path) -> dict:
    """What ``vmeter info --json`` prints: completeness, run metadata and per-topic counts."""
    rec = open_recording(path)
    span = rec.time_range_ns()
    topics = rec.topics()
    return {
        "path": str(rec.path),
        "size_bytes": rec.path.stat().st_size,
        "complete": rec.complete,
        "recovered_note": rec.recovered_note,
        "version": rec.version,
        "seed": rec.seed,
        "command": rec.command,
        "created_utc": rec.created_utc,
        "duration_s": rec.duration_s(),
        "t0_ns": None if span is None else span[0],
        "t1_ns": None if span is None else span[1],
        "messages": sum(t["messages"] for t in topics.values()),
        "chunks": rec._l.n_chunks,
        "has_design_toml": rec.design_toml is not None,
        "topics": topics,
        "config": rec.config,
    }
