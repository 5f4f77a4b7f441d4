"""HDF5 files, read with h5py: every 1-D numeric dataset is a channel named by its path
(``/group/ay``), and every column of a 2-D one (rows are samples): ``/group/acc[:, 1]``; a
dataset of one column, ``(N, 1)``, is one channel named by its path.

The rate is an attribute ``fs`` (also ``fs_hz``, ``sample_rate``, ``sampling_rate``, ``rate``;
or ``dt``, ``delta``, ``wf_increment``, ``increment`` as an interval) of the dataset, else of its
group, else of the file, else of a ``starting_time`` dataset beside it (NWB); else a time
dataset beside it of the same length (``time``, ``t``, ``times``, ``timestamps``, ``time_s``;
seconds unless its ``unit`` attribute says ms, us or ns) times it sample by sample; without
either ``fs_hz`` gives it.  The unit is an attribute ``unit`` (or ``units``, ``unit_str``).
Datasets are read in slices, so a file of any length streams.

The HDF5 library can loop for ever, or allocate gigabytes, on a damaged file, inside a C call
that Ctrl-C does not reach.  So h5py runs in a reader process (:mod:`vmeter.io.foreign._child`)
that this process asks for the listing and the blocks and waits for under a deadline: each
answer about the file must come within ``read_timeout_s`` (:data:`READ_TIMEOUT_S`), else the
reader is killed and the file is refused in one line naming the deadline.  Ctrl-C and SIGTERM
reach this process, which kills the reader as it closes the source.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import re
import sys
import warnings

import numpy as np

from vmeter.errors import MAX_DURATION_S, InputDataError
from vmeter.io.foreign import ChannelInfo, ForeignFileWarning, Source, _child, require

__all__ = ["READ_TIMEOUT_S", "Hdf5Source", "open"]

#: The rates a recording's int64-nanosecond clock holds (vmeter.io.importer refuses others).
_RATE_RANGE_HZ = (1.0 / MAX_DURATION_S, 1e9)
_RATE = ("fs", "fs_hz", "sample_rate", "sampling_rate", "sample_rate_hz", "rate")
_INTERVAL = ("dt", "dt_s", "delta", "wf_increment", "increment")
_UNIT = ("unit", "units", "unit_str", "unit_string")
#: Names of a dataset that times the datasets beside it, sample by sample.
_TIME = ("time", "t", "times", "timestamps", "time_s")
_TIME_UNITS = {"": 1.0, "s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "ms": 1e-3,
               "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
#: 2-D datasets with more columns than this are not channel tables (images, matrices).
_MAX_COLUMNS = 64
_COLUMN = re.compile(r"^(.*)\[\s*:\s*,\s*(\d+)\s*\]$")

#: Seconds each answer of the HDF5 reader process about the file may take.
READ_TIMEOUT_S = 10.0


def open(path, *, time_column=None, read_timeout_s=READ_TIMEOUT_S):  # noqa: A001
    """Open an HDF5 file (``time_column`` is not used: rates come from attributes)."""
    return Hdf5Source(path, read_timeout_s=read_timeout_s)


def _installed(module: str) -> bool:
    """Whether ``module`` can be imported, without importing it here."""
    if module in sys.modules:
        return sys.modules[module] is not None
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


class Hdf5Source(Source):
    """HDF5 file: every 1-D numeric dataset is a channel; rate and unit from its attributes.

    Parameters
    ----------
    path : path-like
        The HDF5 file.
    read_timeout_s : float
        Seconds each answer of the reading child may take (:data:`READ_TIMEOUT_S`).
    """

    format = "hdf5"

    def __init__(self, path, *, read_timeout_s: float = READ_TIMEOUT_S, **_):
        super().__init__(path)
        if not (read_timeout_s > 0 and math.isfinite(read_timeout_s)):
            raise InputDataError(f"`read_timeout_s` {read_timeout_s}: must be a positive number "
                                 "of seconds")
        if not _installed("h5py"):
            require("h5py", "HDF5 files")  # raises the one line naming the extra
        self.read_timeout_s = float(read_timeout_s)
        self._child = self._local = None
        if _child.available():
            try:
                self._child = _child.Child(__name__, "_serve",
                                           (str(self.path), self.read_timeout_s),
                                           preload=["numpy", "h5py", __name__])
            except _child.ChildDied:
                raise self.error("cannot start the HDF5 reader process") from None
            try:
                listing = self._answer("opening it")
            except BaseException:
                self.close()
                raise
        else:  # no child processes here: h5py in this process, without a deadline
            try:
                self._local = _open(require("h5py", "HDF5 files"), str(self.path))
            except InputDataError as exc:
                raise self.error(str(exc)) from None
            listing = _listed(self._local[1])
        self._listing = [ChannelInfo(n, length, fs, unit, note)
                         for n, length, fs, unit, note in listing]
        self._meta = {c.name: c for c in self._listing}

    def close(self):
        """Stop the reader process (or close the file it would hold)."""
        child, local = self._child, self._local
        self._child = self._local = None
        if child is not None:
            child.close()
        if local is not None:
            local[0].close()

    def _answer(self, what: str):
        """The reader's next answer (its warnings re-issued here), or one line saying why not."""
        while True:
            try:
                kind, payload = self._child.recv(self.read_timeout_s)
            except _child.ChildTimeout:
                raise self.error(f"the HDF5 library gave no answer within "
                                 f"{self.read_timeout_s:g} s while {what} (a damaged file, or "
                                 "a slow disk: raise `read_timeout_s`); stopped") from None
            except _child.ChildDied:
                raise self.error(f"the HDF5 library ended its reader process while {what}: a "
                                 "damaged file") from None
            if kind == "warn":
                warnings.warn(f"{self.path}: {payload}", ForeignFileWarning, stacklevel=2)
                continue
            if kind == "error":
                raise self.error(payload)
            return payload

    def canonical(self, name):
        """A dataset path with its leading ``/``; a column as ``path[:, j]`` (``path[:,j]``
        too; column 0 of a one-column dataset is the dataset)."""
        name = name.strip()
        name = name if name.startswith("/") else "/" + name
        m = _COLUMN.match(name)
        if m:
            name = f"{m.group(1)}[:, {int(m.group(2))}]"
            if name not in getattr(self, "_meta", {}) and int(m.group(2)) == 0:
                return m.group(1)
        return name

    def channels(self):
        """The 1-D numeric datasets and the columns of 2-D ones, with rate (if an attribute
        gives it, or how a time dataset times them) and unit."""
        return list(self._listing)

    def blocks(self, names, block_samples):
        """Stream the datasets ``names`` in blocks (see :meth:`Source.blocks`)."""
        keys = []
        for n in names:
            key = self.canonical(n)
            if key not in self._meta:
                raise self.unknown_channel(n)
            keys.append(key)
        if self._local is not None:
            try:
                for got in _blocks(self._local[1], keys, int(block_samples), None):
                    for d in got:
                        d["name"] = names[keys.index(d["name"])]
                    yield got
            except InputDataError as exc:
                raise self.error(str(exc)) from None
            return
        try:
            self._child.send(("blocks", keys, int(block_samples)))
        except _child.ChildDied:
            raise self.error("the HDF5 reader process ended") from None
        while True:
            got = self._answer("reading its datasets")
            if got is None:
                return
            for d in got:
                d["name"] = names[keys.index(d["name"])]
            yield got


