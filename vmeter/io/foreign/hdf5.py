"""HDF5 files, read with h5py: every 1-D numeric dataset is a channel named by its path
(``/group/ay``).

The rate is an attribute ``fs`` (also ``fs_hz``, ``sample_rate``, ``sampling_rate``; or
``dt`` / ``wf_increment`` as an interval) of the dataset, else of its group, else of the file;
without one ``fs_hz`` gives it.  The unit is an attribute ``unit`` (or ``units``,
``unit_str``).  Datasets are read in slices, so a file of any length streams.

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
import sys
import warnings

import numpy as np

from vmeter.errors import InputDataError
from vmeter.io.foreign import ChannelInfo, ForeignFileWarning, Source, _child, require

__all__ = ["READ_TIMEOUT_S", "Hdf5Source", "open"]

_RATE = ("fs", "fs_hz", "sample_rate", "sampling_rate", "sample_rate_hz")
_INTERVAL = ("dt", "dt_s", "wf_increment")
_UNIT = ("unit", "units", "unit_str", "unit_string")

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
            listing = [(n, int(ds.shape[0]), fs, unit)
                       for n, (ds, fs, unit) in self._local[1].items()]
        self._listing = [ChannelInfo(n, length, fs, unit,
                                     "" if fs else "no fs attribute: needs `fs_hz`")
                         for n, length, fs, unit in listing]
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
        """A dataset path with its leading ``/``."""
        return name if name.startswith("/") else "/" + name

    def channels(self):
        """The 1-D numeric datasets, with rate (if an attribute gives it) and unit."""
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


def _meta(ds):
    """(fs, unit) of a dataset from its attributes, its group's and the file's."""
    fs = None
    unit = ""
    for holder in (ds, ds.parent, ds.file):
        a = holder.attrs
        if fs is None:
            for k in _RATE:
                if k in a and _attr_float(a[k]):
                    fs = _attr_float(a[k])
                    break
            else:
                for k in _INTERVAL:
                    if k in a and _attr_float(a[k]):
                        fs = 1.0 / _attr_float(a[k])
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
        send("ok", [(n, int(ds.shape[0]), fs, unit) for n, (ds, fs, unit) in listing.items()],
             caught)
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


def _open(h5py, path):
    """The open file and ``{path: (dataset, fs, unit)}`` of its 1-D numeric datasets."""
    try:
        f = h5py.File(path, "r")
    except Exception as exc:  # noqa: BLE001 - the library raises many kinds on garbage
        raise InputDataError(f"not a readable HDF5 file ({_first_line(exc)})") from None
    found = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and obj.ndim == 1 and obj.dtype.kind in "fiu":
            found["/" + name] = obj

    try:
        f.visititems(visit)
        listing = {n: (ds, *_meta(ds)) for n, ds in found.items()}
    except Exception as exc:  # noqa: BLE001
        raise InputDataError(f"damaged HDF5 file ({_first_line(exc)})") from None
    if not listing:
        raise InputDataError("no 1-D numeric datasets")
    return f, listing


def _blocks(listing, keys, block_samples, alarm):
    chans = [(k, *listing[k]) for k in keys]
    longest = max(int(ds.shape[0]) for _, ds, _, _ in chans)
    for a in range(0, longest, block_samples):
        out = []
        for n, ds, fs, unit in chans:
            length = int(ds.shape[0])
            if a >= length:
                continue
            try:
                with alarm or contextlib.nullcontext(), np.errstate(all="ignore"):  # NaN, inf:
                    # refused by the importer
                    x = np.asarray(ds[a:min(a + block_samples, length)], dtype=np.float64)
            except Exception as exc:  # noqa: BLE001
                raise InputDataError(f"dataset {n}: cannot read samples "
                                     f"{a}... ({_first_line(exc)})") from None
            d = {"name": n, "data": x, "unit_str": unit, "fs": fs}
            if fs is not None:
                d["start_s"] = a / fs
            out.append(d)
        yield out
