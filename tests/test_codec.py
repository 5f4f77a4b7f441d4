"""vmeter's hand-written protobuf codec (:mod:`vmeter.io.schema`) held to protobuf's own classes.

The full-rate streams are encoded by :func:`schema.encode` / :class:`schema.PackedEncoder` and
every stream is decoded by :func:`schema.decode`, for speed (``docs/design/recording.md``).
Here random messages of every topic (any float64 bit pattern: NaNs with payloads, infinities,
-0.0, subnormals; any seq and times; empty arrays; any text) are built with the message
classes protobuf makes from the recording's descriptors, and the codec must give the bytes
protobuf serializes, and decode protobuf's bytes to the values it was given.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vmeter.io import schema
from vmeter.io.fields import ZeroFilledRows

SPECS = list(schema.STREAMS.values())

_U64 = st.integers(0, 2**64 - 1)
_I64 = st.integers(-(2**63), 2**63 - 1)


@st.composite
def messages(draw, spec=None):
    """(spec, values): one message of a topic with random fields."""
    if spec is None:
        spec = draw(st.sampled_from(SPECS))
    n = draw(st.integers(0, 40))
    values: dict = {}
    for name, kind in spec.fields:
        if kind == "uint64":
            values[name] = draw(_U64)
        elif kind == "int64":
            values[name] = draw(_I64)
        elif kind == "uint32":
            values[name] = draw(st.integers(0, 2**32 - 1))
        elif kind == "string":
            values[name] = draw(st.text(max_size=30))
        elif kind == "double[]":
            bits = draw(st.lists(_U64, min_size=n, max_size=n))
            values[name] = np.array(bits, np.uint64).view("<f8")
        else:  # bool[]
            values[name] = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), bool)
    return spec, values


def _protobuf(spec, values):
    """The message built by protobuf's class (field by field, from Python values)."""
    m = schema.message_class(spec)()
    for name, kind in spec.fields:
        v = values[name]
        if kind.endswith("[]"):
            getattr(m, name).extend(v.tolist())
        else:
            setattr(m, name, v)
    return m


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype == np.float64 or b.dtype == np.float64:
        return np.array_equal(np.asarray(a, "<f8").view(np.uint64),
                              np.asarray(b, "<f8").view(np.uint64))
    return np.array_equal(a, b)


@settings(max_examples=400, deadline=None)
@given(messages())
def test_codec_bytes_are_protobufs(msg):
    spec, values = msg
    theirs = _protobuf(spec, values).SerializeToString()
    assert b"".join(schema.encode(spec, values)) == theirs
    assert schema.encode_pb(spec, values) == theirs


@settings(max_examples=400, deadline=None)
@given(messages())
def test_codec_decodes_protobufs_bytes(msg):
    spec, values = msg
    got = schema.decode(spec, _protobuf(spec, values).SerializeToString())
    assert set(got) == {name for name, _ in spec.fields}
    for name, kind in spec.fields:
        if kind.endswith("[]"):
            assert _same(got[name], values[name]), name
        else:
            assert got[name] == values[name], name
    # and protobuf parses the codec's bytes to the same message
    m = schema.message_class(spec).FromString(b"".join(schema.encode(spec, values)))
    for name, kind in spec.fields:
        v = getattr(m, name)
        if kind.endswith("[]"):
            assert _same(np.array(list(v), values[name].dtype), values[name]), name
        else:
            assert v == values[name], name


_FULL = [s for s in SPECS if s.rate == "full"]


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_packed_encoder_gives_protobufs_bytes(data):
    """The writer's bulk path for the full-rate streams: groups of any strides, a group of
    zero-filled rows (still casing axes), the layout cache reused across shapes."""
    spec = data.draw(st.sampled_from(_FULL))
    enc = schema.PackedEncoder()
    for _ in range(3):  # the same encoder again: cached layouts, reused buffers
        _, values = data.draw(messages(spec))
        arrays = [name for name, kind in spec.fields if kind.endswith("[]")]
        n = values[arrays[0]].size
        for name in arrays[1:]:  # one length per message
            values[name] = np.resize(values[name], n) if values[name].size else np.zeros(n)
        if len(arrays) > 1 and data.draw(st.booleans()):
            # every other row zero: as a ZeroFilledRows group of the non-zero ones
            keep = {i: values[a] for i, a in enumerate(arrays) if i % 2}
            for i, a in enumerate(arrays):
                if i not in keep:
                    values[a] = np.zeros(n)
            groups = [ZeroFilledRows(len(arrays), n, keep)]
        else:
            stacked = np.empty((n, len(arrays)))  # Fortran-like rows: strided views
            for i, a in enumerate(arrays):
                stacked[:, i] = values[a]
            groups = [stacked.T]
        head = schema.encode_header(values["seq"], values["t0_ns"], values["dt_ns"])
        head += schema.encode_scalars(spec, {k: v for k, v in values.items()
                                             if k not in ("seq", "t0_ns", "dt_ns")})
        got = bytes(enc.encode(spec.stream, head, schema.array_tags(spec), groups))
        assert got == _protobuf(spec, values).SerializeToString()


def test_bench_codec_runs():
    """The micro-benchmark behind docs/design/recording.md runs (it checks that both encoders
    give the same bytes before it times them)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parents[1] / "tools" / "bench_codec.py"
    p = subprocess.run([sys.executable, str(tool), "--samples", "2000", "--repeats", "1"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    for k in ("encode codec", "encode protobuf extend(tolist())", "decode protobuf",
              "output-rate encode protobuf (encode_pb)"):
        assert out[k]["median_ms"] > 0
    assert 0 < out["compression"]["ratio lz4"] < 1
