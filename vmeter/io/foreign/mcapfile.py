"""MCAP files written by other tools: a numeric field of a JSON, protobuf or ROS 2 message is a
channel, addressed ``TOPIC:FIELD.PATH`` (``/imu:linear_acceleration.y``; a list element as
``covariance[4]``).

Messages are decoded with mcap-ros2-support (``ros2msg`` schemas, CDR), mcap-protobuf-support
(protobuf) or :mod:`json` (``json`` messages), and timed by their log time.  One message gives
one sample per channel, so the samples are as uniform as the logging was: the importer
resamples them onto a uniform grid when they are not.  The file must be complete (footer and
summary): a truncated MCAP is refused.
"""

from __future__ import annotations

import json
import re

import numpy as np

from vmeter.errors import InputDataError
from vmeter.io.foreign import ChannelInfo, Source, require

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
_MAX_LIST = 16  # numeric lists up to this long are listed element by element


def open(path, *, time_column=None):  # noqa: A001
    """Open another tool's MCAP file (``time_column`` is not used: messages carry their time)."""
    return McapSource(path)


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

    def __init__(self, path, **_):
        super().__init__(path)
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
            dec = ros2.DecoderFactory().decoder_for(enc, schema)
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
            for cid, ch in sorted(self._summary.channels.items()):
                n = counts.get(cid, 0)
                if not n:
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
                                           "one sample per message, timed by log time"))
            self._listing = out
        return self._listing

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
        origin = int(self._summary.statistics.message_start_time)
        buf = {n: ([], []) for n in names}
        for channel, message, decoded in self._iter(sorted(by_topic)):
            for n, get in by_topic[channel.topic]:
                try:
                    v = get(decoded)
                except (AttributeError, KeyError, IndexError, TypeError):
                    raise self.unknown_channel(n) from None
                if not _is_num(v):
                    raise self.error(f"{n}: not a number ({type(v).__name__})")
                t, x = buf[n]
                t.append(message.log_time - origin)
                x.append(v)
            if any(len(buf[n][0]) >= block_samples for n, _ in by_topic[channel.topic]):
                yield self._flush(buf, by_topic[channel.topic])
        yield self._flush(buf, [(n, None) for n in names])

    @staticmethod
    def _flush(buf, chans):
        out = []
        for n, _ in chans:
            t, x = buf[n]
            if t:
                out.append({"name": n, "data": np.asarray(x, dtype=np.float64),
                            "time": np.asarray(t, dtype=np.int64) * 1e-9, "unit_str": ""})
                buf[n] = ([], [])
        return out


def _first_line(exc) -> str:
    s = str(exc).strip().splitlines()
    return s[0] if s else type(exc).__name__
