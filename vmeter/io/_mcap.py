"""A small MCAP writer tuned for few, large messages and frequent chunk flushes, and bounded
parsers of MCAP records for reading (no mcap internals; see "reading" below).

Why not :class:`mcap.writer.Writer`: it compresses at zstd's default level 3, computes a crc32
of every chunk and copies every message through a ``BytesIO`` three times.  On the float64 noise
of a meter, zstd level 3 compresses to 0.80 of the raw size at ~450 MB/s, level 1 to 0.83 at
~550-700 MB/s and the fast level -1 to 0.85 at ~1800-2300 MB/s (measured on a faster machine).
On a 2-core znver3 a whole 60 s chunked recording (48 MB of records, 41 % after zstd: the still
casing axes and constant streams compress, the noise does not) took 27 ms at -1 and ~18 ms at
-100 (0.5 % bigger files), against 17 ms for zlib's crc32 alone, so this writer uses level -100
by default and the zstd frame checksum (XXH64) instead of the crc32.

The hot path: a block's messages are assembled straight into one reused chunk buffer
(:meth:`McapFileWriter.add_packed`: precomputed layouts, one numpy copy per block attribute,
no per-element Python); the chunk is compressed from that buffer.  The record classes of the
``mcap`` package are used for everything else.  Schema, Channel, Metadata and Attachment records
are written unchunked at the start of the data section (so a truncated file still has them),
and a chunk is closed only when told to (:meth:`McapFileWriter.flush_chunk`).  Files are read
back in the tests by the ``mcap`` package's readers and by Rerun.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import NamedTuple

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from vmeter.io.schema import _len_varint  # the protobuf length prefix (cached)

MAGIC = b"\x89MCAP0\r\n"


class PendingChunk(NamedTuple):
    """A chunk taken from the writer, waiting to be compressed and written.

    ``data`` is a view of the writer's chunk buffer: write the chunk before adding messages.
    """

    data: np.ndarray
    index: dict
    start: int
    end: int


class ZeroFilledRows:
    """A ``(k, n)`` float64 group for :meth:`McapFileWriter.add_packed` whose rows are zero but
    for those given: the still casing axes of a block written without building its (n, k)
    array.  Iterating gives the k rows (zeros made for the others)."""

    __slots__ = ("shape", "rows")
    dtype = np.dtype("<f8")
    itemsize = 8

    def __init__(self, k: int, n: int, rows: dict):
        self.shape = (int(k), int(n))
        self.rows = rows  # row index -> 1-D array of n values (any stride)

    def __iter__(self):
        k, n = self.shape
        for i in range(k):
            r = self.rows.get(i)
            yield np.zeros(n) if r is None else np.asarray(r, "<f8")

    def copy_to(self, dst: np.ndarray) -> None:
        """Write the group into ``dst`` (k, n)."""
        for i in range(self.shape[0]):
            r = self.rows.get(i)
            dst[i] = 0.0 if r is None else r


_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log_time, publish_time
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, crc


def _packed_layout(tags: tuple[bytes, ...], groups: list) -> tuple:
    """(size, header positions, header bytes, per group (offset, shape, strides)) of the packed
    array fields of one message; a group's offset is -1 when its fields are all empty."""
    at, hdr, places = [], [], []
    pos = 0
    fields = iter(tags)
    for g in groups:
        k, n = g.shape
        nb = n * g.itemsize
        ftags = [next(fields) for _ in range(k)]
        if not nb:
            places.append((-1, None, None))
            continue
        heads = [t + _len_varint(nb) for t in ftags]
        hl = len(heads[0])
        if any(len(h) != hl for h in heads):
            raise ValueError("fields of one group need tags of one length")
        places.append((pos + hl, (k, n), (hl + nb, g.itemsize)))
        for h in heads:
            at.extend(range(pos, pos + hl))
            hdr.extend(h)
            pos += hl + nb
    if not at:
        return pos, None, None, places
    return pos, np.array(at, np.intp), np.array(hdr, np.uint8), places


