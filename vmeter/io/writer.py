"""Writing MCAP recordings of a virtual meter: :class:`Recorder` and its writer thread.

Topic names and message layouts are listed in :mod:`vmeter.io.schema`; the mapping of
:class:`~vmeter.instrument.block.MeterBlock` attributes to message fields is
:mod:`vmeter.io.fields`.  A recording holds

* one message per meter block on every sampled topic (``/meter/sensors``, ``/meter/drive``,
  ``/meter/drive_status``, ``/casing/accel``, ``/meter/demod``, ``/meter/reading``,
  ``/flow/true``, ``/meter/modal``) and one message per event (``/meter/events``), protobuf
  encoded, in lz4 chunks written by the ``mcap`` package's :class:`mcap.writer.Writer` -- or,
  written with :meth:`Recorder.write_stream` (an imported foreign file), only the streams that
  were written;
* a Metadata record ``vmeter`` with ``config_json`` (the full resolved configuration),
  ``version``, ``seed``, ``command``, ``created_utc``, ``format``, for a simulated run
  ``kernel_target`` (numba and the CPU kind the kernels ran on) and ``crc32`` (of the other
  entries, so that the reader can tell a damaged record); written before the data, or for an
  import at the close (``metadata_at_close``: the source file's digest is computed beside the
  conversion);
* the design file as an attachment ``design.toml`` (media type ``application/toml``, with the
  MCAP attachment CRC).

Messages.  The full-rate streams of meter blocks are encoded by
:class:`vmeter.io.schema.PackedEncoder` (straight from the block's arrays), their output-rate
streams and events by protobuf's own message classes (:func:`vmeter.io.schema.encode_pb`), and
the messages of :meth:`Recorder.write_stream` (an import: arrays at the logger's rate on any
stream) by :func:`vmeter.io.schema.encode`.  The bytes are the same either way; the split is for
speed (``docs/design/recording.md``).

Kill safety.  The recorder writes to the final path and closes a chunk
(:meth:`mcap.writer.Writer.flush`) whenever the open chunk holds ``flush_data_s`` of data time
or has been open ``flush_interval_s`` of wall-clock time.  A background thread encodes blocks,
hands them to the MCAP writer and flushes its chunks to the operating system (no fsync: a
SIGKILL does not lose what the kernel has), and closes the open chunk by the clock even when
:meth:`Recorder.write` is not being called, so a killed run leaves a file that
:func:`vmeter.io.open_recording` reads up to at most about one flush interval (0.5 s) before the
kill.  Metadata and Attachment records are written unchunked at the start; the Schema and
Channel records go into the first chunk (and are repeated in the summary).  An existing file
is never overwritten unless ``force=True``; then it is deleted before the new one is created
(a temporary file renamed at close would lose everything on a kill).  The recorder holds the
file's :func:`vmeter.files.claim` from before it looks at the path until it has closed the file:
a second writer of the same path is refused, ``force`` or not, and a recording that was removed or replaced by another program while it was written makes
:meth:`Recorder.close` fail instead of reporting a file that does not hold it.

Disk space.  The recorder keeps some of the disk free (``min_free_bytes``: by default 64 MiB,
or half of what is free when it starts if that is less).  It looks at the free space when a
chunk is written and counts down from there by the (uncompressed) size of what it adds; when
adding a block (or message) could leave less than the reserve, it stops: that block and what
follows are not written, the file is finished (summary and footer) and is a complete recording
of the run up to there, and the next :meth:`Recorder.write` or :meth:`Recorder.close` raises a
:class:`~vmeter.errors.DiskSpaceError` (a :class:`~vmeter.errors.RecordingError`) that says
so.  A slip such as a duration of ``1e9`` s then ends with a clear line, not a full disk.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import re
import secrets
import threading
import time
import zlib
from collections.abc import Iterable
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from vmeter import __version__
from vmeter.errors import DiskSpaceError, RecordingError
from vmeter.files import claim, disk_reserve_bytes, free_bytes, mib, same_file
from vmeter.instrument.block import MeterBlock
from vmeter.io import schema as _schema
from vmeter.io.fields import array_fields, block_sources
from vmeter.io.schema import ADDED_FIELDS, STREAMS

__all__ = ["Recorder", "default_recording_path", "metadata_crc"]

METADATA_NAME = "vmeter"
DESIGN_ATTACHMENT = "design.toml"


def metadata_crc(entries: dict[str, str]) -> str:
    """CRC-32 (8 hex digits) of the ``vmeter`` metadata entries other than ``crc32``."""
    crc = 0
    for k in sorted(entries):
        if k != "crc32":
            crc = zlib.crc32(k.encode("utf-8") + b"\0" + entries[k].encode("utf-8") + b"\0",
                             crc)
    return f"{crc:08x}"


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


def _check_block(b: MeterBlock) -> None:
    n, m = b.n_samples, b.n_out
    for name in ("s1_m", "s2_m", "m_act_nm", "flow_true_kg_s"):
        if np.shape(getattr(b, name)) != (n,):
            raise ValueError(f"block {b.seq}: {name} has shape {np.shape(getattr(b, name))}, "
                             f"expected ({n},)")
    c = b.casing_chunk()  # (the block's a0 is not built for this)
    if np.shape(c.values) != (n, len(c.axes)):
        shape = np.shape(c.values) if len(c.axes) == 6 else f"{np.shape(c.values)} (moving axes)"
        raise ValueError(f"block {b.seq}: a0 has shape {shape}, expected ({n}, 6)")
    if b.reading_valid is not None and np.shape(b.reading_valid) != (m,):
        raise ValueError(f"block {b.seq}: reading_valid has shape {np.shape(b.reading_valid)}, "
                         f"expected ({m},)")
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


class Recorder:
    """Record meter blocks to an MCAP file; a context manager.

    It encodes, compresses and writes on a thread of its own (``runs_a_thread``: a run
    leaves it the second core, see :func:`vmeter.instrument.simulation.run_meter`).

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
    compression : {"lz4", "zstd", ""}
        Chunk compression: lz4 (the default), zstd at the level of the mcap package's writer
        (3: files 5-13 % smaller, compressed many times slower: too slow for a full-rate
        recording beside the meter, see ``docs/design/recording.md``), or none (files 2.4x
        bigger).  Every chunk carries the MCAP crc32 of its records, checked when the file is
        read.
    streams : iterable of str, optional
        The streams whose topics are created before any data.  By default all of them (a
        simulated run: :meth:`write` fills every topic).  An importer that writes only some
        streams with :meth:`write_stream` passes ``streams=()``: a stream's topic is then
        created by its first message, and the file holds only the topics written.
    kernel_target : str, optional
        :func:`vmeter.instrument.kernel_target` of the meter that made the data, stored in the
        metadata (a replay on the same kind of CPU reproduces it bit for bit).
    min_free_bytes : int, optional
        Free space the recording leaves on its disk (see the module notes): by default
        :func:`vmeter.files.disk_reserve_bytes` (64 MiB, or half of the free space at the
        start if that is less); 0 writes until the disk is full.
    lock : bool
        Claim ``path`` (:func:`vmeter.files.claim`) for as long as it is written.  False when
        the caller holds the claim of the file this one becomes (an importer's temporary file).
    say : callable, optional
        Where the claim's one-line note about removed stale temporary files goes.
    metadata_at_close : bool
        Write the ``vmeter`` metadata record when the recording closes instead of before the
        data, with the configuration given last (:meth:`update_config`): an importer learns
        the source file's digest while it converts.  A file that is never closed has then no
        metadata (an importer's temporary file is removed in that case).

    Raises
    ------
    RecordingError
        When ``path`` exists (and not ``force``), is a folder, or cannot be created.
    VmeterError
        When another writer holds ``path``.
    """

    def __init__(self, path, *, config: dict, design_toml: str | None, seed: int | None,
                 command: str = "", force: bool = False, flush_interval_s: float = 0.5,
                 flush_data_s: float = 0.5, compression: str = "lz4",
                 streams: Iterable[str] | None = None, kernel_target: str | None = None,
                 min_free_bytes: int | None = None, lock: bool = True, say=None,
                 metadata_at_close: bool = False):
        if not flush_interval_s > 0 or not flush_data_s > 0:
            raise ValueError("flush_interval_s and flush_data_s must be > 0")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {', '.join(map(repr, _COMPRESSION))}, "
                             f"not {compression!r}")
        if min_free_bytes is not None and not int(min_free_bytes) >= 0:
            raise ValueError(f"min_free_bytes must be >= 0, not {min_free_bytes!r}")
        self.path = Path(path)
        self._flush_interval_s = float(flush_interval_s)
        self._flush_data_ns = int(flush_data_s * 1e9)
        config_json = json.dumps(config, default=_json_default)  # fail before touching a file
        up_front = list(STREAMS) if streams is None else list(streams)
        for name in up_front:
            if name not in STREAMS:
                raise ValueError(f"unknown stream {name!r}; streams: {', '.join(STREAMS)}")
        if self.path.is_dir():
            raise RecordingError(f"{self.path} is a folder, not a recording file")
        self._claim = claim(self.path, say=say) if lock else None
        try:
            self._file = self._open(force)
        except BaseException:
            if self._claim is not None:
                self._claim.release()
            raise
        self._reserve = (disk_reserve_bytes(self.path) if min_free_bytes is None
                         else int(min_free_bytes))
        # chunks are closed by flush() (see the module notes); chunk_size only bounds the memory
        # of one whose blocks are large
        self._w = Writer(self._file, chunk_size=_MAX_CHUNK_BYTES,
                         compression=_COMPRESSION[compression])
        self._w.start(library=f"vmeter {__version__}")
        self._encoder = _schema.PackedEncoder()
        self._meta = {
            "format": f"vmeter-mcap/{_schema.FORMAT_VERSION}",
            "version": __version__,
            "seed": "" if seed is None else str(int(seed)),
            "command": command,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "config_json": config_json,
        }
        if kernel_target is not None:
            self._meta["kernel_target"] = str(kernel_target)
        self._metadata_at_close = bool(metadata_at_close)
        if not self._metadata_at_close:
            self._add_metadata()
        if design_toml:
            self._w.add_attachment(create_time=0, log_time=0, name=DESIGN_ATTACHMENT,
                                   media_type="application/toml",
                                   data=design_toml.encode("utf-8"))
        self._cid: dict[str, int] = {}
        for name in up_front:
            self._channel(name)
        self._file.flush()
        self._n_blocks = 0
        # data time (writer thread): of the first item, and the end of what was added
        self._t0_ns = None
        self._open_end_ns = 0
        # disk space (writer thread): free bytes when the open chunk began, and its raw size
        self._free: int | None = None
        self._pending = 0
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

    def _open(self, force: bool):
        """The new, empty file at ``path`` (the claim is held)."""
        if self.path.exists() or self.path.is_symlink():
            if not force:
                raise RecordingError(f"{self.path} exists; refusing to overwrite it "
                                     "(use `force=True`)")
            self.path.unlink()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            return open(self.path, "xb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot create {self.path}: {exc.strerror}") from None

    #: Its writer thread wants a core (see the class notes).
    runs_a_thread = True

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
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
        self._enqueue(block, block.t0_ns, block.t0_ns + block.n_samples * block.dt_ns)
        self._n_blocks += 1

    def _enqueue(self, item, t0_ns: int, t_end_ns: int) -> None:
        with self._cv:
            self._check_usable()
            self._queue.append(item)
            if self._chunk_t0_ns is None:
                self._chunk_t0_ns = t0_ns
                self._pending_since = time.monotonic()
            if t_end_ns - self._chunk_t0_ns >= self._flush_data_ns:
                self._take_locked()
            self._cv.notify_all()
            while len(self._queue) > _MAX_QUEUED and self._error is None:
                self._cv.wait()  # back-pressure: the writer thread is behind
            self._check_usable()

    def write_stream(self, stream: str, *, seq: int, t0_ns: int, dt_ns: int, **fields) -> None:
        """Append one message of one stream, without a MeterBlock (e.g. an imported file).

        Parameters
        ----------
        stream : str
            A sampled stream of :data:`vmeter.io.schema.STREAMS` (``"sensors"``, ``"drive"``,
            ``"drive_status"``, ``"accel"``, ``"demod"``, ``"reading"``, ``"flow_true"``,
            ``"modal"``).  Its topic is created by its first message when it was not declared
            with ``streams=`` (see the class).
        seq : int
            Block number (>= 0); messages of one instant on different streams share it.
        t0_ns, dt_ns : int
            Time of the first sample (>= 0) and the sample interval (> 0), nanoseconds.
        **fields
            Every array field of the stream's message, by its schema name (e.g. ``s1_m``,
            ``s2_m``; ``ax_m_s2`` ... ``rz_rad_s2``), 1-D and of equal length.  For
            ``"modal"``: ``z_modal`` of shape (m, n_modes) (or flat with ``n_modes=``).

        Raises
        ------
        ValueError
            Unknown stream or field, a missing field, arrays of unequal length, bad times.
        RecordingError
            The writer thread failed (e.g. the disk is full).

        Notes
        -----
        The message is encoded here (the arrays are copied), so the caller may reuse them.
        The bytes are those :meth:`write` gives the same values (the same field names as
        :func:`vmeter.io.fields.block_messages`), encoded by :func:`vmeter.io.schema.encode`.
        """
        spec = STREAMS.get(stream)
        if spec is None or spec.rate == "event":
            names = ", ".join(s for s, v in STREAMS.items() if v.rate != "event")
            raise ValueError(f"write_stream: unknown or event stream {stream!r}; streams: {names}")
        seq, t0_ns, dt_ns = int(seq), int(t0_ns), int(dt_ns)
        if seq < 0 or t0_ns < 0 or dt_ns <= 0:
            raise ValueError(f"write_stream({stream!r}): need seq >= 0, t0_ns >= 0 and "
                             f"dt_ns > 0 (got {seq}, {t0_ns}, {dt_ns})")
        wanted = array_fields(spec)
        extra = set(fields) - set(wanted) - {n for n, k in spec.fields if not k.endswith("[]")}
        extra -= {"seq", "t0_ns", "dt_ns"}
        if extra:
            raise ValueError(f"write_stream({stream!r}): unknown field(s) {sorted(extra)}; "
                             f"fields: {', '.join(wanted)}")
        added = ADDED_FIELDS.get(stream, ())
        missing = [f for f in wanted if f not in fields and f not in added]
        if missing:
            raise ValueError(f"write_stream({stream!r}): missing field(s) {missing}")
        values: dict = {"seq": seq, "t0_ns": t0_ns, "dt_ns": dt_ns}
        for name, kind in spec.fields[3:]:
            if kind.endswith("[]") and name not in fields:  # an added field left out: none
                continue
            if kind.endswith("[]"):
                a = np.asarray(fields[name], dtype=bool if kind == "bool[]" else "<f8")
                if stream == "modal" and name == "z_modal" and a.ndim == 2:
                    values.setdefault("n_modes", a.shape[1])
                    a = a.ravel()
                if a.ndim != 1:
                    raise ValueError(f"write_stream({stream!r}): {name} must be 1-D, has "
                                     f"shape {a.shape}")
                values[name] = a
            elif name in fields:
                values.setdefault(name, int(fields[name]))
        lengths = {k: v.size for k, v in values.items() if isinstance(v, np.ndarray)}
        if stream == "modal":
            k = int(values.get("n_modes", 0))
            z = lengths.pop("z_modal")
            if (k == 0 and z) or (k and z % k):
                raise ValueError(f"write_stream('modal'): z_modal of {z} values is not a "
                                 f"multiple of n_modes={k}")
            lengths["z_modal rows"] = z // k if k else 0
        if len(set(lengths.values())) > 1:
            raise ValueError(f"write_stream({stream!r}): arrays of unequal length {lengths}")
        n = next(iter(lengths.values()), 0)
        data = b"".join(_schema.encode(spec, values))  # (bulk arrays: see the module notes)
        self._enqueue(("msg", stream, seq, t0_ns, data, t0_ns + n * dt_ns), t0_ns,
                      t0_ns + n * dt_ns)

    def flush(self) -> None:
        """Close the open chunk and hand everything to the operating system; wait for it."""
        with self._cv:
            self._check_usable()
            self._take_locked()
            while (self._queue or self._busy) and self._error is None:
                self._cv.wait()
            self._check_usable()

    def update_config(self, config: dict) -> None:
        """The configuration the metadata record holds, given again before :meth:`close`
        (only with ``metadata_at_close``; the record is written once, at the close)."""
        if not self._metadata_at_close:
            raise ValueError("update_config needs metadata_at_close=True: the metadata record "
                             "is already written")
        self._meta["config_json"] = json.dumps(config, default=_json_default)

    def _add_metadata(self) -> None:
        meta = dict(self._meta)
        meta["crc32"] = metadata_crc(meta)
        self._w.add_metadata(METADATA_NAME, meta)

    def close(self, *, discard: bool = False) -> None:
        """Write the last chunk, the summary and the footer; close the file.  Idempotent.

        With ``discard`` the file is removed instead (a run that never started), before its
        claim is released: no other writer's file of that name is touched.
        """
        if self._w is None:
            return
        with self._cv:
            if self._error is None:
                self._take_locked()
            self._stop = True
            self._cv.notify_all()
        try:
            self._thread.join()
            try:
                if not discard and (self._error is None
                                    or isinstance(self._error, DiskSpaceError)):
                    if self._metadata_at_close:
                        self._add_metadata()
                    self._w.finish()  # (stopped for the disk: a complete file up to there)
            except OSError as exc:
                self._error = exc
            finally:
                self._w = None
                ours = same_file(self._file.fileno(), self.path)
                if discard:
                    if ours:
                        with contextlib.suppress(OSError):
                            self.path.unlink()
                elif not ours and self._error is None:
                    self._error = RecordingError(
                        f"{self.path}: removed or replaced by another program while it was "
                        "recorded; the recording is not there")
                self._file.close()
        finally:
            if self._claim is not None:
                self._claim.release()
        if self._error is not None:
            raise self._failure()

    # -- internals ---------------------------------------------------------------------------
    def _check_usable(self):
        if self._w is None:
            raise ValueError(f"recorder for {self.path} is closed")
        if self._error is not None:
            raise self._failure()

    def _failure(self) -> RecordingError:
        e = self._error
        if isinstance(e, RecordingError):  # (DiskSpaceError, or the file replaced)
            return e
        return RecordingError(f"writing {self.path} failed: {e}")

    def _added(self, t0_ns: int, t_end_ns: int) -> None:
        """Data time of an item added to the open chunk (writer thread)."""
        if self._t0_ns is None:
            self._t0_ns = t0_ns
        self._open_end_ns = max(self._open_end_ns, t_end_ns)

    def _room(self, nbytes: int) -> None:
        """Raise :class:`~vmeter.errors.DiskSpaceError` when adding ``nbytes`` more to the open
        chunk could leave less than the reserve free (writer thread; see the module notes)."""
        if not self._reserve:
            return
        if self._free is None:
            self._free = free_bytes(self.path)
            if self._free is None:
                return  # free space that cannot be told: no reserve
        if self._free - self._pending - nbytes < self._reserve:
            kept_s = (self._open_end_ns - self._t0_ns) / 1e9 if self._t0_ns is not None else 0.0
            free = self._free - self._pending
            raise DiskSpaceError(
                f"{self.path}: recording stopped after {kept_s:.3f} s of data: its next "
                f"{mib(nbytes)} would leave less than the {mib(self._reserve)} it keeps free "
                f"on its disk ({mib(free)} free); the file is complete up to there",
                data_s=kept_s, free_bytes=free, reserve_bytes=self._reserve)

    def _flush_chunk(self) -> None:
        """Close the open chunk and write it to the operating system (writer thread)."""
        self._w.flush()
        self._pending = 0
        self._free = None  # looked at again before the next item

    def _take_locked(self):
        """Queue the end of the open chunk (the writer thread takes and writes it)."""
        if self._chunk_t0_ns is not None:
            self._queue.append(_TAKE)
            self._cv.notify_all()
        self._chunk_t0_ns = None
        self._pending_since = None

    def _channel(self, stream: str) -> int:
        """The channel of a stream, registered (with its schema) on first use."""
        cid = self._cid.get(stream)
        if cid is None:
            spec = STREAMS[stream]
            sid = self._w.register_schema(spec.schema_name, "protobuf", _schema.schema_bytes())
            cid = self._cid[stream] = self._w.register_channel(spec.topic, "protobuf", sid)
        return cid

    def _block_messages(self, block: MeterBlock) -> list[tuple[int, int, bytes]]:
        """``(channel, log time, data)`` of the messages of one block, in writing order (writer
        thread).

        The full-rate streams' messages are assembled by the packed encoder (the header fields
        encoded once per rate, each array copied once, by numpy, from the block), the others by
        protobuf's message classes; the bytes are those of :func:`vmeter.io.schema.encode` on
        :func:`vmeter.io.fields.block_messages`.
        """
        seq = block.seq
        t_out = block.out_t0_ns if block.n_out else block.t0_ns
        heads: dict = {}
        out = []
        for spec, t0_ns, dt_ns, ints, groups in block_sources(block):
            if spec.rate == "full":
                key = (t0_ns, dt_ns)
                head = heads.get(key)
                if head is None:
                    head = heads[key] = _schema.encode_header(seq, t0_ns, dt_ns)
                if ints:
                    head = head + _schema.encode_scalars(spec, ints)
                data = self._encoder.encode(spec.stream, head, _schema.array_tags(spec), groups)
                log_time = block.t0_ns
            else:
                values = {"seq": seq, "t0_ns": t0_ns, "dt_ns": dt_ns, **ints}
                rows = (row for g in groups for row in g)
                values.update(zip(array_fields(spec), rows))
                data = _schema.encode_pb(spec, values)
                log_time = t_out
            out.append((self._channel(spec.stream), log_time, data))
        ev_spec = STREAMS["events"]
        ev_cid = self._channel("events")  # a meter recording has the topic, events or not
        for e in block.events:
            data = _schema.encode_pb(ev_spec, {"seq": seq, "t_ns": e.t_ns, "kind": e.kind,
                                               "detail": e.detail})
            out.append((ev_cid, max(int(e.t_ns), 0), data))
        return out

    def _add(self, seq: int, messages: list[tuple[int, int, bytes]]) -> None:
        """Add messages to the open chunk, all or none (writer thread)."""
        nbytes = sum(31 + len(d) for _, _, d in messages)  # with the Message record headers
        self._room(nbytes)
        seq32 = seq & 0xFFFF_FFFF  # the MCAP sequence field is uint32
        for cid, log_time, data in messages:
            self._w.add_message(cid, log_time=log_time, data=data, publish_time=log_time,
                                sequence=seq32)
        self._pending += nbytes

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
                    self._flush_chunk()
                elif isinstance(item, tuple):
                    _, stream, seq, log_time, data, t_end = item
                    self._add(seq, [(self._channel(stream), log_time, data)])
                    self._added(log_time, t_end)
                else:
                    self._add(item.seq, self._block_messages(item))
                    self._added(item.t0_ns, item.t0_ns + item.n_samples * item.dt_ns)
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

_COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "": CompressionType.NONE}

#: A chunk is closed at this size (uncompressed) even before its flush time.
_MAX_CHUNK_BYTES = 64 << 20


