"""One pass over an MCAP file: check every record and message, index the sound ones.

Private to :mod:`vmeter.io.reader` (see its notes).  Every length is checked before it is
used, every string decoded with a guard; damage is a :class:`vmeter.io._mcap.RecordError` that
ends the pass (recorded in :attr:`_Scan.stop`), or a note when the record can be set aside.
"""

from __future__ import annotations

import zlib
from pathlib import Path

from vmeter.errors import RecordingError
from vmeter.io import _mcap
from vmeter.io import schema as _schema
from vmeter.io.fields import sample_count
from vmeter.io.schema import BY_TOPIC, STREAMS

# sane bounds for times read from a file (int64 arithmetic must not overflow)
_MAX_T_NS = 1 << 62
_MAX_DT_NS = 1 << 40

def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + "..."


class _StreamIndex:
    """Where the messages of one stream are, and their headers (lists, appended in order)."""

    __slots__ = ("seg", "pos", "seq", "t0", "dt", "n", "n_modes", "skipped", "events")

    def __init__(self):
        self.seg: list[int] = []  # segment (chunk or unchunked message) number
        self.pos: list[int] = []  # message number within the segment
        self.seq: list[int] = []
        self.t0: list[int] = []
        self.dt: list[int] = []
        self.n: list[int] = []
        self.n_modes: int | None = None
        self.skipped = 0
        self.events: list[tuple[int, int, str, str]] = []  # (seq, t_ns, kind, detail)


class _Scan:
    """What one pass over a file found."""

    def __init__(self):
        self.segments: list[tuple[int, int, bool]] = []  # (body offset, length, is_chunk)
        self.schemas: dict[int, _mcap.SchemaRec] = {}
        self.channels: dict[int, _mcap.ChannelRec] = {}
        self.streams: dict[str, _StreamIndex] = {}
        self.cid_stream: dict[int, str] = {}
        self.foreign: set[str] = set()
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, _mcap.AttachmentRec] = {}
        self.n_messages = 0  # every message seen (ours, foreign, skipped)
        self.n_data_messages = 0  # ours, kept
        self.n_chunks = 0
        self.stats_count: int | None = None
        self.footer_ok = False
        self.stop: str | None = None  # why the scan stopped early
        self.truncated = False  # ... because the file ends inside a record
        self.notes: list[str] = []  # damage that was set aside


def _check_channel(path: Path, scan: _Scan, cid: int) -> str | None:
    """The stream of a channel when it is a vmeter topic with our schema; raise when it is a
    vmeter topic with another schema; None for a foreign topic."""
    ch = scan.channels[cid]
    spec = BY_TOPIC.get(ch.topic)
    if spec is None:
        scan.foreign.add(ch.topic)
        return None
    sch = scan.schemas.get(ch.schema_id)
    if (sch is None or ch.message_encoding != "protobuf" or sch.encoding != "protobuf"
            or sch.name != spec.schema_name):
        got = ("no schema" if sch is None
               else f"schema {_one_line(sch.name, 60)!r} ({_one_line(sch.encoding, 30)})")
        raise RecordingError(
            f"{path}: topic {ch.topic} has {got}, message encoding "
            f"{_one_line(ch.message_encoding, 30)!r}; expected {spec.schema_name} (protobuf)")
    problem = _schema.check_schema(spec, sch.data)
    if problem:
        raise RecordingError(f"{path}: topic {ch.topic}: {problem}")
    if spec.stream in scan.streams and scan.cid_stream.get(cid) != spec.stream:
        raise RecordingError(f"{path}: topic {ch.topic} appears on two channels")
    scan.streams.setdefault(spec.stream, _StreamIndex())
    return spec.stream


