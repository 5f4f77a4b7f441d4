"""HDF5 files, read with h5py: every 1-D numeric dataset is a channel named by its path
(``/group/ay``).

The rate is an attribute ``fs`` (also ``fs_hz``, ``sample_rate``, ``sampling_rate``; or
``dt`` / ``wf_increment`` as an interval) of the dataset, else of its group, else of the file;
without one ``--fs`` gives it.  The unit is an attribute ``unit`` (or ``units``,
``unit_str``).  Datasets are read in slices, so a file of any length streams.
"""

from __future__ import annotations

import numpy as np

from vmeter.io.foreign import ChannelInfo, Source, require

_RATE = ("fs", "fs_hz", "sample_rate", "sampling_rate", "sample_rate_hz")
_INTERVAL = ("dt", "dt_s", "wf_increment")
_UNIT = ("unit", "units", "unit_str", "unit_string")


def open(path, *, time_column=None):  # noqa: A001
    """Open an HDF5 file (``time_column`` is not used: rates come from attributes)."""
    return Hdf5Source(path)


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
        x = float(np.asarray(v).reshape(()))
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) and x > 0 else None


class Hdf5Source(Source):
    """HDF5 file: every 1-D numeric dataset is a channel; rate and unit from its attributes."""

    format = "hdf5"

    def __init__(self, path, **_):
        super().__init__(path)
        h5py = require("h5py", "HDF5 files")
        try:
            self._f = h5py.File(str(self.path), "r")
        except Exception as exc:  # noqa: BLE001
            raise self.error(f"not a readable HDF5 file ({_first_line(exc)})") from None
        self._ds = {}
        try:
            self._f.visititems(self._visit)
        except Exception as exc:  # noqa: BLE001
            self.close()
            raise self.error(f"damaged HDF5 file ({_first_line(exc)})") from None
        if not self._ds:
            self.close()
            raise self.error("no 1-D numeric datasets")

    def _visit(self, name, obj):
        import h5py

        if isinstance(obj, h5py.Dataset) and obj.ndim == 1 and obj.dtype.kind in "fiu":
            self._ds["/" + name] = obj

    def close(self):
        """Close the HDF5 file."""
        f = getattr(self, "_f", None)
        if f is not None:
            f.close()
            self._f = None

    def _meta(self, ds):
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

    def canonical(self, name):
        """A dataset path with its leading ``/``."""
        return name if name.startswith("/") else "/" + name

    def channels(self):
        """The 1-D numeric datasets, with rate (if an attribute gives it) and unit."""
        out = []
        for name, ds in self._ds.items():
            fs, unit = self._meta(ds)
            out.append(ChannelInfo(name, int(ds.shape[0]), fs, unit,
                                   "" if fs else "no fs attribute: needs `fs_hz`"))
        return out

    def blocks(self, names, block_samples):
        """Stream the datasets ``names`` in blocks (see :meth:`Source.blocks`)."""
        chans = []
        for n in names:
            key = n if n.startswith("/") else "/" + n
            ds = self._ds.get(key)
            if ds is None:
                raise self.unknown_channel(n)
            chans.append((n, ds, *self._meta(ds), int(ds.shape[0])))
        longest = max(c[-1] for c in chans)
        for a in range(0, longest, block_samples):
            out = []
            for n, ds, fs, unit, length in chans:
                if a >= length:
                    continue
                try:
                    x = np.asarray(ds[a:min(a + block_samples, length)], dtype=np.float64)
                except Exception as exc:  # noqa: BLE001
                    raise self.error(f"dataset {n}: cannot read samples {a}... "
                                     f"({_first_line(exc)})") from None
                d = {"name": n, "data": x, "unit_str": unit, "fs": fs}
                if fs is not None:
                    d["start_s"] = a / fs
                out.append(d)
            yield out


def _first_line(exc) -> str:
    s = str(exc).strip().splitlines()
    return s[0] if s else type(exc).__name__
