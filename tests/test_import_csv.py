"""CSV as people write it: quoted numbers (spreadsheets), a separator at the end of every line,
ragged rows refused with the file's line number, error positions as file line numbers; and
rates the recording's nanosecond clock cannot hold, refused in one line.

The files are written by Python's own :mod:`csv` module (its quoting rules) or line by line
where the test needs a particular line; the imported samples are compared with the numbers
written."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from test_import_bad import _refused

from vmeter.cli import main as cli_main
from vmeter.io import open_recording

FS = 1000.0
ROWS = 70000  # more than one reader block (65536 rows), so line numbers cross a block


def _rows(n=ROWS):
    t = np.arange(n) / FS
    return t, np.sin(2 * np.pi * 7 * t) * 0.01, np.cos(2 * np.pi * 11 * t) * 0.02


def _imported(src, out, *args):
    rc = cli_main(["import", str(src), "--record", str(out), *args])
    assert rc == 0
    acc = open_recording(out).stream("accel")
    return acc["t_ns"], acc["a0"][:, 0], acc["a0"][:, 1]


def _same(got, t, ax, ay):
    t_ns, gx, gy = got
    assert np.array_equal(gx, ax) and np.array_equal(gy, ay)  # repr() round trips exactly
    assert np.array_equal(t_ns, np.round(t * 1e9).astype(np.int64))


@pytest.mark.parametrize("quoting", [csv.QUOTE_ALL, csv.QUOTE_NONNUMERIC],
                         ids=["quote_all", "quote_nonnumeric"])
def test_quoted_numbers_import(quoting, tmp_path):
    """Every cell quoted (csv.QUOTE_ALL, a spreadsheet's export) or the header quoted and the
    numbers bare (QUOTE_NONNUMERIC) import to the numbers written."""
    t, ax, ay = _rows()
    src = tmp_path / "q.csv"
    with open(src, "w", newline="") as f:
        w = csv.writer(f, quoting=quoting)
        w.writerow(["time_s", "ax [m/s2]", "ay [m/s2]"])
        for row in zip(t, ax, ay):
            w.writerow([repr(float(v)) if quoting == csv.QUOTE_ALL else float(v) for v in row])
    if quoting == csv.QUOTE_ALL:
        assert open(src).read().splitlines()[1].startswith('"0.0","')
    _same(_imported(src, tmp_path / "q.mcap"), t, ax, ay)


def test_quoted_decimal_commas_with_semicolons(tmp_path):
    """A semicolon file of quoted decimal-comma numbers ("0,125";"1,5"), header-less, with --fs."""
    t, ax, ay = _rows(3000)
    src = tmp_path / "eu.csv"
    with open(src, "w", newline="") as f:
        w = csv.writer(f, delimiter=";", quoting=csv.QUOTE_ALL)
        for row in zip(ax, ay):
            w.writerow([repr(float(v)).replace(".", ",") for v in row])
    _same(_imported(src, tmp_path / "eu.mcap", "--fs", "1000", "--map", "ax=1", "--map", "ay=2"),
          t, ax, ay)


@pytest.mark.parametrize("sep", [",", ";", "\t"], ids=["comma", "semicolon", "tab"])
def test_trailing_separator_on_every_line(sep, tmp_path):
    """``a,b,c,`` on every line, the header included (as some loggers write it)."""
    t, ax, ay = _rows()
    src = tmp_path / "trail.csv"
    with open(src, "w") as f:
        f.write(sep.join(["time_s", "ax", "ay"]) + sep + "\n")
        for row in zip(t, ax, ay):
            f.write(sep.join(repr(float(v)) for v in row) + sep + "\n")
    _same(_imported(src, tmp_path / "t.mcap"), t, ax, ay)


def _written_with(tmp_path, bad_row: int, bad_line: str):
    """A file with two comment lines, a header, a blank line after data row 10 and ``bad_line``
    in place of data row ``bad_row``; returns the file and that line's number in the file."""
    t, ax, ay = _rows()
    src = tmp_path / "r.csv"
    lineno, at = 0, None
    with open(src, "w") as f:
        def put(s):
            nonlocal lineno
            f.write(s + "\n")
            lineno += 1
        put("# logger v2")
        put("# channel gain 1")
        put("time_s,ax,ay")
        for k, row in enumerate(zip(t, ax, ay)):
            if k == 10:
                put("")
            if k == bad_row:
                put(bad_line)
                at = lineno
            else:
                put(",".join(repr(float(v)) for v in row))
    return src, at


@pytest.mark.parametrize("bad_row", [5, 66000], ids=["first_block", "second_block"])
@pytest.mark.parametrize("bad_line,cells", [("0.5,0.1,0.2,0.3", 4), ("0.5,0.1", 2),
                                            ("0.5,0.1,0.2,,", 5)],
                         ids=["extra_cell", "missing_cell", "two_trailing"])
def test_ragged_row_refused_with_its_line(bad_row, bad_line, cells, tmp_path, capsys):
    src, lineno = _written_with(tmp_path, bad_row, bad_line)
    line = _refused(capsys, tmp_path, src)
    assert f"line {lineno}: {cells} cells, the header has 3" in line, line


@pytest.mark.parametrize("bad_row", [5, 66000], ids=["first_block", "second_block"])
def test_bad_number_named_by_line_and_column(bad_row, tmp_path, capsys):
    src, lineno = _written_with(tmp_path, bad_row, "0.5,0.1,1.2.3")
    line = _refused(capsys, tmp_path, src)
    assert f"line {lineno}, column 3 ('ay'): '1.2.3' is not a number" in line, line


def test_ragged_quoted_row_refused_with_its_line(tmp_path, capsys):
    src = tmp_path / "rq.csv"
    with open(src, "w", newline="") as f:
        w = csv.writer(f, quoting=csv.QUOTE_ALL)
        w.writerow(["time_s", "ax", "ay"])
        for k in range(100):
            w.writerow([repr(k / FS), "0.1", "0.2"] + (["9"] if k == 40 else []))
    line = _refused(capsys, tmp_path, src)
    assert "line 42: 4 cells, the header has 3" in line, line


def test_comma_inside_a_number_of_a_comma_file_is_named(tmp_path, capsys):
    """"0,125" in a comma-separated file: a decimal comma or a thousands separator -- refused,
    saying so, never guessed."""
    src = tmp_path / "dc.csv"
    with open(src, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "ax", "ay"])
        for k in range(100):
            w.writerow([repr(k / FS), "0,125", "0.2"])
    line = _refused(capsys, tmp_path, src)
    assert "line 2, column 2 ('ax'): '0,125' is not a number" in line and "comma" in line, line


def test_time_steps_finer_than_a_nanosecond(tmp_path, capsys):
    """Time steps of 1e-10 s: the recording's time stamps are whole nanoseconds."""
    src = tmp_path / "fast.csv"
    with open(src, "w") as f:
        f.write("time_s,ax,ay\n")
        for k in range(3000):
            f.write(f"{k * 1e-10!r},{math.sin(k / 10)!r},{math.cos(k / 10)!r}\n")
    line = _refused(capsys, tmp_path, src)
    assert str(src) in line and "1e+10 Hz" in line and "1 GHz" in line, line


@pytest.mark.parametrize("fs,match", [("1e10", "above 1 GHz"), ("1e-10", "below"),
                                      ("2e-10", "longer than")])
def test_rates_the_clock_cannot_hold(fs, match, tmp_path, capsys):
    """--fs beyond the nanosecond clock either way: one line, never the hidden temp file."""
    src = tmp_path / "nofs.csv"
    with open(src, "w") as f:
        f.write("ax,ay\n")
        for k in range(3000):
            f.write(f"{math.sin(k / 10)!r},{math.cos(k / 10)!r}\n")
    line = _refused(capsys, tmp_path, src, "--fs", fs)
    assert match in line and ".part" not in line, line
