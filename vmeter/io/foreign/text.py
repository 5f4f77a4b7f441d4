"""CSV and TSV files: one column per channel, a header row of names, and a time column or a rate.

* Separator: tab, semicolon or comma, whichever the header holds (in that order).
* A decimal comma (``0,125``) is accepted when the separator is not a comma.
* Cells may be quoted (``"0.125"``, as spreadsheets write them); a line may end with the
  separator (one empty cell after the last column).  Every row has the header's number of
  cells: a row with more or fewer is refused with its line number.
* Header cells may carry a unit: ``ay [g]``, ``ay (m/s2)``; a header-less file names its
  columns ``1``, ``2``, ... .  Lines starting with ``#`` and blank lines are skipped.
* Excel's first line ``sep=;`` names the separator.
* The time column is the one given with ``--time``, else the first named ``time``, ``t``,
  ``time_s``, ``t_s``, ``timestamp`` or ``seconds`` (any case; a unit ``s``/``ms``/``us``/``ns``
  in its header cell or name suffix is honoured).  Without one the rate comes from ``--fs``.
  Times since the epoch are recognised by their size (1990-2100 in s, ms, us or ns; Sensor
  Logger's ``time`` is ns since 1970), and so are ISO 8601 date-times
  (``2024-03-05T10:15:30.125Z``); both are said in one line (:attr:`TextSource.time_note`)
  and the times counted from the first sample, in whole nanoseconds where the file has them.

Rows are parsed in blocks of about 8 MB cut at line ends with pyarrow's CSV reader
(:func:`pyarrow.csv.read_csv`, one block at a time, so a file of any length streams; within a
block on pyarrow's threads; the next block read and parsed while the caller writes this one).
A block that reader does not take whole (a comment or blank line, a ragged row, a bad or empty
cell, a quoted cell that runs over a line, bytes that are not UTF-8, a line end that is only CR) is
parsed again line by line with :func:`numpy.loadtxt` and the :mod:`csv` module, which name the
fault: every error names the file's line number (counted from 1, header and comments
included) and the column.
"""

from __future__ import annotations

import csv
import datetime
import io
import re

import numpy as np

from vmeter.io.foreign import ChannelInfo, Source

TIME_NAMES = ("time", "t", "time_s", "t_s", "timestamp", "seconds", "zeit", "time_ms", "t_ms",
              "time_us", "time_ns")