class McapFileWriter:
    """Write an MCAP file to an open binary file object (``write`` and ``tell`` are used).

    Parameters
    ----------
    fileobj : binary file
        Where the file goes.
    zstd_level : int
        zstd level of the chunks (``compression="zstd"``).
    library : str
        The Header record's ``library``.
    compression : {"zstd", ""}
        Chunk compression.  ``"zstd"`` chunks carry a zstd frame checksum (XXH64) and leave
        the MCAP ``uncompressed_crc`` 0; uncompressed chunks (``""``) carry the crc32.
    """

    def __init__(self, fileobj, *, zstd_level: int = -100, library: str = "vmeter",
                 compression: str = "zstd"):
        if compression not in ("zstd", ""):
            raise ValueError(f"chunk compression must be 'zstd' or '', not {compression!r}")
        self._f = fileobj
        self._compression = compression
        # the frame checksum (XXH64, faster than crc32 here) guards each chunk's content; the
        # MCAP uncompressed_crc is then left 0 ("not computed")
        self._zstd = zstandard.ZstdCompressor(level=zstd_level, write_checksum=True)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._n_messages = 0
        self._t_start = None
        self._t_end = 0
        self._layouts: dict[tuple, tuple] = {}  # add_packed's, by channel and shapes
        self._buf = np.empty(1 << 20, np.uint8)  # the open chunk's records, reused
        self._mv = memoryview(self._buf)
        self._reset_chunk()
        self._f.write(MAGIC)
        self._write_records(Header(profile="", library=library))

    # -- unchunked records -------------------------------------------------------------------
    def _write_records(self, *records) -> tuple[int, int]:
        b = RecordBuilder()
        for r in records:
            r.write(b)
        data = b.end()
        offset = self._f.tell()
        self._f.write(data)
        return offset, len(data)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        self._schemas[sid] = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._write_records(self._schemas[sid])
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: dict | None = None) -> int:
        cid = len(self._channels) + 1
        self._channels[cid] = Channel(id=cid, topic=topic, message_encoding=message_encoding,
                                      metadata=dict(metadata or {}), schema_id=schema_id)
        self._write_records(self._channels[cid])
        return cid

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset, length = self._write_records(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0,
                       create_time: int = 0) -> None:
        offset, length = self._write_records(Attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type,
            data=data))
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=length, log_time=log_time, create_time=create_time,
            data_size=len(data), name=name, media_type=media_type))

    # -- chunked messages --------------------------------------------------------------------
    def _reset_chunk(self):
        self._size = 0
        self._index: dict[int, list] = defaultdict(list)
        self._c_start = None
        self._c_end = 0

    @property
    def pending_bytes(self) -> int:
        """Uncompressed bytes in the open chunk."""
        return self._size

    def _reserve(self, n: int) -> None:
        """Room for ``n`` more bytes in the chunk buffer."""
        need = self._size + n
        if need > self._buf.size:
            buf = np.empty(max(need, 2 * self._buf.size), np.uint8)
            buf[:self._size] = self._buf[:self._size]
            self._buf, self._mv = buf, memoryview(buf)

    def _open_message(self, channel_id: int, log_time: int, sequence: int, length: int) -> int:
        """Write a Message record's header for ``length`` data bytes; return where they go."""
        self._reserve(31 + length)
        pos = self._size
        self._index[channel_id].append((log_time, pos))
        _MSG_HEAD.pack_into(self._mv, pos, 0x05, 22 + length, channel_id,
                            sequence & 0xFFFFFFFF, log_time, log_time)
        self._size = pos + 31 + length
        if self._c_start is None or log_time < self._c_start:
            self._c_start = log_time
        if log_time > self._c_end:
            self._c_end = log_time
        self._counts[channel_id] += 1
        self._n_messages += 1
        return pos + 31

    def add_message(self, channel_id: int, log_time: int, parts: list, sequence: int = 0):
        """Append a message whose data is ``b"".join(parts)`` to the open chunk (copied now)."""
        pos = self._open_message(channel_id, log_time, sequence, sum(map(len, parts)))
        mv = self._mv
        for p in parts:
            n = len(p)
            mv[pos:pos + n] = p
            pos += n

    def add_packed(self, channel_id: int, log_time: int, sequence: int, head: bytes,
                   tags: tuple[bytes, ...], groups: list) -> None:
        """Append a protobuf message: ``head`` (its scalar fields, encoded), then packed arrays.

        Parameters
        ----------
        head : bytes
            The encoded fields before the arrays.
        tags : tuple of bytes
            The tag of every array field, in order.
        groups : list of ndarray or ZeroFilledRows
            The array fields' values, 2-D ``(k, n)`` arrays (``<f8`` or ``uint8``, any
            strides) of ``k`` consecutive fields each.  Empty fields are left out (proto3).

        Notes
        -----
        The layout of the message's array part (where each field's tag, length and values go)
        is computed once per channel and shape; then the field headers are written by one
        numpy index assignment and each group's values by one numpy copy, from the caller's
        arrays straight into the chunk buffer.
        """
        key = (channel_id, *[g.shape for g in groups])
        lay = self._layouts.get(key)
        if lay is None:
            lay = self._layouts[key] = _packed_layout(tags, groups)
        size, hdr_at, hdr, places = lay
        nh = len(head)
        pos = self._open_message(channel_id, log_time, sequence, nh + size)
        self._mv[pos:pos + nh] = head
        pos += nh
        buf = self._buf
        if hdr_at is not None:
            buf[pos:pos + size][hdr_at] = hdr
        for g, (off, shape, strides) in zip(groups, places):
            if off >= 0:
                dst = np.ndarray(shape, g.dtype, buf, pos + off, strides)
                if isinstance(g, ZeroFilledRows):
                    g.copy_to(dst)
                else:
                    dst[...] = g

    def take_chunk(self) -> PendingChunk | None:
        """Take the open chunk (None when empty); a new one is opened in the same buffer, so
        write the taken one (:meth:`write_chunk`) before adding messages."""
        if not self._size:
            return None
        pc = PendingChunk(self._buf[:self._size], self._index, self._c_start, self._c_end)
        self._reset_chunk()
        return pc

    def write_chunk(self, pc: PendingChunk) -> None:
        """Compress and write a taken chunk and its message indexes, then flush the file.

        Chunks must be written in the order they were taken; only one thread may call this.
        """
        raw = pc.data
        usize = raw.size
        if self._compression == "zstd":
            body = self._zstd.compress(raw)  # releases the GIL, as does write
            crc = 0
        else:
            body = raw
            crc = zlib.crc32(raw)  # releases the GIL
        comp_name = self._compression.encode()
        head = _CHUNK_HEAD.pack(0x06, 8 + 8 + 8 + 4 + 4 + len(comp_name) + 8 + len(body),
                                pc.start, pc.end, usize, crc)
        head += struct.pack("<I", len(comp_name)) + comp_name + struct.pack("<Q", len(body))
        chunk_offset = self._f.tell()
        chunk_length = len(head) + len(body)
        offsets = {}
        idx = []
        at = chunk_offset + chunk_length
        for cid, recs in pc.index.items():
            k = len(recs)
            flat = [v for r in recs for v in r]
            rec = struct.pack(f"<BQHI{2 * k}Q", 0x07, 6 + 16 * k, cid, 16 * k, *flat)
            offsets[cid] = at
            at += len(rec)
            idx.append(rec)
        idx = b"".join(idx)
        self._f.write(head)
        self._f.write(body)
        self._f.write(idx)
        self._f.flush()  # to the operating system: survives a SIGKILL of this process
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=pc.start, message_end_time=pc.end,
            chunk_start_offset=chunk_offset, chunk_length=chunk_length,
            message_index_offsets=offsets, message_index_length=len(idx),
            compression=self._compression, compressed_size=len(body), uncompressed_size=usize))
        self._t_start = pc.start if self._t_start is None else min(self._t_start, pc.start)
        self._t_end = max(self._t_end, pc.end)

    def drop_chunk(self, pc: PendingChunk) -> None:
        """Forget a taken chunk that will not be written: its messages leave the counts that
        :meth:`finish` writes into the summary."""
        for cid, recs in pc.index.items():
            self._counts[cid] -= len(recs)
            self._n_messages -= len(recs)
            if not self._counts[cid]:
                del self._counts[cid]

    def flush_chunk(self) -> None:
        """Take and write the open chunk now (single-threaded use)."""
        pc = self.take_chunk()
        if pc is not None:
            self.write_chunk(pc)

    # -- end ---------------------------------------------------------------------------------
    def finish(self) -> None:
        """Write the last chunk, the summary section and the footer."""
        self.flush_chunk()
        self._write_records(DataEnd(data_section_crc=0))
        summary_start = self._f.tell()
        b = RecordBuilder()
        offsets = []

        def group(opcode, records):
            start = b.count
            for r in records:
                r.write(b)
            if b.count > start:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start +
                                             start, group_length=b.count - start))

        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._n_messages, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._t_start or 0, message_end_time=self._t_end,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), crc)
        b = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=offset_start,
               summary_crc=crc).write(b)
        self._f.write(summary + b.end() + MAGIC)
        self._f.flush()


