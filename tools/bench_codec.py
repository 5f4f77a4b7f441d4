"""Micro-benchmark: protobuf's own message classes against vmeter's packed-array codec.

Usage: ``.venv/bin/python tools/bench_codec.py [--samples N] [--repeats R]``

One meter block of the full-rate streams (``/meter/sensors``, ``/meter/drive``,
``/casing/accel``, ``/flow/true``: ten float64 values per sample) is encoded and decoded,
interleaved, ``repeats`` times by

* ``codec``: :mod:`vmeter.io.schema`'s ``encode`` joined to bytes, and ``decode`` (numpy views);
* ``protobuf``: the message classes protobuf builds from the recording's descriptors
  (:func:`vmeter.io.schema.message_class`), filled by ``extend`` from the numpy arrays (or
  from ``tolist()``) and serialized; parsed with ``FromString`` and turned into numpy arrays.

The output-rate streams of a meter block (drive status, demodulator, reading, modal, density:
400 output samples, 8 800 values) are encoded by both too, as the recorder does with protobuf's
classes (:func:`vmeter.io.schema.encode_pb`).

Then the chunk compressions the ``mcap`` package's writer offers are timed the same way on one
block's worth of messages of a real recording (``recordings/table1-exp4.mcap``, about 3 MB):
``lz4.frame.compress`` and ``zstandard.compress`` (level 3) as :class:`mcap.writer.Writer`
calls them, and the crc32 it computes of every chunk.

Prints per variant the median, min and max time and the time per float64 value (per byte for
the compressions), as JSON.  The machine this runs on may be shared: compare the variants of
one run with each other.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import zlib
from pathlib import Path

import lz4.frame
import numpy as np
import zstandard
from mcap.reader import make_reader

from vmeter.io import schema

SHIPPED = Path(__file__).resolve().parents[1] / "recordings" / "table1-exp4.mcap"

FULL = ("sensors", "drive", "accel", "flow_true")


def _fields(n: int, rng) -> dict[str, dict]:
    out = {}
    for s in FULL:
        spec = schema.STREAMS[s]
        vals: dict = {"seq": 12, "t0_ns": 4_000_000_000, "dt_ns": 100_000}
        for name, _kind in spec.fields[3:]:
            vals[name] = rng.standard_normal(n)
        out[s] = vals
    return out


def _output_messages(n: int) -> list[tuple]:
    """(spec, fields) of the output-rate streams of one meter block of ``n`` samples."""
    from vmeter.instrument.block import synthetic_blocks
    from vmeter.io.fields import block_messages

    b = synthetic_blocks(n_blocks=1, n=n, decim=100)[0]
    return [(spec, dict(f, seq=1, t0_ns=t0, dt_ns=dt))
            for spec, t0, dt, f in block_messages(b) if spec.rate != "full"]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=40_000, help="samples per block (a 4 s block "
                    "at 10 kHz: 40000)")
    ap.add_argument("--repeats", type=int, default=15)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(1)
    blocks = _fields(a.samples, rng)
    specs = {s: schema.STREAMS[s] for s in FULL}
    classes = {s: schema.message_class(specs[s]) for s in FULL}
    encoded = {s: b"".join(schema.encode(specs[s], blocks[s])) for s in FULL}

    def arrays(spec):
        return [n for n, k in spec.fields if k.endswith("[]")]

    def enc_codec():
        return [b"".join(schema.encode(specs[s], blocks[s])) for s in FULL]

    def enc_pb(tolist: bool):
        out = []
        for s in FULL:
            m = classes[s](seq=12, t0_ns=4_000_000_000, dt_ns=100_000)
            for name in arrays(specs[s]):
                v = blocks[s][name]
                getattr(m, name).extend(v.tolist() if tolist else v)
            out.append(m.SerializeToString(deterministic=True))
        return out

    def dec_codec():
        return [schema.decode(specs[s], encoded[s]) for s in FULL]

    def dec_pb():
        out = []
        for s in FULL:
            m = classes[s].FromString(encoded[s])
            out.append({name: np.array(getattr(m, name), np.float64) for name in arrays(specs[s])})
        return out

    out_msgs = _output_messages(a.samples)

    def out_codec():
        return [b"".join(schema.encode(spec, f)) for spec, f in out_msgs]

    def out_pb():
        return [schema.encode_pb(spec, f) for spec, f in out_msgs]

    assert out_codec() == out_pb()
    variants = {"encode codec": enc_codec, "encode protobuf extend(ndarray)": lambda: enc_pb(False),
                "encode protobuf extend(tolist())": lambda: enc_pb(True),
                "decode codec": dec_codec, "decode protobuf": dec_pb,
                "output-rate encode codec": out_codec,
                "output-rate encode protobuf (encode_pb)": out_pb}
    assert enc_codec() == enc_pb(False) == enc_pb(True)  # the same bytes
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(a.repeats):
        for k, fn in variants.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    n_values = a.samples * sum(len(arrays(specs[s])) for s in FULL)
    out = {"samples_per_block": a.samples, "float64_values_per_block": n_values,
           "repeats": a.repeats}
    n_out = sum(np.size(v) for _, f in out_msgs for k, v in f.items() if isinstance(v, np.ndarray))
    for k, v in times.items():
        med = statistics.median(v)
        out[k] = {"median_ms": round(med * 1e3, 3), "min_ms": round(min(v) * 1e3, 3),
                  "max_ms": round(max(v) * 1e3, 3),
                  "ns_per_value": round(med / (n_out if k.startswith("output") else n_values)
                                        * 1e9, 2)}
    out["compression"] = bench_compression(a.repeats)
    print(json.dumps(out, indent=2))
    return out


def bench_compression(repeats: int) -> dict:
    """The chunk compressions of mcap's writer on about 3 MB of a real recording's messages."""
    with open(SHIPPED, "rb") as f:
        parts, size = [], 0
        for _, _, m in make_reader(f).iter_messages(log_time_order=False):
            parts.append(m.data)
            size += len(m.data)
            if size > 3_000_000:
                break
    chunk = b"".join(parts)
    variants = {"lz4.frame.compress": lambda: lz4.frame.compress(chunk),
                "zstandard.compress (level 3)": lambda: zstandard.compress(chunk),
                "crc32": lambda: zlib.crc32(chunk)}
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeats):
        for k, fn in variants.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    out = {"bytes": len(chunk),
           "ratio lz4": round(len(lz4.frame.compress(chunk)) / len(chunk), 3),
           "ratio zstd 3": round(len(zstandard.compress(chunk)) / len(chunk), 3)}
    for k, v in times.items():
        med = statistics.median(v)
        out[k] = {"median_ms": round(med * 1e3, 3), "min_ms": round(min(v) * 1e3, 3),
                  "max_ms": round(max(v) * 1e3, 3), "mb_per_s": round(len(chunk) / med / 1e6)}
    return out


if __name__ == "__main__":
    main()