# ---------------------------------------------------------------------------------------------
# the reader process: h5py, one file, answers over its socket

def _attr_str(v) -> str:
    if isinstance(v, bytes):
        try:
            return v.decode("utf-8")
        except UnicodeDecodeError:
            return ""
    if isinstance(v, np.ndarray) and v.size == 1:
        return _attr_str(v.reshape(()).item())
    return v if isinstance(v, str) else ""


def _attr_float(v) -> float | None:
    try:
        with np.errstate(all="ignore"):
            x = float(np.asarray(v).reshape(()))
    except (TypeError, ValueError, OverflowError):
        return None
    return x if math.isfinite(x) and x > 0 else None


def _attr(holder, key: str):
    """Attribute ``key`` of ``holder``, its floating-point type checked before it is read.

    A float type whose sign, exponent or mantissa lies outside its own bytes (HDF5 spec
    IV.A.2.d, the floating-point class's bit field and properties) is damage: a recent HDF5
    library refuses it, an older one (h5py 3.11's) converts it to whatever the bits give.
    """
    tid = holder.attrs.get_id(key).get_type()
    if hasattr(tid, "get_fields"):  # (h5py's TypeFloatID)
        spos, epos, esize, mpos, msize = tid.get_fields()
        bits = 8 * tid.get_size()
        if not (0 <= spos < bits and esize > 0 and 0 <= epos and epos + esize <= bits
                and msize > 0 and 0 <= mpos and mpos + msize <= bits):
            raise ValueError(f"attribute {key!r} of {holder.name}: a {bits}-bit float type "
                             f"with its exponent at bits {epos}..{epos + esize - 1}")
    return holder.attrs[key]