# -- reading: bounded record parsers ---------------------------------------------------------
#
# Every byte of a file is untrusted: each length is checked against the bytes that hold it
# before anything is sliced or allocated, every string is decoded with a guard, and every
# failure is a RecordError (a ValueError) naming what is wrong.  No mcap internals are used.

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = (
    0x0B, 0x0C, 0x0D, 0x0E, 0x0F)
#: Chunks whose stated uncompressed size is above this are refused (no absurd allocation).
MAX_CHUNK_BYTES = 1 << 30

_REC = struct.Struct("<BQ")


class RecordError(ValueError):
    """A record that is cut off, corrupt, or holds something impossible."""


class TruncatedError(RecordError):
    """The file ends inside a record (a killed writer), as opposed to damage."""


class _Buf:
    """A cursor over one record body; every read is bounds-checked."""

    __slots__ = ("mv", "pos", "what")

    def __init__(self, mv, what: str):
        self.mv = mv
        self.pos = 0
        self.what = what

    def _take(self, n: int):
        end = self.pos + n
        if n < 0 or end > len(self.mv):
            raise RecordError(f"{self.what} record is cut off")
        out = self.mv[self.pos:end]
        self.pos = end
        return out

    def u16(self) -> int:
        return int.from_bytes(self._take(2), "little")

    def u32(self) -> int:
        return int.from_bytes(self._take(4), "little")

    def u64(self) -> int:
        return int.from_bytes(self._take(8), "little")

    def string(self) -> str:
        raw = self._take(self.u32())
        try:
            return bytes(raw).decode("utf-8")
        except UnicodeDecodeError:
            raise RecordError(f"{self.what} record holds a string that is not UTF-8") from None

    def bytes32(self):
        return self._take(self.u32())

    def bytes64(self):
        return self._take(self.u64())

    def str_map(self) -> dict[str, str]:
        sub = _Buf(self._take(self.u32()), self.what)
        out = {}
        while sub.pos < len(sub.mv):
            k = sub.string()
            out[k] = sub.string()
        return out

    def rest(self):
        return self._take(len(self.mv) - self.pos)


