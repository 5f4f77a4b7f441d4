"""MCAP files written by other tools: a numeric field of a JSON, protobuf or ROS 2 message is a
channel, addressed ``TOPIC:FIELD.PATH`` (``/imu:linear_acceleration.y``; a list element as
``covariance[4]``).

Messages are decoded with mcap-ros2-support (``ros2msg`` schemas, CDR), mcap-protobuf-support
(protobuf) or :mod:`json` (``json`` messages), and timed by their log time, or by a field of
each message (``time_field``, ``vmeter import --time header.stamp``): a number of seconds or a
time struct (``sec`` + ``nanosec`` as ROS 2's ``builtin_interfaces/Time``, ``secs`` + ``nsecs``,
``seconds`` + ``nanos``), read in whole nanoseconds.  A sensor's own stamps are what its samples
were taken at; the log time is when the logger received them, with the transport's jitter.
One message gives one sample per channel, so the samples are as uniform as the timing is: the
importer resamples them onto a uniform grid when they are not.  The file must be complete
(footer and summary): a truncated MCAP is refused.

ROS 2 service event topics (``…/_service_event``, schema ``pkg/srv/Name_Event``) and event
topics (schemas ``…Event``, such as ``/parameter_events``) are listed as such, one row each
without channels: they record calls and changes, not signals.
"""

from __future__ import annotations

import contextlib
import io
import json
import re

import numpy as np

from vmeter.errors import InputDataError
from vmeter.io.foreign import ChannelInfo, Source, require

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
_MAX_LIST = 16  # numeric lists up to this long are listed element by element
_SERVICE_EVENT = re.compile(r"/srv/\w+_Event$")
#: Nanoseconds of stamps a message timed by its own field may be logged late by and still be
#: put in its place (see :meth:`McapSource._flush`).
REORDER_NS = 1_000_000_000
#: (seconds, nanoseconds) field names of the time structs a time field may be.
_STAMP_PARTS = (("sec", "nanosec"), ("secs", "nsecs"), ("sec", "nsec"), ("seconds", "nanos"))


def open(path, *, time_column=None):  # noqa: A001
    """Open another tool's MCAP file, timed by the message field ``time_column`` (a path such as
    ``header.stamp``) if given, else by log time."""
    return McapSource(path, time_field=time_column)


def _kind(topic: str, schema_name: str) -> str:
    """What a topic records when it is not a signal: a service's calls or events; else ""."""
    if topic.endswith("/_service_event") or _SERVICE_EVENT.search(schema_name):
        service = topic.removesuffix("/_service_event")
        return (f"service events of {service} (requests and replies"
                f"{', ' + schema_name if schema_name else ''}): not a signal")
    if schema_name.endswith("Event") or topic.endswith("_events"):
        return f"events ({schema_name or topic}): not a signal"
    return ""


def _stamp_ns(v) -> int | None:
    """Nanoseconds of a time field: a number of seconds or a (seconds, nanoseconds) struct."""
    if _is_num(v):
        f = float(v)
        return round(f * 1e9) if np.isfinite(f) else None
    fields = dict(_fields(v))
    for s, ns in _STAMP_PARTS:
        if s in fields and ns in fields and _is_num(fields[s]) and _is_num(fields[ns]):
            return int(fields[s]) * 1_000_000_000 + int(fields[ns])
    return None


def _fields(obj):
    """(name, value) pairs of a decoded message: dict, protobuf or ROS 2 dynamic class."""
    if isinstance(obj, dict):
        return list(obj.items())
    desc = getattr(obj, "DESCRIPTOR", None)
    if desc is not None and hasattr(desc, "fields"):
        return [(f.name, getattr(obj, f.name)) for f in desc.fields]
    slots = getattr(obj, "__slots__", None)
    if slots:
        return [(s, getattr(obj, s)) for s in slots]
    return []