def _rate(fs_hz: float, key: str, holder) -> float:
    """A rate read from attribute ``key``, refused (ValueError) outside what a recording's
    nanosecond clock holds: such a value is a damaged or mis-written attribute, not a rate."""
    if not _RATE_RANGE_HZ[0] <= fs_hz <= _RATE_RANGE_HZ[1]:
        raise ValueError(f"attribute {key!r} of {holder.name} gives {fs_hz:.6g} Hz, not a "
                         f"sample rate ({_RATE_RANGE_HZ[0]:.3g} to {_RATE_RANGE_HZ[1]:.0e} Hz)")
    return fs_hz


def _meta(ds):
    """(fs, unit) of a dataset from its attributes, its group's, the file's and those of a
    ``starting_time`` dataset beside it (NWB's TimeSeries)."""
    fs = None
    unit = ""
    holders = [ds, ds.parent, ds.file]
    if "starting_time" in ds.parent:
        holders.append(ds.parent["starting_time"])
    for holder in holders:
        a = holder.attrs
        if fs is None:
            for k in _RATE:
                v = _attr_float(_attr(holder, k)) if k in a else None
                if v:
                    fs = _rate(v, k, holder)
                    break
            else:
                for k in _INTERVAL:
                    dt = _attr_float(_attr(holder, k)) if k in a else None
                    if dt and math.isfinite(1.0 / dt):
                        fs = _rate(1.0 / dt, k, holder)
                        break
        if holder is ds:
            for k in _UNIT:
                if k in a:
                    unit = _attr_str(a[k])
                    break
    return fs, unit


def _first_line(exc) -> str:
    s = str(exc).strip().splitlines()
    return s[0] if s else type(exc).__name__


def _serve(sock, path: str, timeout_s: float) -> None:
    """The reader's work (in its own process): open ``path``, send its listing, then blocks as
    asked; each HDF5 call under an alarm."""
    alarm = _child.Alarm(timeout_s)

    def send(kind, payload=None, caught=()):
        for w in caught:
            _child.send(sock, ("warn", " ".join(str(w.message).split())))
        _child.send(sock, (kind, payload))

    try:
        h5py = require("h5py", "HDF5 files")
    except InputDataError as exc:
        send("error", str(exc))
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with alarm:
                _, listing = _open(h5py, path)
        except InputDataError as exc:
            send("error", str(exc), caught)
            return
        send("ok", _listed(listing), caught)
        del caught[:]
        while True:
            try:
                msg = _child.recv(sock)
            except _child.ChildDied:
                return
            if msg[0] != "blocks":
                return
            _, keys, block = msg
            try:
                for out in _blocks(listing, keys, block, alarm):
                    send("ok", out, caught)
                    del caught[:]
            except InputDataError as exc:
                send("error", str(exc), caught)
                return
            send("ok", None, caught)
            del caught[:]