def _add_message(path: Path, scan: _Scan, msg: _mcap.ChunkMessage, seg: int, pos: int) -> None:
    """Check one message and index it (raises ValueError for a message that is damaged)."""
    scan.n_messages += 1
    cid = msg.channel_id
    if cid not in scan.cid_stream:
        if cid not in scan.channels:
            raise _mcap.RecordError(f"message on channel {cid}, which has no Channel record")
        scan.cid_stream[cid] = _check_channel(path, scan, cid)
    stream = scan.cid_stream[cid]
    if stream is None:
        return
    spec = STREAMS[stream]
    ix = scan.streams[stream]
    try:
        d = _schema.decode(spec, msg.data)
    except ValueError as exc:
        raise _mcap.RecordError(f"message {len(ix.seq) + ix.skipped} on {spec.topic} does "
                                f"not decode: {exc}") from None
    if spec.rate == "event":
        t = d["t_ns"]
        if not -_MAX_T_NS < t < _MAX_T_NS:
            raise _mcap.RecordError(f"event on {spec.topic} at an impossible time {t} ns")
        ix.events.append((d["seq"], t, d["kind"], d["detail"]))
        ix.seg.append(seg)
        ix.pos.append(pos)
        scan.n_data_messages += 1
        return
    try:
        n = sample_count(spec, d)
    except ValueError as exc:
        raise _mcap.RecordError(f"message on {spec.topic}: {exc}") from None
    t0, dt = d["t0_ns"], d["dt_ns"]
    if n and not (0 <= t0 < _MAX_T_NS and 0 < dt < _MAX_DT_NS and t0 + n * dt < _MAX_T_NS):
        raise _mcap.RecordError(f"message on {spec.topic} has impossible times (t0_ns={t0}, "
                                f"dt_ns={dt}, {n} samples)")
    if n and stream == "modal":
        if ix.n_modes is None:
            ix.n_modes = int(d["n_modes"])
        elif ix.n_modes != int(d["n_modes"]):
            raise _mcap.RecordError(f"n_modes changes within {spec.topic}")
    if n and ix.n:
        # the last message with samples: a message must start at or after its end
        j = len(ix.n) - 1
        while j > 0 and not ix.n[j]:
            j -= 1
        if ix.n[j] and t0 < ix.t0[j] + ix.n[j] * ix.dt[j]:
            ix.skipped += 1  # goes back in time: a duplicated or out-of-order message
            return
    ix.seg.append(seg)
    ix.pos.append(pos)
    ix.seq.append(d["seq"])
    ix.t0.append(t0)
    ix.dt.append(dt)
    ix.n.append(n)
    scan.n_data_messages += 1


def _scan(path: Path, f, size: int) -> _Scan:
    """One pass over the records of a file (see the module notes)."""
    scan = _Scan()
    pos = len(_mcap.MAGIC)
    in_summary = False
    first = True
    while True:
        try:
            head = _mcap.read_record_head(f, pos, size)
        except _mcap.TruncatedError as exc:
            scan.stop, scan.truncated = str(exc), True
            break
        if head is None:
            scan.stop, scan.truncated = "file ends without a footer", True
            break
        op, length = head
        body = pos + 9
        rec_pos = pos
        pos = body + length
        if first and op != _mcap.OP_HEADER:
            scan.stop = "no Header record after the magic bytes"
            break
        first = False
        try:
            if op == _mcap.OP_FOOTER:
                _footer(f, scan, rec_pos, body, length, size)
                break
            if in_summary:
                if op == _mcap.OP_STATISTICS:
                    scan.stats_count = _mcap.parse_statistics_count(_read(f, body, length))
                elif op in (_mcap.OP_SCHEMA, _mcap.OP_CHANNEL):
                    # repeated from the data section, or (a file without messages: its chunk
                    # was never written) only here
                    rec = (_mcap.parse_schema if op == _mcap.OP_SCHEMA
                           else _mcap.parse_channel)(_read(f, body, length))
                    _add_records(path, scan, [rec])
                continue  # indexes
            if op == _mcap.OP_CHUNK:
                msgs, other = _mcap.chunk_messages(_read(f, body, length))
                seg = len(scan.segments)
                _add_records(path, scan, other)
                mark = (scan.n_messages, scan.n_data_messages,
                        {s: (len(ix.seq), len(ix.events), ix.skipped)
                         for s, ix in scan.streams.items()})
                try:
                    for i, m in enumerate(msgs):
                        _add_message(path, scan, m, seg, i)
                except ValueError:
                    _rollback(scan, mark)  # a chunk counts whole or not at all
                    raise
                scan.segments.append((body, length, True))
                scan.n_chunks += 1
            elif op == _mcap.OP_MESSAGE:
                m = _mcap.parse_message(_read(f, body, length))
                _add_message(path, scan, m, len(scan.segments), 0)
                scan.segments.append((body, length, False))
            elif op in (_mcap.OP_SCHEMA, _mcap.OP_CHANNEL):
                rec = (_mcap.parse_schema if op == _mcap.OP_SCHEMA
                       else _mcap.parse_channel)(_read(f, body, length))
                _add_records(path, scan, [rec])
            elif op == _mcap.OP_METADATA:
                try:
                    name, meta = _mcap.parse_metadata(_read(f, body, length))
                    scan.metadata.setdefault(name, meta)
                except ValueError as exc:
                    scan.notes.append(f"a Metadata record is damaged ({exc}): set aside")
            elif op == _mcap.OP_ATTACHMENT:
                try:
                    att = _mcap.parse_attachment(_read(f, body, length))
                    scan.attachments.setdefault(att.name, att)
                except ValueError as exc:
                    scan.notes.append(f"an Attachment record is damaged ({exc}): set aside")
            elif op == _mcap.OP_DATA_END:
                in_summary = True
            elif op in (_mcap.OP_HEADER, _mcap.OP_MESSAGE_INDEX, _mcap.OP_CHUNK_INDEX,
                        _mcap.OP_ATTACHMENT_INDEX, _mcap.OP_METADATA_INDEX,
                        _mcap.OP_SUMMARY_OFFSET, _mcap.OP_STATISTICS) or op >= 0x80:
                pass  # indexes (not needed), private records (skipped, as MCAP says)
            else:
                raise _mcap.RecordError(f"unknown record opcode 0x{op:02x}")
        except ValueError as exc:  # RecordError, DecodeError
            scan.stop = f"record at offset {rec_pos}: {exc}"
            break
    return scan


