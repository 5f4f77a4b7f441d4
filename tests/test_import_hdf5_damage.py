"""Damaged HDF5 files: one line naming the file and what is wrong, exit 2, nothing written, and
no hang -- h5py reads in a child process under a deadline, and Ctrl-C reaches the command.

Each file is written by h5py and then damaged at a place found by reading the bytes the way the
HDF5 file-format specification lays them out (a global heap collection "GCOL" and its objects;
an attribute's floating-point datatype), so the damage is the same whatever the offsets.  The
commands run as real processes (``python -m vmeter.cli``): a hang cannot hang the test."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

ROOT = Path(__file__).resolve().parents[1]
FS = 1000.0


def _write(path):
    """A group with an ``fs`` attribute and three datasets with a string ``unit`` attribute each
    (variable-length strings: kept in the file's global heap)."""
    t = np.arange(300) / FS
    with h5py.File(path, "w") as f:
        g = f.create_group("daq")
        g.attrs["fs"] = FS
        f.attrs["note"] = "x"
        for k, name in enumerate(("s1", "s2", "ay")):
            ds = g.create_dataset(name, data=np.sin(2 * np.pi * (7 + k) * t) * 0.01)
            ds.attrs["unit"] = "m"
    return path


def _heap_objects(b: bytes):
    """(offset of the size field, size) of each object of the first global heap collection
    (HDF5 spec III.E: "GCOL", version, 3 reserved, collection size; then per object: index 2,
    reference count 2, reserved 4, size 8, data padded to 8 bytes; index 0 is free space)."""
    j = b.find(b"GCOL")
    assert j >= 0, "h5py wrote no global heap"
    pos, out = j + 16, []
    while pos + 16 <= len(b):
        (index,) = struct.unpack_from("<H", b, pos)
        if index == 0:
            break
        (size,) = struct.unpack_from("<Q", b, pos + 8)
        out.append((pos + 8, size))
        pos += 16 + (size + 7) // 8 * 8
    return out


def heap_object_too_long(b: bytes) -> bytes:
    """The last string's heap object claims 115 bytes, running into the free space: the HDF5
    library loops reading it (issue: ``import --list`` hung and ignored Ctrl-C)."""
    objects = _heap_objects(b)
    assert len(objects) == 4 and all(size == 1 for _, size in objects[1:])  # the three "m"
    at = objects[-1][0]
    return b[:at] + bytes([115]) + b[at + 1:]


def heap_signature(b: bytes) -> bytes:
    """The global heap's signature damaged: ``OSError: Can't synchronously read data``."""
    j = b.find(b"GCOL")
    return b[:j] + b"GCOX" + b[j + 4:]


def fs_exponent_position(b: bytes) -> bytes:
    """The ``fs`` attribute's float datatype puts its exponent at bit 211 of 64 (spec IV.A.2.d:
    after the name ``fs`` padded to 8 bytes, class/version 1, bit field 3, size 4, bit offset 2,
    precision 2, then the exponent location): ``RuntimeError: ... determine if attribute
    exists``."""
    i = b.find(b"fs\x00")
    at = i + 8 + 1 + 3 + 4 + 2 + 2
    assert b[at] == 52 and b[at + 1] == 11  # IEEE double: exponent at bit 52, 11 bits
    return b[:at] + bytes([211]) + b[at + 1:]


DAMAGE = {"hang": heap_object_too_long, "oserror": heap_signature,
          "runtimeerror": fs_exponent_position}


def _vmeter(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "vmeter.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(d))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pids) -> set[int]:
    alive = set()
    for p in pids:
        try:
            with open(f"/proc/{p}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.add(p)
        except OSError:
            pass
    return alive


@pytest.fixture
def damaged(tmp_path):
    good = _write(tmp_path / "good.h5").read_bytes()
    (tmp_path / "good.h5").unlink()

    def make(kind):
        src = tmp_path / f"{kind}.h5"
        src.write_bytes(DAMAGE[kind](good))
        return src
    return make


@pytest.mark.parametrize("kind", list(DAMAGE))
@pytest.mark.parametrize("command", ["list", "import"])
def test_damaged_hdf5_one_line(kind, command, damaged, tmp_path):
    """``--list`` and an import of each damaged file: exit 2, exactly one stderr line, naming
    the file (and, for the file the library loops on, the deadline), nothing written."""
    src = damaged(kind)
    before = sorted(os.listdir(tmp_path))
    args = (["--list"] if command == "list" else
            ["--record", tmp_path / "out.mcap", "--map", "s1=/daq/s1", "--map", "s2=/daq/s2"])
    t0 = time.monotonic()
    r = _vmeter("import", src, *args, "--read-timeout", "3")
    took = time.monotonic() - t0
    lines = r.stderr.splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith(f"vmeter import: error: {src}: "), r.stderr
    if kind == "hang":
        assert "no answer within 3 s" in lines[0] and "--read-timeout" in lines[0], lines[0]
        assert took < 60  # the deadline, not the library, ended it
    else:
        assert "damaged HDF5 file" in lines[0], lines[0]
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to see the reader process")
@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted"),
                                           (signal.SIGTERM, 143, "terminated")],
                         ids=["sigint", "sigterm"])
def test_ctrl_c_reaches_a_hanging_hdf5_read(sig, code, word, damaged):
    """SIGINT (Ctrl-C) or SIGTERM while the HDF5 library loops on the damaged heap: the command
    ends at once (exit 130 or 143, one line), no traceback, and its reader processes are
    gone."""
    src = damaged("hang")
    p = subprocess.Popen([sys.executable, "-m", "vmeter.cli", "import", str(src), "--list",
                          "--read-timeout", "100"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        below: set[int] = set()
        while time.monotonic() < deadline and len(below) < 2:  # forkserver and its reader
            time.sleep(0.2)
            below = _descendants(p.pid)
        assert len(below) >= 2, "the reader process never started"
        time.sleep(3.0)  # well inside the library's loop
        assert p.poll() is None
        p.send_signal(sig)
        _, err = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == code, err
    assert err.splitlines() == [f"vmeter import: {word}"], err
    end = time.monotonic() + 10
    while _alive(below) and time.monotonic() < end:
        time.sleep(0.1)
    assert not _alive(below), "a reader process outlived the command"


def test_reader_process_ends_when_its_command_is_killed(damaged):
    """SIGKILL of the command (no cleanup runs): the reader still ends, by its own alarm
    (``read_timeout_s`` + 5 s), not looping for ever on the damaged heap."""
    if not os.path.isdir("/proc"):
        pytest.skip("needs /proc to see the reader process")
    src = damaged("hang")
    p = subprocess.Popen([sys.executable, "-m", "vmeter.cli", "import", str(src), "--list",
                          "--read-timeout", "2"], cwd=ROOT, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    below: set[int] = set()
    while time.monotonic() < deadline and len(below) < 2:
        time.sleep(0.1)
        below = _descendants(p.pid)
    p.kill()
    p.wait()
    assert len(below) >= 2, "the reader process never started"
    end = time.monotonic() + 30
    while _alive(below) and time.monotonic() < end:
        time.sleep(0.2)
    assert not _alive(below), "a reader process outlived its killed command"


def test_script_without_main_guard_reads_hdf5(tmp_path):
    """A script calling the library at its top level (no ``if __name__ == "__main__"``) imports
    an HDF5 file once: the reader process never re-runs the caller's script."""
    src = tmp_path / "ok.h5"
    t = np.arange(2000) / FS
    with h5py.File(src, "w") as f:
        ds = f.create_dataset("ay", data=np.sin(2 * np.pi * 7 * t))
        ds.attrs["fs"] = FS
    script = tmp_path / "convert.py"
    script.write_text(
        "import vmeter\n"
        f"res = vmeter.import_file({str(src)!r}, {str(tmp_path / 'ok.mcap')!r}, "
        "mapping={'ay': '/ay'})\n"
        "print('imported', res.samples)\n")
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["imported 2000"], r.stdout
    from vmeter.io import open_recording

    got = open_recording(tmp_path / "ok.mcap").stream("accel")["a0"][:, 1]
    assert np.array_equal(got, np.sin(2 * np.pi * 7 * t))


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_read_timeout_must_be_a_positive_number(value, tmp_path, capsys):
    from vmeter.cli import main as cli_main

    src = _write(tmp_path / "ok.h5")
    rc = cli_main(["import", str(src), "--list", "--read-timeout", value])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("vmeter import: error: --read-timeout ") and "positive" in err[0]


@pytest.mark.parametrize("attr,value", [("fs", 2.12077352e-308), ("fs", 5e9), ("dt", 1e20)])
def test_a_rate_attribute_no_clock_holds_is_one_line(tmp_path, attr, value):
    """A rate attribute that no recording's clock holds (the damaged ``fs`` above, as an HDF5
    library that does not see the damage reads it: a subnormal number) is refused by
    ``--list`` and by an import, in one line naming the attribute."""
    src = tmp_path / "rate.h5"
    with h5py.File(src, "w") as f:
        g = f.create_group("daq")
        g.attrs[attr] = value
        for name in ("s1", "s2"):
            g.create_dataset(name, data=np.zeros(300))
    for args in (["--list"], ["--record", tmp_path / "out.mcap"]):
        r = _vmeter("import", src, *args)
        lines = r.stderr.splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert f"attribute {attr!r} of /daq" in lines[0] and "not a sample rate" in lines[0]
    assert not (tmp_path / "out.mcap").exists()