class _Chan:
    """One channel of the file: a dataset, or one column of it, and how it is timed."""

    __slots__ = ("ds", "col", "fs", "unit", "time", "time_factor")

    def __init__(self, ds, col, fs, unit, time=None, time_factor=1.0):
        self.ds, self.col, self.fs, self.unit = ds, col, fs, unit
        self.time, self.time_factor = time, time_factor

    @property
    def length(self) -> int:
        return int(self.ds.shape[0])

    def read(self, a: int, b: int):
        return self.ds[a:b] if self.col is None else self.ds[a:b, self.col]

    def note(self) -> str:
        if self.fs:
            return ""
        if self.time is not None:
            return f"timed by dataset {self.time.name}"
        return "no rate attribute or time dataset: needs `fs_hz`"


def _listed(listing) -> list[tuple]:
    """``(name, samples, fs, unit, note)`` of each channel (what the reader process sends)."""
    return [(n, c.length, c.fs, c.unit, c.note()) for n, c in listing.items()]


def _time_dataset(ds):
    """A 1-D time dataset beside ``ds`` of its length, and its factor to seconds, or None."""
    group = ds.parent
    for name in _TIME:
        t = group.get(name)
        if (t is None or t == ds or not hasattr(t, "ndim") or t.ndim != 1
                or t.dtype.kind not in "fiu" or t.shape[0] != ds.shape[0]):
            continue
        unit = _attr_str(t.attrs.get("unit", t.attrs.get("units", ""))).strip().lower()
        if unit in _TIME_UNITS:
            return t, _TIME_UNITS[unit]
    return None


def _open(h5py, path):
    """The open file and ``{name: _Chan}`` of its 1-D numeric datasets and 2-D columns."""
    try:
        f = h5py.File(path, "r")
    except Exception as exc:  # noqa: BLE001 - the library raises many kinds on garbage
        raise InputDataError(f"not a readable HDF5 file ({_first_line(exc)})") from None
    found = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fiu" and (
                obj.ndim == 1 or (obj.ndim == 2 and 1 <= obj.shape[1] <= _MAX_COLUMNS)):
            found["/" + name] = obj

    try:
        f.visititems(visit)
        listing, timing = {}, set()
        for n, ds in found.items():
            fs, unit = _meta(ds)
            time, factor = (None, 1.0) if fs else (_time_dataset(ds) or (None, 1.0))
            if time is not None:
                timing.add(time.name)
            if ds.ndim == 1 or ds.shape[1] == 1:
                listing[n] = _Chan(ds, None if ds.ndim == 1 else 0, fs, unit, time, factor)
            else:
                for j in range(ds.shape[1]):
                    listing[f"{n}[:, {j}]"] = _Chan(ds, j, fs, unit, time, factor)
        for n in timing:  # a time dataset is no channel
            listing.pop(n, None)
    except Exception as exc:  # noqa: BLE001
        raise InputDataError(f"damaged HDF5 file ({_first_line(exc)})") from None
    if not listing:
        raise InputDataError("no 1-D numeric datasets or 2-D tables of columns")
    return f, listing


def _blocks(listing, keys, block_samples, alarm):
    chans = [(k, listing[k]) for k in keys]
    longest = max(c.length for _, c in chans)
    for a in range(0, longest, block_samples):
        out = []
        for n, c in chans:
            length = c.length
            if a >= length:
                continue
            b = min(a + block_samples, length)
            try:
                with alarm or contextlib.nullcontext(), np.errstate(all="ignore"):  # NaN, inf:
                    # refused by the importer
                    x = np.asarray(c.read(a, b), dtype=np.float64)
                    t = (None if c.time is None else
                         np.asarray(c.time[a:b], dtype=np.float64) * c.time_factor)
            except Exception as exc:  # noqa: BLE001
                raise InputDataError(f"dataset {n}: cannot read samples "
                                     f"{a}... ({_first_line(exc)})") from None
            d = {"name": n, "data": x, "unit_str": c.unit}
            if t is not None:
                d["time"] = t
            else:
                d["fs"] = c.fs
                if c.fs is not None:
                    d["start_s"] = a / c.fs
            out.append(d)
        yield out
