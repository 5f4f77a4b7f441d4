"""Topic names and protobuf schemas of vmeter recordings, their message classes, and a fast
codec for their packed arrays.

This module (with :mod:`vmeter.io.fields`, the writer and the reader) is the only place in the
project that knows topic names and message layouts.  The schemas are built at run time from
:mod:`google.protobuf.descriptor_pb2` (no ``protoc``) and stored in every file as a serialized
``FileDescriptorSet`` (MCAP schema encoding ``"protobuf"``), so any MCAP reader, Foxglove or Rerun
can decode a recording with the file alone.

Topics (one message per meter block on every sampled topic, one message per event):

==================== ====================== =========== ==============================================
topic                message                rate        fields (besides seq, t0_ns, dt_ns)
==================== ====================== =========== ==============================================
/meter/sensors       vmeter.SensorBlock     full        s1_m, s2_m
/meter/drive         vmeter.DriveBlock      full        m_act_nm (actuator moment)
/meter/drive_status  vmeter.DriveStatus     output      drive_freq_hz, drive_gain_nm, locked
/casing/accel        vmeter.CasingAccel     full        ax_m_s2, ay_m_s2, az_m_s2, rx/ry/rz_rad_s2
/meter/demod         vmeter.DemodBlock      output      y_act_re_m, y_act_im_m, y_cor_re_m, y_cor_im_m
/meter/reading       vmeter.ReadingBlock    output      dphi_rad (Eq 11), flow_reading_kg_s, reading_valid
/flow/true           vmeter.TrueFlowBlock   full        flow_true_kg_s
/meter/modal         vmeter.ModalBlock      output      n_modes, z_modal (row-major, shape (m, n_modes))
/meter/density       vmeter.DensityBlock    output      density_kg_m3 (from the drive frequency)
/meter/events        vmeter.MeterEvent      event       seq, t_ns, kind, detail
/meter/comp/residual vmeter.CompResidual    full        s1_pred_m, s2_pred_m, y_cor_residual_m
/meter/comp/filter   vmeter.CompFilter      output      n_weights, weights (row-major (m, n_weights))
==================== ====================== =========== ==============================================

The two ``/meter/comp/*`` topics (vibration compensation, ``vmeter run --compensate``) are
optional (:data:`COMPENSATION`): a run without compensation records neither topic (older
recordings list them with no messages; readers accept both).

Sample ``k`` of a message is at ``t0_ns + k * dt_ns``; ``seq`` is the meter block number, so the
messages of one block on all topics share it.

Encoding choice: arrays are ``repeated double`` (packed).  On the wire a packed repeated double is
a length-delimited field holding little-endian float64 values back to back -- byte for byte what a
``bytes`` field holding ``ndarray.tobytes()`` would be -- so this codec writes ``tobytes()`` and
reads with ``np.frombuffer`` (no per-element work), while generic readers (Foxglove, Rerun, any
protobuf library) still see typed, plottable numeric arrays.  ``locked`` is a packed ``repeated
bool`` (one byte per value on the wire).

Encoders: :func:`encode_pb` uses protobuf's own message classes (:func:`message_class`, built
from the descriptors at run time); :func:`encode` and :class:`PackedEncoder` write the same
bytes without filling a repeated field one Python float at a time, and :func:`decode` reads any
message as numpy views.  The writer uses protobuf's classes for the small messages and the codec
for the bulk arrays; ``docs/design/recording.md`` gives the measured reason and
``tests/test_codec.py`` holds the codec to protobuf's classes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "vmeter"
PROTO_FILE = "vmeter/recording.proto"
#: Bumped when a message layout changes incompatibly.
FORMAT_VERSION = "1"

_T = descriptor_pb2.FieldDescriptorProto
# field kinds of this codec -> (protobuf type, label)
_KINDS = {
    "uint64": (_T.TYPE_UINT64, _T.LABEL_OPTIONAL),
    "int64": (_T.TYPE_INT64, _T.LABEL_OPTIONAL),
    "uint32": (_T.TYPE_UINT32, _T.LABEL_OPTIONAL),
    "string": (_T.TYPE_STRING, _T.LABEL_OPTIONAL),
    "double[]": (_T.TYPE_DOUBLE, _T.LABEL_REPEATED),
    "bool[]": (_T.TYPE_BOOL, _T.LABEL_REPEATED),
}
_HEADER = (("seq", "uint64"), ("t0_ns", "int64"), ("dt_ns", "int64"))


@dataclass(frozen=True)
class TopicSpec:
    """One topic: its name, message type, rate class and fields (name, kind) numbered from 1."""

    stream: str
    topic: str
    message: str
    rate: str  # "full", "output" or "event"
    fields: tuple[tuple[str, str], ...]

    @property
    def schema_name(self) -> str:
        """Full protobuf message name, ``<package>.<message>``."""
        return f"{PACKAGE}.{self.message}"

    def numbers(self) -> dict[str, int]:
        """Field name -> protobuf field number (1, 2, … in order)."""
        return {name: i + 1 for i, (name, _) in enumerate(self.fields)}


def _block(stream, topic, message, rate, *arrays, extra=()):
    fields = _HEADER + tuple(extra) + tuple((a, "double[]") for a in arrays)
    return TopicSpec(stream, topic, message, rate, fields)


#: Streams by short name, in writing order.
STREAMS: dict[str, TopicSpec] = {
    s.stream: s
    for s in (
        _block("sensors", "/meter/sensors", "SensorBlock", "full", "s1_m", "s2_m"),
        _block("drive", "/meter/drive", "DriveBlock", "full", "m_act_nm"),
        TopicSpec("drive_status", "/meter/drive_status", "DriveStatus", "output",
                  _HEADER + (("drive_freq_hz", "double[]"), ("drive_gain_nm", "double[]"),
                             ("locked", "bool[]"))),
        _block("accel", "/casing/accel", "CasingAccel", "full",
               "ax_m_s2", "ay_m_s2", "az_m_s2", "rx_rad_s2", "ry_rad_s2", "rz_rad_s2"),
        _block("demod", "/meter/demod", "DemodBlock", "output",
               "y_act_re_m", "y_act_im_m", "y_cor_re_m", "y_cor_im_m"),
        TopicSpec("reading", "/meter/reading", "ReadingBlock", "output",
                  _HEADER + (("dphi_rad", "double[]"), ("flow_reading_kg_s", "double[]"),
                             ("reading_valid", "bool[]"))),
        _block("flow_true", "/flow/true", "TrueFlowBlock", "full", "flow_true_kg_s"),
        _block("modal", "/meter/modal", "ModalBlock", "output", "z_modal",
               extra=(("n_modes", "uint32"),)),
        _block("density", "/meter/density", "DensityBlock", "output", "density_kg_m3"),
        TopicSpec("events", "/meter/events", "MeterEvent", "event",
                  (("seq", "uint64"), ("t_ns", "int64"), ("kind", "string"),
                   ("detail", "string"))),
        _block("comp_residual", "/meter/comp/residual", "CompResidual", "full",
               "s1_pred_m", "s2_pred_m", "y_cor_residual_m"),
        _block("comp_filter", "/meter/comp/filter", "CompFilter", "output", "weights",
               extra=(("n_weights", "uint32"),)),
    )
}
#: The compensation streams: their fields are attributes of ``MeterBlock.comp``, and a block
#: without compensation has no messages on them.
COMPENSATION = ("comp_residual", "comp_filter")
#: Fields a message gained after recordings of its stream had been written (output-rate
#: streams): a file from before lacks them in its schema and its messages, and a block that
#: does not know them (None: one read from such a file) writes none.
ADDED_FIELDS: dict[str, tuple[str, ...]] = {"reading": ("reading_valid",)}
#: Streams by topic name.
BY_TOPIC: dict[str, TopicSpec] = {s.topic: s for s in STREAMS.values()}

_COMMENTS = {
    "SensorBlock": "Sensor signals s1, s2 (Eq 8-9), metres. Sample k at t0_ns + k*dt_ns.",
    "DriveBlock": "Actuator moment (Eq 7) at the full rate, N*m.",
    "DriveStatus": "Drive loop oscillator frequency, moment amplitude and lock, output rate.",
    "CasingAccel": "Casing acceleration a0 (Eq 3): translations m/s^2, rotations rad/s^2.",
    "DemodBlock": "Demodulated phasors y_act, y_cor (real and imaginary parts), metres.",
    "ReadingBlock": "Phase difference (Eq 11), the meter reading Phi = dphi / S, and whether "
                    "each reading was taken with the drive locked (false: no valid reading).",
    "TrueFlowBlock": "True mass flow through the tube, kg/s.",
    "ModalBlock": "Modal displacements, row-major float64 of shape (samples, n_modes).",
    "DensityBlock": "Fluid density read from the drive frequency (two-point calibration), kg/m^3.",
    "MeterEvent": "Something that happened at one instant: saturation, lock lost/acquired, ...",
    "CompResidual": "Vibration compensation: predicted vibration part of s1, s2 and the "
                    "compensated y_cor, metres, full rate.",
    "CompFilter": "Vibration compensation filter weights, row-major (samples, n_weights).",
}


def file_descriptor_set() -> descriptor_pb2.FileDescriptorSet:
    """The schemas of all topics, as one protobuf file (proto3)."""
    fd = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PACKAGE, syntax="proto3")
    info = fd.source_code_info
    for mi, spec in enumerate(STREAMS.values()):
        msg = fd.message_type.add(name=spec.message)
        for name, kind in spec.fields:
            typ, label = _KINDS[kind]
            f = msg.field.add(name=name, number=spec.numbers()[name], type=typ, label=label)
            if kind.endswith("[]"):
                f.options.packed = True
        loc = info.location.add(path=[4, mi])  # 4 = FileDescriptorProto.message_type
        loc.leading_comments = " " + _COMMENTS[spec.message]
    return descriptor_pb2.FileDescriptorSet(file=[fd])


_FDS_BYTES: bytes | None = None


def schema_bytes() -> bytes:
    """Serialized :func:`file_descriptor_set`, the data of every MCAP Schema record."""
    global _FDS_BYTES
    if _FDS_BYTES is None:
        _FDS_BYTES = file_descriptor_set().SerializeToString()
    return _FDS_BYTES


_CLASSES: dict[str, type] = {}


def message_class(spec: TopicSpec) -> type:
    """protobuf's own message class of a topic, built at run time from :func:`file_descriptor_set`
    (a pool of its own: nothing is added to protobuf's default pool)."""
    cls = _CLASSES.get(spec.schema_name)
    if cls is None:
        if not _CLASSES:
            pool = descriptor_pool.DescriptorPool()
            for fd in file_descriptor_set().file:
                pool.Add(fd)
            for s in STREAMS.values():
                _CLASSES[s.schema_name] = message_factory.GetMessageClass(
                    pool.FindMessageTypeByName(s.schema_name))
        cls = _CLASSES[spec.schema_name]
    return cls


def check_schema(spec: TopicSpec, data: bytes) -> str | None:
    """Compare a schema stored in a file with ours; return what differs, or None."""
    try:
        fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    except Exception:  # noqa: BLE001 - any parse failure means "not our schema"
        return "schema data is not a protobuf FileDescriptorSet"
    for fd in fds.file:
        if fd.package != PACKAGE:
            continue
        for msg in fd.message_type:
            if msg.name != spec.message:
                continue
            have = {f.name: (f.number, f.type, f.label) for f in msg.field}
            added = ADDED_FIELDS.get(spec.stream, ())
            for name, kind in spec.fields:
                if name in added and name not in have:  # a file from before the field
                    continue
                typ, label = _KINDS[kind]
                if have.get(name) != (spec.numbers()[name], typ, label):
                    return f"field {name!r} of {spec.schema_name} differs"
            return None
    return f"schema does not define {spec.schema_name}"


# ---------------------------------------------------------------------------------------------
# wire codec

_SMALL = [bytes((i,)) for i in range(128)]


def _varint(value: int) -> bytes:
    if 0 <= value < 0x80:
        return _SMALL[value]
    value &= 0xFFFF_FFFF_FFFF_FFFF  # int64 negatives: two's complement, 10 bytes
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


_LEN_CACHE: dict[int, bytes] = {}


def _len_varint(n: int) -> bytes:
    b = _LEN_CACHE.get(n)
    if b is None:
        b = _varint(n)
        if len(_LEN_CACHE) < 4096:
            _LEN_CACHE[n] = b
    return b


# per spec: (name, kind, tag bytes) in field order
_ENC: dict[str, tuple] = {}


def _enc_table(spec: TopicSpec) -> tuple:
    t = _ENC.get(spec.schema_name)
    if t is None:
        t = tuple((name, kind, _varint((num << 3) | (0 if kind in ("uint64", "int64", "uint32")
                                                     else 2)))
                  for num, (name, kind) in enumerate(spec.fields, start=1))
        _ENC[spec.schema_name] = t
    return t


def encode(spec: TopicSpec, values: dict, copy: bool = True) -> list:
    """Encode one message as a list of byte strings (join them to get the message).

    ``values`` maps field names to ints, strings or 1-D arrays; missing and empty fields are
    omitted (proto3 defaults).  Arrays are copied (``tobytes``), so callers may reuse them;
    with ``copy=False`` the parts of contiguous little-endian arrays are memoryviews of them
    (the writer's path: the chunk buffer copies them at once).
    """
    parts = []
    for name, kind, tag in _enc_table(spec):
        v = values.get(name)
        if v is None:
            continue
        if kind == "double[]":
            a = np.asarray(v, dtype="<f8")
            raw = a.data.cast("B") if not copy and a.flags.c_contiguous else a.tobytes()
        elif kind == "bool[]":
            a = np.asarray(v, dtype=bool).view(np.uint8)
            raw = a.data.cast("B") if not copy and a.flags.c_contiguous else a.tobytes()
        elif kind == "string":
            raw = v.encode("utf-8")
        else:
            v = int(v)
            if v:
                parts.append(tag + _varint(v))
            continue
        if raw:
            parts.append(tag + _len_varint(len(raw)))
            parts.append(raw)
    return parts


def encode_pb(spec: TopicSpec, values: dict) -> bytes:
    """Encode one message with protobuf's own message class (:func:`message_class`).

    ``values`` as for :func:`encode`; the bytes are those of :func:`encode` (both follow the
    proto3 wire format in field order).  The recorder uses this for the output-rate streams and
    the events of meter blocks; the full-rate streams, and the messages of an import (arrays
    at the logger's rate on any stream), go through :func:`encode` and :class:`PackedEncoder`
    (protobuf fills a repeated field one Python float at a time: see
    ``docs/design/recording.md``).
    """
    m = message_class(spec)()
    for name, kind in spec.fields:
        v = values.get(name)
        if v is None:
            continue
        if kind == "double[]":
            getattr(m, name).extend(np.asarray(v, np.float64).ravel().tolist())
        elif kind == "bool[]":
            getattr(m, name).extend(np.asarray(v, bool).ravel().tolist())
        elif kind == "string":
            setattr(m, name, v)
        else:
            setattr(m, name, int(v))
    return m.SerializeToString()


def encode_scalars(spec: TopicSpec, values: dict) -> bytes:
    """The fields of one message that are not arrays (ints, strings), encoded in field order:
    what :func:`encode` puts before the arrays (every stream lists its arrays last)."""
    return b"".join(encode(spec, {k: v for k, v in values.items()
                                  if not isinstance(v, np.ndarray)}))


def array_tags(spec: TopicSpec) -> tuple[bytes, ...]:
    """The tags of a stream's array fields, in field order (see :func:`encode`)."""
    t = _ARRAY_TAGS.get(spec.schema_name)
    if t is None:
        t = _ARRAY_TAGS[spec.schema_name] = tuple(
            tag for _, kind, tag in _enc_table(spec) if kind.endswith("[]"))
    return t


_ARRAY_TAGS: dict[str, tuple[bytes, ...]] = {}


_HEADER_TAGS = tuple(tag for _, _, tag in _enc_table(TopicSpec("", "", "", "", _HEADER)))


def encode_header(seq: int, t0_ns: int, dt_ns: int) -> bytes:
    """The header fields ``seq``, ``t0_ns``, ``dt_ns`` every sampled stream starts with, encoded
    as :func:`encode` does (zeros omitted)."""
    out = b""
    for tag, v in zip(_HEADER_TAGS, (seq, t0_ns, dt_ns)):
        if v:
            out += tag + _varint(int(v))
    return out


class PackedEncoder:
    """Encodes the messages of the full-rate streams of meter blocks into reused buffers.

    Each message is its scalar fields (``head``, encoded by :func:`encode_header` and
    :func:`encode_scalars`) followed by its packed arrays.  The layout of the array part (where
    each field's tag, length and values go) is computed once per stream and shape; then the
    field headers are written by one numpy index assignment and each group of fields by one
    numpy copy, from the block's arrays (any strides) straight into the buffer.  The bytes are
    those of :func:`encode` on the same values (``tests/test_codec.py`` holds both to protobuf's
    own classes).
    """

    def __init__(self):
        self._layouts: dict[tuple, tuple] = {}
        self._bufs: dict = {}

    def encode(self, key, head: bytes, tags: tuple[bytes, ...], groups: list) -> memoryview:
        """One message; a view of the buffer of ``key``, valid until the next call with it.

        Parameters
        ----------
        key : hashable
            Names the stream (a buffer of its own; the layout cache is per key and group
            shapes).
        head : bytes
            The encoded fields before the arrays.
        tags : tuple of bytes
            The tag of every array field, in order (:func:`array_tags`).
        groups : list of ndarray or ZeroFilledRows
            The array fields' values, 2-D ``(k, n)`` (``<f8`` or ``uint8``, any strides) of
            ``k`` consecutive fields each.  Empty fields are left out (proto3).
        """
        lkey = (key, *[g.shape for g in groups])
        lay = self._layouts.get(lkey)
        if lay is None:
            lay = self._layouts[lkey] = _packed_layout(tags, groups)
        size, hdr_at, hdr, places = lay
        nh = len(head)
        total = nh + size
        buf = self._bufs.get(key)
        if buf is None or total > buf.size:
            buf = self._bufs[key] = np.empty(max(total, 1 << 16), np.uint8)
        buf[:nh] = np.frombuffer(head, np.uint8)
        if hdr_at is not None:
            buf[nh:total][hdr_at] = hdr
        for g, (off, shape, strides) in zip(groups, places):
            if off >= 0:
                dst = np.ndarray(shape, g.dtype, buf, nh + off, strides)
                if hasattr(g, "copy_to"):
                    g.copy_to(dst)
                else:
                    dst[...] = g
        return memoryview(buf)[:total]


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


def _read_varint(buf, pos: int) -> tuple[int, int]:
    result = 0
    shift = 0
    while True:
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise DecodeError("varint too long")


class DecodeError(ValueError):
    """A message that does not parse with its schema."""


_DEFAULTS = {"double[]": np.empty(0, np.float64), "bool[]": np.empty(0, bool), "string": "",
             "uint64": 0, "int64": 0, "uint32": 0}
for _v in _DEFAULTS.values():
    if isinstance(_v, np.ndarray):
        _v.flags.writeable = False


def decode(spec: TopicSpec, data) -> dict:
    """Decode one message: ints, strings and numpy arrays (read-only views into ``data``).

    Every field of the spec is present in the result (proto3 defaults for absent ones).  Unknown
    fields are skipped, as protobuf requires.  Raises :class:`DecodeError`.
    """
    kinds = spec.fields
    nk = len(kinds)
    out: dict = {}
    multi: dict[str, list] = {}
    n = len(data)
    pos = 0
    try:
        while pos < n:
            key = data[pos]
            if key < 0x80:
                pos += 1
            else:
                key, pos = _read_varint(data, pos)
            number, wire = key >> 3, key & 7
            field = kinds[number - 1] if 0 < number <= nk else None
            if wire == 2:
                length = data[pos]
                if length < 0x80:
                    pos += 1
                else:
                    length, pos = _read_varint(data, pos)
                end = pos + length
                if end > n:
                    raise DecodeError("field runs past the end of the message")
                if field is not None:
                    name, kind = field
                    if kind == "double[]":
                        if length & 7:
                            raise DecodeError(f"packed double field {name} of {length} bytes")
                        arr = np.frombuffer(data, "<f8", length >> 3, pos)
                    elif kind == "bool[]":
                        arr = np.frombuffer(data, np.uint8, length, pos)
                        if length and arr.max() > 1:
                            raise DecodeError(f"packed bool field {name} is not 0/1 bytes")
                        arr = arr.view(bool)
                    elif kind == "string":
                        out[name] = bytes(data[pos:end]).decode("utf-8")
                        pos = end
                        continue
                    else:
                        raise DecodeError(f"field {name} has the wrong wire type")
                    if name in out:  # repeated occurrences concatenate
                        multi.setdefault(name, [out[name]]).append(arr)
                    out[name] = arr
                pos = end
            elif wire == 0:
                v, pos = _read_varint(data, pos)
                if field is not None:
                    if field[1] == "int64" and v >= 1 << 63:
                        v -= 1 << 64
                    out[field[0]] = v
            elif wire == 1:  # fixed64: an unpacked double element, or unknown
                if field is not None and field[1] == "double[]":
                    arr = np.frombuffer(data, "<f8", 1, pos)
                    if field[0] in out:
                        multi.setdefault(field[0], [out[field[0]]]).append(arr)
                    out[field[0]] = arr
                pos += 8
            elif wire == 5:
                pos += 4
            else:
                raise DecodeError(f"unsupported wire type {wire}")
        if pos != n:
            raise DecodeError("message ends inside a field")
    except IndexError:
        raise DecodeError("message ends inside a field") from None
    except UnicodeDecodeError:
        raise DecodeError("string field is not UTF-8") from None
    for name, parts in multi.items():
        out[name] = np.concatenate(parts)
    if len(out) < nk:
        for name, kind in kinds:
            if name not in out:
                out[name] = _DEFAULTS[kind]
    return out
