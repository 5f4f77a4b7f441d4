"""vmeter import writes nothing to stderr but its own lines (``vmeter import: ...``): a format
library's own prints and warnings become vmeter's warning lines or one error line.  Run as real
processes, so every byte written to file descriptor 2 is seen."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _vmeter(*args):
    return subprocess.run([sys.executable, "-m", "vmeter.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def _ros2_mcap(path, msgdef: bytes):
    """An MCAP file (written by the mcap library) with one ROS 2 topic whose message definition
    is ``msgdef``, and 10 CDR messages of one float64."""
    pytest.importorskip("mcap_ros2")
    import struct

    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema("my_pkg/msg/Sample", "ros2msg", msgdef)
        cid = w.register_channel("/sample", "cdr", sid)
        for k in range(10):
            t = 10**9 + k * 10**6
            w.add_message(cid, t, b"\x00\x01\x00\x00" + struct.pack("<d", 0.1 * k), t)
        w.finish()
    return path


def test_good_ros2_file_imports(tmp_path):
    """The same file with a sound definition imports (so the refusal below is the damage)."""
    src = _ros2_mcap(tmp_path / "ok.mcap", b"float64 value\n")
    r = _vmeter("import", src, "--record", tmp_path / "o.mcap", "--map", "ay=/sample:value")
    assert r.returncode == 0, r.stderr
    assert all(ln.startswith("vmeter import: ") for ln in r.stderr.splitlines()), r.stderr


@pytest.mark.parametrize("command", ["list", "import"])
def test_damaged_ros2_definition_prints_nothing_of_its_own(command, tmp_path):
    """A field without a name (``float64``): mcap_ros2's parser prints 'Error with: ...' to
    stderr before it raises; vmeter says it in its own line instead."""
    src = _ros2_mcap(tmp_path / "bad.mcap", b"float64\n")
    args = ["--list"] if command == "list" else ["--record", tmp_path / "o.mcap", "--map",
                                                 "ay=/sample:value"]
    r = _vmeter("import", src, *args)
    lines = r.stderr.splitlines()
    assert all(ln.startswith("vmeter import: ") for ln in lines), r.stderr
    if command == "import":
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert "damaged ROS 2 message definition" in lines[0] and "/sample" in lines[0], lines
        assert not (tmp_path / "o.mcap").exists()
    else:
        assert r.returncode == 0 and not lines, r.stderr
        assert "damaged ROS 2 message definition" in r.stdout, r.stdout


def _uff_with(path, field: str, value: str):
    """test_import_bad's UFF 58b file (pyuff) with the abscissa ``field`` of every record's
    header (record 7, fixed columns I10 I10 I10 E13.5 E13.5 E13.5: type, points, spacing,
    start, increment, z) set to ``value``."""
    from test_import_bad import uff_file

    lines = uff_file(path).read_bytes().split(b"\n")
    cols = {"start": slice(30, 43), "increment": slice(43, 56)}[field]
    heads = [i for i, ln in enumerate(lines) if ln.strip().startswith(b"58")]
    assert len(heads) == 2
    for i in heads:
        rec7 = bytearray(lines[i + 7])
        float(rec7[cols])  # a number there: the field is where the format puts it
        rec7[cols] = value.rjust(13).encode()
        lines[i + 7] = bytes(rec7)
    path.write_bytes(b"\n".join(lines))
    return path


@pytest.mark.parametrize("field,value", [("increment", "inf"), ("start", "inf"),
                                         ("start", "nan")])
def test_uff_abscissa_not_finite(field, value, tmp_path):
    """A UFF record whose abscissa start or increment is not finite: one line naming it (was
    numpy's RuntimeWarning with pyuff's source line, or a ValueError traceback)."""
    src = _uff_with(tmp_path / "x.uff", field, value)
    r = _vmeter("import", src, "--record", tmp_path / "o.mcap", "--map", "ay=ay")
    lines = r.stderr.splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0] == (f"vmeter import: error: {src}: record 1: damaged 58 header (abscissa "
                        f"{field} {value})"), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.uff"]
