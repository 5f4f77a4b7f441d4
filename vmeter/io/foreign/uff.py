"""Universal File Format data sets 58 (ASCII) and 58b (binary): function at a nodal DOF, read
with pyuff.

Each 58 record with an even abscissa is one channel, named by its ``id1`` when that is unique
(else ``set<N>``, N counting all records from 1); the sample interval is ``abscissa_inc``, the
start ``abscissa_min``, the unit the ordinate units label.  A record is one whole channel, so a
UFF file is read one mapped channel at a time (the format has no blocks).  A file that does not
end with a record's closing ``-1`` line is refused as truncated (pyuff would drop the last
record without a word); the closing line may be padded with blanks to 80 columns, as HBM catman
writes it, and lines may end in CR LF.
"""

from __future__ import annotations

import math

import numpy as np

from vmeter.io.foreign import ChannelInfo, Source, require


def open(path, *, time_column=None):  # noqa: A001
    """Open a UFF 58/58b file (``time_column`` is not used: records carry their abscissa)."""
    return UffSource(path)


class UffSource(Source):
    """UFF 58/58b file (pyuff): each function record is a channel."""

    format = "uff"

    def __init__(self, path, **_):
        super().__init__(path)
        pyuff = require("pyuff", "UFF files")
        if not _ends_with_closing_line(self.path):
            raise self.error("truncated or not a UFF file (no closing -1 line)")
        try:
            self._u = pyuff.UFF(str(self.path))
            types = [int(t) for t in self._u.get_set_types()]
        except Exception as exc:  # noqa: BLE001
            raise self.error(f"not a readable UFF file ({_first_line(exc)})") from None
        self._sets = [i for i, t in enumerate(types) if t == 58]
        if not self._sets:
            raise self.error(f"no data set 58 (set types {sorted(set(types))})")
        self._head = {}
        for i in self._sets:
            try:
                with np.errstate(all="ignore"):
                    self._head[i] = self._u.read_sets(i, header_only=True)
            except Exception as exc:  # noqa: BLE001
                raise self.error(f"record {i + 1}: damaged 58 header ({_first_line(exc)})") from None
        ids = [str(self._head[i].get("id1", "")).strip() for i in self._sets]
        self._names = {}
        for i, id1 in zip(self._sets, ids):
            ok = id1 and id1 != "NONE" and ids.count(id1) == 1
            self._names[id1 if ok else f"set{i + 1}"] = i

    def _meta(self, i):
        h = self._head[i]
        try:
            inc = float(h.get("abscissa_inc", 0.0))
            x0 = float(h.get("abscissa_min", 0.0))
            n = int(h.get("num_pts", 0))
        except (TypeError, ValueError, OverflowError):
            raise self.error(f"record {i + 1}: damaged 58 header") from None
        for what, v in (("abscissa increment", inc), ("abscissa start", x0)):
            if not math.isfinite(v):
                raise self.error(f"record {i + 1}: damaged 58 header ({what} {v})")
        even = int(h.get("abscissa_spacing", 1)) == 1 and inc > 0
        unit = str(h.get("ordinate_axis_units_lab", "")).strip()
        return n, (1.0 / inc if even else None), x0, "" if unit == "NONE" else unit, int(
            h.get("func_type", 0))

    def channels(self):
        """Every function record, with rate (even abscissa only), unit and function type."""
        out = []
        for name, i in self._names.items():
            n, fs, _, unit, ft = self._meta(i)
            note = "" if ft == 1 else f"function type {ft} (not a time response)"
            out.append(ChannelInfo(name, n, fs, unit, note if fs else note or "uneven abscissa"))
        return out

    def _read(self, name):
        i = self._names[name]
        n, fs, x0, unit, ft = self._meta(i)
        if ft not in (0, 1):  # 1: time response, 0: general/unknown
            raise self.error(f"record {i + 1} ({name}) is function type {ft}, not a time "
                             "response (58 function type 1)")
        try:
            with np.errstate(all="ignore"):  # its values are checked here and by the importer
                s = self._u.read_sets(i)
        except Exception as exc:  # noqa: BLE001
            raise self.error(f"record {i + 1} ({name}): cannot read ({_first_line(exc)})") from None
        data = s.get("data")
        if data is None or np.iscomplexobj(data) or len(data) != n:
            raise self.error(f"record {i + 1} ({name}): {0 if data is None else len(data)} "
                             f"real values, the header says {n}")
        d = {"name": name, "data": np.asarray(data, dtype=np.float64), "unit_str": unit}
        if fs is not None:
            d["fs"], d["start_s"] = fs, x0
        else:
            d["time"] = np.asarray(s["x"], dtype=np.float64)
        return d

    def blocks(self, names, block_samples):
        """The records ``names``, one whole record per block (UFF 58 has no partial read)."""
        for n in names:
            if n not in self._names:
                raise self.unknown_channel(n)
        for n in names:
            yield [self._read(n)]


def _ends_with_closing_line(path) -> bool:
    """Whether the file ends with a closing ``    -1`` delimiter, blanks after it allowed
    (catman pads the closing line to 80 columns)."""
    size = path.stat().st_size
    with path.open("rb") as f:
        f.seek(max(0, size - 4096))  # the last line and any padding after it
        tail = f.read()
    lines = [ln.rstrip() for ln in tail.splitlines() if ln.strip()]
    # the delimiter is "    -1" (I6); in 58b it follows the binary data on the same line
    return bool(lines) and (lines[-1].endswith(b"    -1") or lines[-1] == b"-1")


def _first_line(exc) -> str:
    s = str(exc).strip().splitlines()
    return s[0] if s else type(exc).__name__