class SchemaRec(NamedTuple):
    id: int
    name: str
    encoding: str
    data: bytes


class ChannelRec(NamedTuple):
    id: int
    schema_id: int
    topic: str
    message_encoding: str


class AttachmentRec(NamedTuple):
    name: str
    media_type: str
    data: bytes


class FooterRec(NamedTuple):
    summary_start: int
    summary_offset_start: int
    summary_crc: int


class ChunkMessage(NamedTuple):
    """A message; ``data`` is a memoryview into its record (or its decompressed chunk)."""

    channel_id: int
    log_time: int
    data: memoryview


def parse_schema(mv) -> SchemaRec:
    b = _Buf(mv, "Schema")
    return SchemaRec(b.u16(), b.string(), b.string(), bytes(b.bytes32()))


def parse_channel(mv) -> ChannelRec:
    b = _Buf(mv, "Channel")
    rec = ChannelRec(b.u16(), b.u16(), b.string(), b.string())
    b.str_map()  # channel metadata: checked, unused
    return rec


def parse_message(mv) -> ChunkMessage:
    b = _Buf(mv, "Message")
    cid = b.u16()
    b.u32()  # sequence
    log_time = b.u64()
    b.u64()  # publish time
    return ChunkMessage(cid, log_time, b.rest())


def parse_metadata(mv) -> tuple[str, dict[str, str]]:
    b = _Buf(mv, "Metadata")
    return b.string(), b.str_map()