def _is_num(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _leaves(obj, prefix="", depth=0):
    if depth > 8:
        return
    for name, v in _fields(obj):
        path = f"{prefix}{name}"
        if _is_num(v):
            yield path
        elif isinstance(v, (list, tuple, np.ndarray)) or (
                hasattr(v, "__len__") and hasattr(v, "__getitem__") and not isinstance(
                    v, (str, bytes, dict)) and not _fields(v)):
            if 0 < len(v) <= _MAX_LIST and all(_is_num(x) for x in v):
                for i in range(len(v)):
                    yield f"{path}[{i}]"
        elif not isinstance(v, (str, bytes, bool)) and v is not None:
            yield from _leaves(v, path + ".", depth + 1)


def _getter(path: str):
    parts = []
    for p in path.split("."):
        m = _PART.match(p)
        if not m:
            return None
        parts.append((m.group(1), None if m.group(2) is None else int(m.group(2))))

    def get(obj):
        for name, idx in parts:
            obj = obj[name] if isinstance(obj, dict) else getattr(obj, name)
            if idx is not None:
                obj = obj[idx]
        return obj
    return get


class McapSource(Source):
    """Another tool's MCAP file: each numeric field of a topic is a channel, ``topic:field``."""

    format = "mcap"

    def __init__(self, path, *, time_field: str | None = None, **_):
        super().__init__(path)
        self.time_field = time_field
        self._time_get = None
        if time_field is not None:
            self._time_get = _getter(time_field)
            if self._time_get is None:
                raise self.error(f"`time_column` {time_field}: not a field path (e.g. header.stamp)")
        from mcap.reader import make_reader

        self._file = self.path.open("rb")
        try:
            self._r = make_reader(self._file)
            summary = self._r.get_summary()
        except Exception as exc:  # noqa: BLE001
            self.close()
            raise self.error(f"not a complete MCAP file ({_first_line(exc)})") from None
        if summary is None or summary.statistics is None:
            self.close()
            raise self.error("truncated or damaged MCAP file (no summary); only complete files "
                             "are imported")
        from vmeter.io.schema import BY_TOPIC

        if any(c.topic in BY_TOPIC for c in summary.channels.values()):
            self.close()
            raise self.error("is a vmeter recording already; it needs no import")
        self._summary = summary
        self._decoders: dict = {}
        self._listing: list[ChannelInfo] | None = None

    def close(self):
        """Close the MCAP file."""
        f = getattr(self, "_file", None)
        if f is not None:
            f.close()
            self._file = None

    def _decoder(self, schema, channel):
        key = channel.id
        if key in self._decoders:
            return self._decoders[key]
        enc = channel.message_encoding
        dec = None
        if enc == "json":
            def dec(data):
                return json.loads(bytes(data).decode("utf-8"))
        elif enc == "cdr":
            ros2 = require("mcap_ros2.decoder", "ROS 2 messages in MCAP files")
            said = io.StringIO()
            try:  # its message-definition parser prints to sys.stderr before it raises
                with contextlib.redirect_stderr(said):
                    dec = ros2.DecoderFactory().decoder_for(enc, schema)
            except Exception as exc:  # noqa: BLE001 - a damaged schema raises many kinds
                what = _first_line(exc) if str(exc).strip() else (
                    said.getvalue().strip().splitlines() or [type(exc).__name__])[0]
                raise self.error(f"topic {channel.topic}: damaged ROS 2 message definition "
                                 f"({what})") from None
        elif enc == "protobuf":
            try:
                from mcap_protobuf.decoder import DecoderFactory
            except ImportError:
                raise self.error("decoding protobuf messages needs mcap-protobuf-support "
                                 "(pip install mcap-protobuf-support)") from None
            dec = DecoderFactory().decoder_for(enc, schema)
        if dec is None:
            raise self.error(f"topic {channel.topic}: cannot decode message encoding {enc!r} "
                             f"(schema {getattr(schema, 'encoding', None)!r})")
        self._decoders[key] = dec
        return dec

    def _iter(self, topics):
        try:
            for schema, channel, message in self._r.iter_messages(topics=topics,
                                                                   log_time_order=True):
                yield channel, message, self._decoder(schema, channel)(message.data)
        except Exception as exc:  # noqa: BLE001
            if isinstance(exc, InputDataError):
                raise
            raise self.error(f"damaged MCAP file or message ({_first_line(exc)})") from None

    def channels(self):
        """The numeric fields of each topic with messages, from the summary and a first message."""
        if self._listing is None:
            counts = self._summary.statistics.channel_message_counts
            out = []
            how = (f"timed by its field {self.time_field}" if self.time_field
                   else "timed by log time")
            for cid, ch in sorted(self._summary.channels.items()):
                n = counts.get(cid, 0)
                if not n:
                    continue
                schema = self._summary.schemas.get(ch.schema_id)
                kind = _kind(ch.topic, getattr(schema, "name", "") or "")
                if kind:
                    out.append(ChannelInfo(f"{ch.topic}:", n, None, "", kind))
                    continue
                try:
                    _, _, decoded = next(self._iter([ch.topic]))
                except StopIteration:
                    continue
                except Exception as exc:  # noqa: BLE001
                    out.append(ChannelInfo(f"{ch.topic}:", n, None, "", str(exc)))
                    continue
                for leaf in _leaves(decoded):
                    out.append(ChannelInfo(f"{ch.topic}:{leaf}", n, None, "",
                                           f"one sample per message, {how}"))
            self._listing = out
        return self._listing

    def unknown_channel(self, name):
        """Why a topic's messages cannot be decoded, when ``name`` is on such a topic; else the
        channels the file has."""
        topic = name.partition(":")[0]
        for c in self.channels():
            if c.name == f"{topic}:" and c.note:
                return InputDataError(c.note)
        return super().unknown_channel(name)

    def blocks(self, names, block_samples):
        """Stream the fields ``names`` as timed blocks (see :meth:`Source.blocks`)."""
        by_topic: dict[str, list] = {}
        topics = {c.topic for c in self._summary.channels.values()}
        for n in names:
            topic, sep, field = n.partition(":")
            get = _getter(field) if sep and field else None
            if topic not in topics or get is None:
                raise self.unknown_channel(n)
            by_topic.setdefault(topic, []).append((n, get))
        origin = None if self._time_get else int(self._summary.statistics.message_start_time)
        buf = {n: ([], []) for n in names}
        for channel, message, decoded in self._iter(sorted(by_topic)):
            if self._time_get is None:
                when = message.log_time
            else:
                when = self._stamp(channel.topic, decoded)
                if origin is None:  # times from the first stamp read
                    origin = when
            for n, get in by_topic[channel.topic]:
                try:
                    v = get(decoded)
                except (AttributeError, KeyError, IndexError, TypeError):
                    raise self.unknown_channel(n) from None
                if not _is_num(v):
                    raise self.error(f"{n}: not a number ({type(v).__name__})")
                t, x = buf[n]
                t.append(when - origin)
                x.append(v)
            if any(len(buf[n][0]) >= block_samples for n, _ in by_topic[channel.topic]):
                yield self._flush(buf, by_topic[channel.topic], self._time_get is not None,
                                  block_samples)
        yield self._flush(buf, [(n, None) for n in names], self._time_get is not None, 0)

    def _stamp(self, topic: str, decoded) -> int:
        """The nanoseconds of the time field of one message of ``topic``."""
        try:
            v = self._time_get(decoded)
        except (AttributeError, KeyError, IndexError, TypeError):
            raise self.error(f"`time_column` {self.time_field}: topic {topic} has no such field") from None
        ns = _stamp_ns(v)
        if ns is None:
            raise self.error(f"`time_column` {self.time_field} of topic {topic}: a "
                             f"{type(v).__name__}, not a time (seconds, or sec + nanosec)")
        return ns

    @staticmethod
    def _flush(buf, chans, stamped: bool, block_samples: int):
        """The buffered samples of ``chans`` as blocks.  Stamped samples (``time_field``) come
        in log-time order, which a late delivery puts out of stamp order: they are sorted by
        stamp and, but in the last flush (``block_samples`` 0), the last :data:`REORDER_NS` of
        stamps (at most half a block) wait for the next block, so a message logged up to that
        late still falls in its place."""
        out = []
        for n, _ in chans:
            t, x = buf[n]
            if not t:
                continue
            t = np.asarray(t, dtype=np.int64)
            x = np.asarray(x, dtype=np.float64)
            keep: tuple[list, list] = ([], [])
            if stamped:
                order = np.argsort(t, kind="stable")
                t, x = t[order], x[order]
                cut = t.size if not block_samples else max(
                    int(np.searchsorted(t, t[-1] - REORDER_NS, side="right")),
                    t.size - block_samples // 2)
                keep = (t[cut:].tolist(), x[cut:].tolist())
                t, x = t[:cut], x[:cut]
            buf[n] = keep
            if t.size:
                out.append({"name": n, "data": x, "time": t * 1e-9, "unit_str": ""})
        return out


def _first_line(exc) -> str:
    s = str(exc).strip().splitlines()
    return s[0] if s else type(exc).__name__