_TIME_UNITS = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
_UNIT_RE = re.compile(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$")
_LOADTXT_AT = re.compile(r"at row (\d+), column (\d+)")
_QUOTE = '"'
#: Bytes per parsed block (cut at a line end).
_BLOCK_BYTES = 1 << 23
#: Bytes per block of pyarrow's parser within one (its threads parse blocks side by side).
_ARROW_BLOCK_BYTES = 1 << 20
_SEP_LINE = re.compile(r'^\s*"?sep=(.)"?\s*$', re.IGNORECASE)
_ISO = re.compile(r"^\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(:\d{2}(\.\d+)?)?(Z|[+-]\d{2}:?\d{2})?$")
_INTEGER = re.compile(r"^[+-]?\d+$")
#: Seconds since 1970 of the years 1990 and 2100: a time column whose first value lies there,
#: in s, ms, us or ns, counts from the epoch.
_EPOCH_S = (631152000.0, 4102444800.0)
_EPOCH_UNITS = (("s", 1.0, "seconds"), ("ms", 1e-3, "milliseconds"),
                ("us", 1e-6, "microseconds"), ("ns", 1e-9, "nanoseconds"))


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
        sep = None
        for line in self._f:
            self._skip += 1
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            m = _SEP_LINE.match(line.rstrip("\r\n"))
            if sep is None and m and self._skip == 1:  # Excel's "sep=;" line
                sep = m.group(1)
                continue
            break
        else:
            raise self.error("no header or data lines")
        if "\x00" in line:
            raise self.error("not a text CSV file (NUL bytes)")
        head = line.rstrip("\r\n")
        self.delimiter = sep or ("\t" if "\t" in head else (";" if ";" in head else ","))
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
            self._time_kind(_split(first_data, self.delimiter), unit if (u or suffix in
                                                                          _TIME_UNITS) else None)
        self.trailing = first_data.rstrip(" ").endswith(self.delimiter) and len(
            first_data.split(self.delimiter)) == len(names) + 1
        self._f.seek(0)
        self._data_offset = self._offset_of_line(self._skip)

    def _offset_of_line(self, k: int) -> int:
        """The byte offset of line ``k`` (from 0), lines counted as text mode counts them (LF,
        CR LF or CR), after a UTF-8 byte order mark."""
        with self.path.open("rb") as f:
            buf = f.read(1 << 16)
            pos = 3 if buf.startswith(b"\xef\xbb\xbf") else 0
            eof = False
            for _ in range(k):
                while True:
                    end = _line_end(buf, pos, eof)
                    if end is not None:
                        break
                    more = f.read(1 << 16)
                    eof = not more
                    buf += more
                pos = end
        return pos

    def _time_kind(self, cells, stated):
        """How the time column's cells are read: ``time_kind`` ``float`` (seconds × factor),
        ``int`` (a whole count of ``time_factor`` since the epoch) or ``iso`` (ISO 8601);
        ``time_note`` says an epoch or date-time clock, ``time_origin`` its first sample."""
        self.time_kind, self.time_note, self.time_origin = "float", "", None
        self._t_origin = None  # raw value of the first time, subtracted from every time
        name = self.names[self.time_index]
        if self.time_index >= len(cells):
            return  # (a short row: refused with its line when read)
        cell = cells[self.time_index].strip().strip('"').strip()
        if _ISO.match(cell):
            self.time_kind = "iso"
            zone = cell.endswith("Z") or bool(re.search(r"[+-]\d{2}:?\d{2}$", cell))
            self._iso_utc = zone
            self._clock = "ISO 8601 date-times"
            self.time_note = (f"time column {name!r}: ISO 8601 date-times "
                              f"({'UTC' if zone else 'no time zone'}), from {cell}; times "
                              "are counted from that first sample")
            self.time_origin = cell
            return
        try:
            v = float(cell.replace(",", ".") if self.decimal_comma else cell)
        except ValueError:
            return  # (refused with its line when read)
        units = [(u, f, w) for u, f, w in _EPOCH_UNITS if stated is None or
                 _TIME_UNITS.get(u) == _TIME_UNITS[stated]]
        for _, f, words in units:
            if _EPOCH_S[0] <= v * f <= _EPOCH_S[1]:
                self.time_factor = f
                self.time_kind = "int" if _INTEGER.match(cell) else "float"
                self._t_origin = int(cell) if self.time_kind == "int" else v
                start = datetime.datetime.fromtimestamp(
                    int(v * f), tz=datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
                self.time_origin = start
                self._clock = f"{words} since 1970"
                self.time_note = (f"time column {name!r}: {words} since 1970-01-01 (the "
                                  f"epoch), from {start}; times are counted from that first "
                                  "sample")
                return

    def channels(self):
        """The columns other than the time column (length unknown until read)."""
        rate_note = ("timed by column " + repr(self.names[self.time_index])
                     if self.time_index is not None else "no time column: needs `fs_hz`")
        if self.time_index is not None and self.time_note:
            rate_note += f" ({self._clock})"
        return [ChannelInfo(n, None, None, u, rate_note)
                for i, (n, u) in enumerate(zip(self.names, self.units)) if i != self.time_index]

    def _chunks(self):
        """Blocks of whole lines of the data (``bytearray``, each a new buffer)."""
        with self.path.open("rb") as f:
            f.seek(self._data_offset)
            rest = b""
            while True:
                buf = bytearray(len(rest) + _BLOCK_BYTES)
                buf[:len(rest)] = rest
                got = f.readinto(memoryview(buf)[len(rest):])
                del buf[len(rest) + got:]
                if not buf:
                    return
                if got:
                    cut = buf.rfind(b"\n") + 1 or buf.rfind(b"\r") + 1
                    if not cut:
                        rest = bytes(buf)
                        continue
                    rest = bytes(buf[cut:])
                    del buf[cut:]
                else:
                    rest = b""
                yield buf
                if not got:
                    return

    def blocks(self, names, block_samples):
        """Stream the columns ``names`` in blocks of rows (see :meth:`Source.blocks`)."""
        for n in names:
            if n not in self.names or self.names.index(n) == self.time_index:
                raise self.unknown_channel(n)
        cols = [self.names.index(n) for n in names]
        lineno = self._skip + 1  # of the block's first line
        for chunk, got in self._parsed(cols):
            if got is None:
                lines, got = self._slow(lineno, chunk, cols)
                lineno += lines
                if got is None:  # only blank and comment lines
                    continue
            else:
                rows, (data, raw_t) = got
                lineno += rows  # every line a row (a blank line fails _fast)
                got = data, None if raw_t is None else self._seconds(raw_t)
            data, t = got
            block = []
            for j, n in enumerate(names):
                d = {"name": n, "data": data[j], "unit_str": self.units[cols[j]]}
                if t is not None:
                    d["time"] = t
                else:
                    d["fs"] = None
                block.append(d)
            yield block

    def _parsed(self, cols):
        """``(block, _fast(block))`` for each block of the file, in order: the next block is
        read and parsed on a thread of its own while the caller handles this one (pyarrow's
        parse and the caller's writing share the cores instead of taking turns)."""
        import concurrent.futures

        chunks = self._chunks()

        def next_parsed():
            chunk = next(chunks, None)
            return None if chunk is None else (chunk, self._fast(chunk, cols))

        ex = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="vmeter-csv")
        try:
            ahead = ex.submit(next_parsed)
            while (got := ahead.result()) is not None:
                ahead = ex.submit(next_parsed)
                yield got
        finally:  # (at the end, on an error, Ctrl-C or a caller that stops early)
            ex.shutdown(wait=True, cancel_futures=True)
            chunks.close()

    # -- times -----------------------------------------------------------------------------------
    def _seconds(self, raw) -> np.ndarray:
        """Seconds of the time column's values (``float`` array, or int64 counts / ISO
        nanoseconds), from the first sample for an epoch or date-time clock."""
        if self.time_kind == "float":
            if self._t_origin is None:
                return np.asarray(raw, dtype=np.float64) * self.time_factor
            return (np.asarray(raw, dtype=np.float64) - self._t_origin) * self.time_factor
        raw = np.asarray(raw, dtype=np.int64)
        if self._t_origin is None:  # ISO: the first date-time read
            self._t_origin = int(raw[0]) if raw.size else None
        factor = 1e-9 if self.time_kind == "iso" else self.time_factor
        return (raw - np.int64(self._t_origin)).astype(np.float64) * factor

    def _slow_times(self, linenos, lines) -> np.ndarray:
        """The time column of an ``int`` or ``iso`` clock, cell by cell (errors name the
        line)."""
        ti, out = self.time_index, np.empty(len(lines), dtype=np.int64)
        for i, (k, ln) in enumerate(zip(linenos, lines)):
            cells = _split(ln.rstrip("\r\n"), self.delimiter)
            cell = cells[ti].strip() if ti < len(cells) else ""
            v = (_iso_ns(cell) if self.time_kind == "iso"
                 else int(cell) if _INTEGER.match(cell) else None)
            if v is None:
                what = ("not an ISO 8601 date-time" if self.time_kind == "iso"
                        else "not a whole number like the first time")
                raise self.error(f"line {k}, column {ti + 1} ({self.names[ti]!r}): "
                                 + (f"{cell[:40]!r} is {what}" if cell else "an empty cell"))
            out[i] = v
        return out

    # -- blocks: pyarrow's CSV reader, else line by line ------------------------------------------
    def _fast(self, chunk: bytes, cols):
        """``(rows, (columns, time column))`` of a block by pyarrow's CSV reader (the time
        column as read: :meth:`_seconds` makes it seconds), or None where it does not take the
        block whole (then :meth:`_slow` reads it and names the fault)."""
        arrow = _arrow()
        if arrow is None or b"\x00" in chunk or b"#" in chunk or (
                b"\r" in chunk and chunk.count(b"\r") != chunk.count(b"\r\n")):
            return None
        pa, pacsv = arrow
        ncol = len(self.names) + (1 if self.trailing else 0)
        colnames = [f"c{i}" for i in range(ncol)]
        types = {f"c{i}": pa.float64() for i in cols}
        ti = self.time_index
        if ti is not None:
            types[f"c{ti}"] = {"float": pa.float64(), "int": pa.int64(),
                               "iso": pa.timestamp("ns", "UTC" if getattr(
                                   self, "_iso_utc", False) else None)}[self.time_kind]
        include = [f"c{i}" for i in cols] + ([f"c{ti}"] if ti is not None else [])
        if self.trailing:
            types[colnames[-1]] = pa.string()
            include.append(colnames[-1])
        try:
            tab = pacsv.read_csv(
                pa.py_buffer(chunk),
                # blocks of 1 MB: the threads share an 8 MB block of the file in eight parts
                read_options=pacsv.ReadOptions(column_names=colnames, use_threads=True,
                                               block_size=_ARROW_BLOCK_BYTES),
                # a blank line fails the block (so its rows are its lines, for line numbers)
                parse_options=pacsv.ParseOptions(delimiter=self.delimiter, quote_char=_QUOTE,
                                                 ignore_empty_lines=False),
                convert_options=pacsv.ConvertOptions(
                    column_types=types, include_columns=include, null_values=[],
                    strings_can_be_null=False, quoted_strings_can_be_null=False,
                    decimal_point="," if self.decimal_comma else "."))
        except pa.ArrowCancelled:
            # Ctrl-C while pyarrow parsed: its own handler took the signal
            raise KeyboardInterrupt from None
        except (pa.ArrowException, ValueError):
            return None
        if tab.num_rows == 0:
            return None
        if self.trailing:
            import pyarrow.compute as pc

            longest = pc.max(pc.utf8_length(tab.column(colnames[-1]))).as_py()
            if longest:
                return None  # a cell after the last column: ragged (named by _slow)
        data = [tab.column(f"c{c}").to_numpy() for c in cols]
        t = None
        if ti is not None:
            col = tab.column(f"c{ti}")
            if self.time_kind == "iso":
                col = col.cast(pa.timestamp("ns")).cast(pa.int64())
            t = col.to_numpy()
        return tab.num_rows, (data, t)

    def _slow(self, lineno: int, chunk: bytes, cols):
        """``(lines in the block, (columns, seconds))`` of a block read line by line (every
        fault named by line and column; None for a block of no data lines)."""
        try:
            text = chunk.decode("utf-8")
        except UnicodeDecodeError as exc:
            k = lineno + chunk[:exc.start].count(b"\n")
            raise self.error(f"line {k}: not UTF-8 text") from None
        all_lines = io.StringIO(text, newline="").readlines()
        kept = [(lineno + i, ln) for i, ln in enumerate(all_lines)
                if ln.strip() and not ln.lstrip().startswith("#")]
        if not kept:
            return len(all_lines), None
        linenos, lines = [k for k, _ in kept], [ln for _, ln in kept]
        ti = self.time_index
        float_time = ti is not None and self.time_kind == "float"
        use = cols + ([ti] if float_time else [])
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
        if ti is None:
            return len(all_lines), (arr.T, None)
        raw = arr[:, -1] if float_time else self._slow_times(linenos, lines)
        return len(all_lines), ((arr[:, :-1] if float_time else arr).T, self._seconds(raw))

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


def _line_end(buf: bytes, pos: int, eof: bool) -> int | None:
    """Offset after the line starting at ``pos`` (LF, CR LF or CR), or None if ``buf`` ends
    first and more may come."""
    lf, cr = buf.find(b"\n", pos), buf.find(b"\r", pos)
    ends = [i for i in (lf, cr) if i >= 0]
    if not ends:
        return len(buf) if eof else None
    i = min(ends)
    if buf[i:i + 1] == b"\r":
        if i + 1 == len(buf) and not eof:
            return None  # a CR LF may be cut here
        if buf[i + 1:i + 2] == b"\n":
            return i + 2
    return i + 1


_ISO_PARTS = re.compile(r"^(\d{4}-\d{2}-\d{2})[T ](\d{2}:\d{2}(?::\d{2})?)(?:\.(\d+))?"
                        r"(Z|[+-]\d{2}:?\d{2})?$")


def _iso_ns(cell: str) -> int | None:
    """Nanoseconds since 1970 of an ISO 8601 date-time (UTC when it names no zone)."""
    m = _ISO_PARTS.match(cell.strip('"'))
    if not m:
        return None
    try:
        base = datetime.datetime.fromisoformat(f"{m.group(1)}T{m.group(2)}")
    except ValueError:
        return None
    seconds = int(base.replace(tzinfo=datetime.timezone.utc).timestamp())
    frac = int((m.group(3) or "0")[:9].ljust(9, "0"))
    zone = m.group(4)
    if zone and zone != "Z":
        sign = 1 if zone[0] == "+" else -1
        hh, mm = int(zone[1:3]), int(zone[-2:])
        seconds -= sign * (hh * 3600 + mm * 60)
    return seconds * 1_000_000_000 + frac


_ARROW: list = []


def _arrow():
    """``(pyarrow, pyarrow.csv)``, imported on first use, or None where it is not installed
    (CSV is read without the formats extra too, line by line)."""
    if not _ARROW:
        try:
            import pyarrow
            import pyarrow.csv
            _ARROW.append((pyarrow, pyarrow.csv))
        except ImportError:
            _ARROW.append(None)
    return _ARROW[0]


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
