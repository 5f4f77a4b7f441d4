"""The one mapping between :class:`~vmeter.instrument.block.MeterBlock` attributes and the
fields of the recorded messages (used by the writer and the reader alike).

A stream's ``double[]`` / ``bool[]`` fields map to the block attribute of the same name unless
:data:`SHAPES` says otherwise, so adding a topic to :data:`vmeter.io.schema.STREAMS` whose
fields are named like block attributes needs no entry here.  The shaped cases:

* ``columns``: one 2-D attribute stored as one field per column (``a0`` -> ``ax_m_s2`` ...);
* ``complex``: a complex attribute stored as real and imaginary parts (``y_act`` ->
  ``y_act_re_m``, ``y_act_im_m``);
* ``matrix``: a 2-D attribute stored row-major with its column count (``z_modal``,
  ``n_modes``).

Full-rate streams carry the block's ``t0_ns``/``dt_ns``, output-rate streams its
``out_t0_ns``/``out_dt_ns`` (see the ``rate`` of each :class:`~vmeter.io.schema.TopicSpec`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from vmeter.io.schema import ADDED_FIELDS, COMPENSATION, STREAMS, TopicSpec


class ZeroFilledRows:
    """A ``(k, n)`` float64 group of :func:`block_sources` whose rows are zero but for those
    given: the still casing axes of a block written without building its (n, k) array.
    Iterating gives the k rows (zeros made for the others); :meth:`copy_to` is what
    :class:`vmeter.io.schema.PackedEncoder` uses."""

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


#: Per stream: (kind, block attribute, field names) for the fields not mapped one to one.
SHAPES: dict[str, tuple[tuple[str, str, tuple[str, ...]], ...]] = {
    "accel": (("columns", "a0", ("ax_m_s2", "ay_m_s2", "az_m_s2",
                                 "rx_rad_s2", "ry_rad_s2", "rz_rad_s2")),),
    "demod": (("complex", "y_act", ("y_act_re_m", "y_act_im_m")),
              ("complex", "y_cor", ("y_cor_re_m", "y_cor_im_m"))),
    "modal": (("matrix", "z_modal", ("z_modal", "n_modes")),),
    "comp_filter": (("matrix", "weights", ("weights", "n_weights")),),
}

#: Streams whose block attribute may be None (written as NaN then): recordings made before the
#: stream existed lack its topic, and their blocks read back with the attribute None.
OPTIONAL: frozenset[str] = frozenset({"density"})
#: Streams a recording may lack: those, and the compensation ones (``MeterBlock.comp``).
MAY_LACK: frozenset[str] = OPTIONAL | frozenset(COMPENSATION)

#: Sampled (non-event) streams, in writing order.
SAMPLED: tuple[TopicSpec, ...] = tuple(s for s in STREAMS.values() if s.rate != "event")
#: The sampled streams every recording of a meter has.
REQUIRED: tuple[TopicSpec, ...] = tuple(s for s in SAMPLED if s.stream not in MAY_LACK)


def array_fields(spec: TopicSpec) -> tuple[str, ...]:
    """The per-sample (array) fields of a stream, in schema order."""
    return tuple(name for name, kind in spec.fields if kind.endswith("[]"))


def _plan(spec: TopicSpec) -> list[tuple[str, str, tuple[str, ...]]]:
    """(kind, attribute, fields) for every attribute of a stream, in field order."""
    shaped = SHAPES.get(spec.stream, ())
    taken = {f for _, _, fs in shaped for f in fs}
    plan = []
    for name in array_fields(spec):
        if name in taken:
            for item in shaped:
                if item[2][0] == name:
                    plan.append(item)
        else:
            plan.append(("plain", name, (name,)))
    return plan


_PLANS = {s.stream: _plan(s) for s in SAMPLED}
# block_sources' plans: bool[] fields told apart from double[] ones
_SOURCE_PLANS = tuple(
    (s, [("bool" if k == "plain" and dict(s.fields)[a] == "bool[]" else k, a, f)
         for k, a, f in _PLANS[s.stream]], s.rate == "full")
    for s in SAMPLED)
for _s in SAMPLED:  # block_sources relies on it: an attribute's fields are consecutive
    assert [f for _, _, fs in _PLANS[_s.stream] for f in fs if f in array_fields(_s)] == list(
        array_fields(_s)), _s.stream


_NONE = np.zeros(0)


def block_sources(b) -> Iterator[tuple[TopicSpec, int, int, dict, list]]:
    """``(spec, t0_ns, dt_ns, ints, groups)`` of every sampled stream of one block, uncopied.

    ``groups`` holds the values of the stream's array fields in schema order, one 2-D array
    ``(k, n)`` per block attribute (``<f8``, or ``uint8`` for ``bool[]``): its ``k``
    consecutive fields of ``n`` values each, as views of the block's arrays (``a0.T``, the
    real and imaginary parts of ``y_act``); a casing with still axes gives a
    :class:`ZeroFilledRows` of its moving ones
    (:meth:`~vmeter.instrument.block.MeterBlock.casing_chunk`).  ``ints`` holds the other
    fields but the header (``n_modes``).  :func:`block_messages` gives the same as field
    dicts.
    """
    for spec, plan, full in _SOURCE_PLANS:
        src = b
        if spec.stream in COMPENSATION:
            src = b.comp
            if src is None:  # compensation off: no messages on its topics
                continue
        ints: dict = {}
        groups: list = []
        for kind, attr, names in plan:
            if kind == "columns" and attr == "a0":  # by its moving axes (the block's a0 unbuilt)
                c = src.casing_chunk()
                if len(c.axes) < len(names):
                    groups.append(ZeroFilledRows(len(names), c.n_samples, {
                        a: c.values[:, j] for j, a in enumerate(c.axes)}))
                    continue
            v = getattr(src, attr)
            if v is None and attr in ADDED_FIELDS.get(spec.stream, ()):
                v = _NONE  # not known (a block from a file before the field): left out
            if v is None and spec.stream in OPTIONAL:
                v = np.full(b.n_samples if full else b.n_out, np.nan)
            if kind == "plain":
                groups.append(np.asarray(v, "<f8").reshape(1, -1))
            elif kind == "bool":
                groups.append(np.asarray(v, bool).view(np.uint8).reshape(1, -1))
            elif kind == "columns":
                groups.append(np.asarray(v, "<f8").T)
            elif kind == "complex":
                c = np.ascontiguousarray(v, np.complex128)
                groups.append(c.view("<f8").reshape(-1, 2).T)
            else:  # matrix
                z = np.asarray(v, "<f8")
                groups.append(z.reshape(1, -1))
                ints[names[1]] = z.shape[1] if z.ndim == 2 else 0
        if full:
            yield spec, b.t0_ns, b.dt_ns, ints, groups
        else:
            yield spec, b.out_t0_ns, b.out_dt_ns, ints, groups


def block_messages(b) -> Iterator[tuple[TopicSpec, int, int, dict]]:
    """``(spec, t0_ns, dt_ns, fields)`` of every sampled stream of one block.

    ``fields`` maps the message's field names to arrays (and ``n_modes`` to an int), ready for
    :func:`vmeter.io.schema.encode`; ``seq`` is the block's.
    """
    for spec, t0_ns, dt_ns, ints, groups in block_sources(b):
        rows = (row.view(bool) if row.dtype == np.uint8 else row for g in groups for row in g)
        fields = dict(zip(array_fields(spec), rows))
        fields.update(ints)
        yield spec, t0_ns, dt_ns, fields


def _complex(re_, im_) -> np.ndarray:
    out = np.empty(re_.shape, np.complex128)
    out.real = re_  # bit-exact (re + 1j*im would turn -0.0 into 0.0)
    out.imag = im_
    return out


def block_arrays(stream: str, d: dict) -> dict[str, np.ndarray]:
    """Decoded fields of one stream (one message, or several concatenated) -> arrays named like
    the attributes of MeterBlock (``a0`` (n, 6), ``y_act`` complex, ``z_modal`` (m, k)).
    A field of :data:`~vmeter.io.schema.ADDED_FIELDS` that the file's messages lack is left
    out."""
    out = {}
    added = ADDED_FIELDS.get(stream, ())
    for kind, attr, names in _PLANS[stream]:
        if kind == "plain":
            if names[0] in added and d[names[0]].size != _count(stream, d, added):
                continue
            out[attr] = d[names[0]]
        elif kind == "columns":
            cols = [d[name] for name in names]
            a = np.empty((cols[0].size, len(cols)), np.float64)
            for i, c in enumerate(cols):
                a[:, i] = c
            out[attr] = a
        elif kind == "complex":
            out[attr] = _complex(d[names[0]], d[names[1]])
        else:
            k = int(d[names[1]])
            z = d[names[0]]
            out[attr] = z.reshape(-1, k) if k else z.reshape(0, 0)
    return out


def _count(stream: str, d: dict, added) -> int:
    """Samples of a decoded plain stream, told by its first field not added later."""
    return next(d[f].size for f in array_fields(STREAMS[stream]) if f not in added)


def sample_count(spec: TopicSpec, d: dict) -> int:
    """Samples in one decoded message; ValueError when its arrays disagree."""
    if spec.stream in SHAPES:
        for kind, _attr, names in _PLANS[spec.stream]:
            if kind == "matrix":
                k = int(d[names[1]])
                size = d[names[0]].size
                if (k == 0 and size) or (k and size % k):
                    raise ValueError(f"{names[0]} of {size} values is not a multiple of "
                                     f"{names[1]}={k}")
                rows = size // k if k else 0
                others = {d[f].size for f in array_fields(spec) if f != names[0]}
                if others - {rows}:
                    raise ValueError(f"arrays of different lengths {sorted(others | {rows})}")
                return rows
    added = ADDED_FIELDS.get(spec.stream, ())
    sizes = {d[f].size for f in array_fields(spec)
             if not (f in added and d[f].size == 0)}  # (a message from before the field)
    if len(sizes) > 1:
        raise ValueError(f"arrays of different lengths {sorted(sizes)}")
    return sizes.pop() if sizes else 0
