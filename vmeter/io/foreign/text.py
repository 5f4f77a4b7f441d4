"""CSV and TSV files: one column per channel, a header row of names, and a time column or a rate.

* Separator: tab, semicolon or comma, whichever the header holds (in that order).
* A decimal comma (``0,125``) is accepted when the separator is not a comma.
* Cells may be quoted (``"0.125"``, as spreadsheets write them); a line may end with the
  separator (one empty cell after the last column).  Every row has the header's number of
  cells: a row with more or fewer is refused with its line number.
* Header cells may carry a unit: ``ay [g]``, ``ay (m/s2)``; a header-less file names its
  columns ``1``, ``2``, ... .  Lines starting with ``#`` and blank lines are skipped.
* The time column is the one given with ``--time``, else the first named ``time``, ``t``,
  ``time_s``, ``t_s``, ``timestamp`` or ``seconds`` (any case; a unit ``s``/``ms``/``us``/``ns``
  in its header cell or name suffix is honoured).  Without one the rate comes from ``--fs``.

Rows are parsed in blocks with :func:`numpy.loadtxt` (C parser; blocks with quoted cells with
the :mod:`csv` module), so a file of any length streams.  Every error names the file's line
number (counted from 1, header and comments included).
"""

from __future__ import annotations

import csv
import io
import itertools
import re

import numpy as np

from vmeter.io.foreign import ChannelInfo, Source

TIME_NAMES = ("time", "t", "time_s", "t_s", "timestamp", "seconds", "zeit", "time_ms", "t_ms",
              "time_us", "time_ns")