def parse_attachment(mv) -> AttachmentRec:
    """An Attachment record; its CRC (of everything before it) is checked when not 0."""
    b = _Buf(mv, "Attachment")
    b.u64()  # log time
    b.u64()  # create time
    name = b.string()
    media_type = b.string()
    data = bytes(b.bytes64())
    end = b.pos
    crc = b.u32()
    if crc and zlib.crc32(mv[:end]) != crc:
        raise RecordError(f"attachment {name!r} fails its CRC check")
    return AttachmentRec(name, media_type, data)


def parse_statistics_count(mv) -> int:
    """The message count of a Statistics record."""
    return _Buf(mv, "Statistics").u64()


def parse_footer(mv) -> FooterRec:
    b = _Buf(mv, "Footer")
    return FooterRec(b.u64(), b.u64(), b.u32())


def _decompress(compression: str, data, usize: int) -> bytes:
    if usize > MAX_CHUNK_BYTES:
        raise RecordError(f"chunk claims {usize} uncompressed bytes (limit {MAX_CHUNK_BYTES})")
    if compression == "zstd":
        try:
            declared = zstandard.frame_content_size(data)
        except zstandard.ZstdError as exc:
            raise RecordError(f"zstd: {exc}") from None
        if declared >= 0 and declared != usize:
            raise RecordError(f"chunk's zstd frame holds {declared} bytes, its record says {usize}")
        try:
            return _decompressor.decompress(data, max_output_size=usize)
        except zstandard.ZstdError as exc:
            raise RecordError(f"zstd: {exc}") from None
    if compression == "":
        return bytes(data)
    if compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise RecordError("an lz4-compressed chunk needs the lz4 package "
                              "(pip install lz4)") from None
        try:
            return lz4.frame.decompress(bytes(data))
        except RuntimeError as exc:
            raise RecordError(f"lz4: {exc}") from None
    raise RecordError(f"unknown chunk compression {compression[:20]!r}")


_decompressor = zstandard.ZstdDecompressor()


def chunk_messages(mv) -> tuple[list[ChunkMessage], list]:
    """Decompress the body of a Chunk record and split it: (messages, schemas and channels).

    The chunk's CRC is checked when not 0; records are parsed with bounds checks.
    """
    b = _Buf(mv, "Chunk")
    b.u64()  # message start time
    b.u64()  # message end time
    usize = b.u64()
    crc = b.u32()
    compression = b.string()
    raw = _decompress(compression, b.bytes64(), usize)
    if len(raw) != usize:
        raise RecordError("decompressed chunk has the wrong size")
    if crc and zlib.crc32(raw) != crc:
        raise RecordError("chunk fails its CRC check")
    rmv = memoryview(raw)
    msgs: list[ChunkMessage] = []
    other: list = []
    pos, n = 0, len(raw)
    while pos < n:
        if pos + 9 > n:
            raise RecordError("record header cut off inside a chunk")
        op, length = _REC.unpack_from(rmv, pos)
        body = pos + 9
        end = body + length
        if end > n:
            raise RecordError("record cut off inside a chunk")
        if op == OP_MESSAGE:
            msgs.append(parse_message(rmv[body:end]))
        elif op == OP_SCHEMA:
            other.append(parse_schema(rmv[body:end]))
        elif op == OP_CHANNEL:
            other.append(parse_channel(rmv[body:end]))
        pos = end
    return msgs, other


def read_record_head(f, pos: int, size: int) -> tuple[int, int] | None:
    """(opcode, body length) of the record at ``pos``; None when the file ends there.

    Raises RecordError when the header or the body would run past the end of the file.
    """
    if pos == size:
        return None
    if pos + 9 > size:
        raise TruncatedError(f"record header at offset {pos} is cut off (file ends)")
    f.seek(pos)
    op, length = _REC.unpack(f.read(9))
    if length > size - pos - 9:
        raise TruncatedError(f"record at offset {pos} (opcode 0x{op:02x}, {length} bytes) is cut "
                          "off (file ends)")
    return op, length