def _read(f, offset: int, length: int) -> memoryview:
    f.seek(offset)
    buf = f.read(length)
    if len(buf) != length:
        raise _mcap.TruncatedError("file ends inside a record")
    return memoryview(buf)


def _add_records(path: Path, scan: _Scan, records) -> None:
    for r in records:
        if isinstance(r, _mcap.SchemaRec):
            scan.schemas.setdefault(r.id, r)
        elif r.id not in scan.channels:
            scan.channels[r.id] = r
            if BY_TOPIC.get(r.topic) is not None and r.schema_id in scan.schemas:
                scan.cid_stream[r.id] = _check_channel(path, scan, r.id)


def _rollback(scan: _Scan, mark) -> None:
    scan.n_messages, scan.n_data_messages, lens = mark
    for s, ix in scan.streams.items():
        n_seq, n_ev, skipped = lens.get(s, (0, 0, 0))
        for lst in (ix.seg, ix.pos):
            del lst[(n_seq if STREAMS[s].rate != "event" else n_ev):]
        for lst in (ix.seq, ix.t0, ix.dt, ix.n):
            del lst[n_seq:]
        del ix.events[n_ev:]
        ix.skipped = skipped
        if not ix.n:
            ix.n_modes = None


def _footer(f, scan: _Scan, rec_pos: int, body: int, length: int, size: int) -> None:
    foot = _mcap.parse_footer(_read(f, body, length))
    f.seek(body + length)
    if f.read(8) != _mcap.MAGIC or body + length + 8 != size:
        scan.notes.append("the footer is not followed by the closing magic bytes")
        return
    if foot.summary_crc and len(_mcap.MAGIC) <= foot.summary_start <= rec_pos:
        summary = _read(f, foot.summary_start, rec_pos - foot.summary_start)
        crc = zlib.crc32(summary)
        crc = zlib.crc32(bytes([_mcap.OP_FOOTER]) + (20).to_bytes(8, "little")
                         + foot.summary_start.to_bytes(8, "little")
                         + foot.summary_offset_start.to_bytes(8, "little"), crc)
        if crc != foot.summary_crc:
            scan.notes.append("the summary section fails its CRC check")
            return
    scan.footer_ok = True