_TIME_UNITS = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
_UNIT_RE = re.compile(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$")
_LOADTXT_AT = re.compile(r"at row (\d+), column (\d+)")
_ROWS = 65536
_QUOTE = '"'


def open(path, *, time_column=None):  # noqa: A001 - the reader protocol's name
    """Open a CSV/TSV file, timed by ``time_column`` if given (else a time column is looked for)."""
    return TextSource(path, time_column=time_column)


def _cell(s: str) -> tuple[str, str]:
    s = s.strip().strip('"').strip("'").strip()
    m = _UNIT_RE.match(s)
    if m:
        return m.group(1).strip(), m.group(2).strip()
    return s, ""


def _split(line: str, delimiter: str) -> list[str]:
    """The cells of one line (quotes honoured), without a trailing empty cell."""
    cells = next(csv.reader([line], delimiter=delimiter, quotechar=_QUOTE,
                            skipinitialspace=True), [])
    if len(cells) > 1 and not cells[-1].strip():
        cells = cells[:-1]  # the line ends with the separator
    return cells


class TextSource(Source):
    """CSV/TSV file: a header row of names (units in brackets or parentheses), then numbers."""

    format = "csv"

    def __init__(self, path, *, time_column=None):
        super().__init__(path, time_column=time_column)
        try:
            self._f = io.open(self.path, "r", encoding="utf-8-sig", newline="")  # noqa: SIM115
        except OSError as exc:
            raise self.error(f"cannot read: {exc.strerror}") from None
        try:
            self._parse_header()
        except UnicodeDecodeError:
            self._f.close()
            raise self.error("not a text (UTF-8) CSV file") from None
        except csv.Error as exc:
            self._f.close()
            raise self.error(f"line {self._skip}: {exc}") from None
        except Exception:
            self._f.close()
            raise

    def close(self):
        """Close the text file."""
        self._f.close()

    def _parse_header(self):
        self._skip = 0  # lines before the data
        line = ""
        for line in self._f:
            self._skip += 1
            if line.strip() and not line.lstrip().startswith("#"):
                break
        else:
            raise self.error("no header or data lines")
        if "\x00" in line:
            raise self.error("not a text CSV file (NUL bytes)")
        head = line.rstrip("\r\n")
        self.delimiter = "\t" if "\t" in head else (";" if ";" in head else ",")
        cells = _split(head, self.delimiter)
        numeric = all(_is_number(c.strip().replace(",", ".")) for c in cells)
        if numeric:  # no header: columns are numbered; this line is data
            self._skip -= 1
            names, units = [str(i + 1) for i in range(len(cells))], [""] * len(cells)
            first_data = head
            self.has_header = False
        else:
            self.has_header = True
            parsed = [_cell(c) for c in cells]
            names = [n for n, _ in parsed]
            units = [u for _, u in parsed]
            if any(not n for n in names):
                raise self.error(f"line {self._skip}: the header has an empty column name: "
                                 f"{head[:80]!r}")
            dup = {n for n in names if names.count(n) > 1}
            if dup:
                raise self.error(f"line {self._skip}: the header names column "
                                 f"{sorted(dup)[0]!r} twice")
            first_data = ""
            for ln in self._f:
                if ln.strip() and not ln.lstrip().startswith("#"):
                    first_data = ln.rstrip("\r\n")
                    break
        if not first_data:
            raise self.error("header but no data rows")
        self.decimal_comma = self.delimiter != "," and "," in first_data
        self.names, self.units = names, units
        # time column
        self.time_index = None
        self.time_factor = 1.0
        if self.time_column is not None:
            if self.time_column not in names:
                raise self.error(f"`time_column` {self.time_column}: no such column; the file has: "
                                 f"{', '.join(names)}")
            self.time_index = names.index(self.time_column)
        else:
            low = [n.lower() for n in names]
            for cand in TIME_NAMES:
                if cand in low:
                    self.time_index = low.index(cand)
                    break
        if self.time_index is not None:
            n, u = names[self.time_index].lower(), units[self.time_index].lower()
            suffix = n.rsplit("_", 1)[1] if "_" in n else ""
            unit = u or (suffix if suffix in _TIME_UNITS else "s")
            if unit not in _TIME_UNITS:
                raise self.error(f"time column {names[self.time_index]!r}: unknown time unit "
                                 f"{unit!r} (s, ms, us, ns)")
            self.time_factor = _TIME_UNITS[unit]
        self._f.seek(0)

    def channels(self):
        """The columns other than the time column (length unknown until read)."""
        rate_note = ("timed by column " + repr(self.names[self.time_index])
                     if self.time_index is not None else "no time column: needs `fs_hz`")
        return [ChannelInfo(n, None, None, u, rate_note)
                for i, (n, u) in enumerate(zip(self.names, self.units)) if i != self.time_index]

    def _rows(self):
        """Blocks of data lines (comments and blank lines dropped), each with the file's line
        number of every line."""
        self._f.seek(0)
        lines = iter(self._f)
        lineno = self._skip + 1
        for _ in range(self._skip):
            next(lines, None)
        while True:
            try:
                chunk = list(itertools.islice(lines, _ROWS))
            except UnicodeDecodeError:
                raise self.error(f"not UTF-8 text after line {lineno}") from None
            if not chunk:
                return
            kept = [(lineno + i, ln) for i, ln in enumerate(chunk)
                    if ln.strip() and not ln.lstrip().startswith("#")]
            lineno += len(chunk)
            if kept:
                yield [k for k, _ in kept], [ln for _, ln in kept]

    def blocks(self, names, block_samples):
        """Stream the columns ``names`` in blocks of rows (see :meth:`Source.blocks`)."""
        for n in names:
            if n not in self.names or self.names.index(n) == self.time_index:
                raise self.unknown_channel(n)
        cols = [self.names.index(n) for n in names]
        use = cols + ([self.time_index] if self.time_index is not None else [])
        for linenos, lines in self._rows():
            text = "".join(lines)
            if "\x00" in text:
                i = next(k for k, ln in enumerate(lines) if "\x00" in ln)
                raise self.error(f"line {linenos[i]}: NUL bytes: not a text CSV file")
            if _QUOTE in text:
                arr = self._parse_quoted(linenos, lines, use)
            else:
                self._check_cells(linenos, lines)
                if self.decimal_comma:
                    text = text.replace(",", ".")
                try:
                    arr = np.loadtxt(io.StringIO(text), delimiter=self.delimiter, usecols=use,
                                     ndmin=2, dtype=np.float64, comments=None)
                except ValueError as exc:
                    raise self._loadtxt_error(exc, linenos, lines, use) from None
            block = []
            for j, n in enumerate(names):
                d = {"name": n, "data": arr[:, j], "unit_str": self.units[cols[j]]}
                if self.time_index is not None:
                    d["time"] = arr[:, -1] * self.time_factor
                else:
                    d["fs"] = None
                block.append(d)
            yield block

    # -- rows: cell counts and numbers ---------------------------------------------------------
    def _ragged(self, lineno: int, got: int):
        ncol = len(self.names)
        return self.error(f"line {lineno}: {got} cells, the "
                          f"{'header has' if self.has_header else 'first row has'} {ncol}")

    def _check_cells(self, linenos, lines):
        """Every unquoted line has the header's cells (one more, empty, if it ends with the
        separator)."""
        d, want = self.delimiter, len(self.names) - 1
        for k, ln in zip(linenos, lines):
            c = ln.count(d)
            if c != want and not (c == want + 1 and ln.rstrip("\r\n").rstrip(" ").endswith(d)):
                raise self._ragged(k, c + 1)

    def _bad_cell(self, lineno: int, col: int, cell: str):
        what = "an empty cell" if not cell.strip() else f"{cell.strip()[:40]!r} is not a number"
        hint = ""
        if self.delimiter == "," and "," in cell:
            hint = " (a comma inside a number in a comma-separated file; write 0.125 or use ; as " \
                   "the separator)"
        return self.error(f"line {lineno}, column {col + 1} ({self.names[col]!r}): {what}{hint}")

    def _loadtxt_error(self, exc, linenos, lines, use):
        """The line, column and cell of :func:`numpy.loadtxt`'s complaint (it counts rows from
        0 in the block, columns from 1)."""
        m = _LOADTXT_AT.search(str(exc))
        if m and 0 <= int(m.group(1)) < len(lines):
            row, col = int(m.group(1)), int(m.group(2)) - 1
            cells = lines[row].rstrip("\r\n").split(self.delimiter)
            if 0 <= col < len(cells):
                return self._bad_cell(linenos[row], col, cells[col])
        msg = str(exc).splitlines()[0] if str(exc) else "not a table of numbers"
        return self.error(f"lines {linenos[0]}-{linenos[-1]}: not a table of {len(self.names)} "
                          f"numeric columns ({msg})")

    def _parse_quoted(self, linenos, lines, use):
        """A block with quoted cells, parsed with the csv module."""
        d, ncol = self.delimiter, len(self.names)
        out = np.empty((len(lines), len(use)))
        reader = csv.reader(lines, delimiter=d, quotechar=_QUOTE, skipinitialspace=True,
                            strict=True)
        i = 0
        try:
            for i, cells in enumerate(reader):
                if len(cells) != ncol and not (len(cells) == ncol + 1 and not cells[-1].strip()):
                    raise self._ragged(linenos[i], len(cells))
                for j, c in enumerate(use):
                    cell = cells[c]
                    try:
                        out[i, j] = float(cell.replace(",", ".") if self.decimal_comma else cell)
                    except ValueError:
                        raise self._bad_cell(linenos[i], c, cell) from None
        except csv.Error as exc:
            raise self.error(f"line {linenos[min(i + 1, len(linenos) - 1)]}: {exc}") from None
        if i + 1 != len(lines):  # a quoted cell that runs over a line end
            raise self.error(f"line {linenos[i]}: a quoted cell runs over the end of the line")
        return out


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
