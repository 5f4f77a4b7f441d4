"""Bounded parsers of MCAP records, for :mod:`vmeter.io._scan` and :mod:`vmeter.io.reader`.

Every byte of a file is untrusted: each length is checked against the bytes that hold it
before anything is sliced or allocated, every string is decoded with a guard, every CRC that is
not 0 is checked, and every failure is a :class:`RecordError` (a ValueError) naming what is
wrong.  Only the MCAP specification is followed here; nothing of the ``mcap`` package is used
(its readers raise other errors on damage: see ``docs/design/recording.md``, where the two are
compared, and ``tests/test_mcap_reader_agrees.py``, which holds this reader to mcap's on sound
files).
"""

from __future__ import annotations

import struct
import zlib
from typing import NamedTuple

import lz4.frame
import zstandard

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = (
    0x01, 0x02, 0x03, 0x04, 0x05, 0x06)
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = (
    0x0B, 0x0C, 0x0D, 0x0E, 0x0F)
#: Chunks whose stated uncompressed size is above this are refused (no absurd allocation).
MAX_CHUNK_BYTES = 1 << 30

_REC = struct.Struct("<BQ")


def _one_line(exc, limit: int = 200) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit] + "..."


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
    sequence: int = 0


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
    sequence = b.u32()
    log_time = b.u64()
    b.u64()  # publish time
    return ChunkMessage(cid, log_time, b.rest(), sequence)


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
            declared = lz4.frame.get_frame_info(data)["content_size"]
            if declared and declared != usize:
                raise RecordError(f"chunk's lz4 frame holds {declared} bytes, its record says "
                                  f"{usize}")
            if declared:  # (the size is known and bounded: one allocation, the fast call)
                return lz4.frame.decompress(data)
            d = lz4.frame.LZ4FrameDecompressor()
            out = d.decompress(data, max_length=usize)
        except RuntimeError as exc:
            raise RecordError(f"lz4: {_one_line(exc)}") from None
        if not d.eof:
            raise RecordError(f"chunk's lz4 frame holds more than the {usize} bytes its record "
                              "says, or is cut off")
        return out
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
