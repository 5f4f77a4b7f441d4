"""``vmeter view``: recordings (.mcap, .rrd) to .rrd through the CLI; bad input → one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_view_rrd import read_rrd, scal

from vmeter.cli import main
from vmeter.instrument.block import synthetic_blocks
from vmeter.model.design import default_design
from vmeter.view import layout as L


@pytest.fixture(scope="module")
def blocks():
    return synthetic_blocks(n_blocks=3, n=1000, fs_hz=10_000.0, decim=100, n_modes=12)


@pytest.fixture(scope="module")
def mcap(tmp_path_factory, blocks):
    from vmeter.io import Recorder

    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    with Recorder(path, config={"test": True}, design_toml=default_design().to_toml(),
                  seed=0) as rec:
        for b in blocks:
            rec.write(b)
    return path


def test_view_mcap_to_rrd_every_sample(mcap, blocks, tmp_path, capsys):
    out = tmp_path / "view.rrd"
    assert main(["view", str(mcap), "--save", str(out)]) == 0
    data, static = read_rrd(out)
    t, v = scal(data, L.RAW_S1)
    np.testing.assert_array_equal(t, np.concatenate([b.t_ns() for b in blocks]))
    np.testing.assert_array_equal(v[:, 0], np.concatenate([b.s1_m for b in blocks]) * L.UM_PER_M)
    t, v = scal(data, L.DPHI)
    np.testing.assert_array_equal(v[:, 0], np.concatenate([b.dphi_rad for b in blocks]) * 1e3)
    # the tube comes from the recording's design file, rebuilt by the model
    from vmeter.model import build_model

    g = build_model(default_design()).geometry()
    rest = np.array(static["/" + L.tube_path("total", "rest")]["LineStrips3D:strips"][0][0])
    np.testing.assert_allclose(rest, g.node_xyz_m, rtol=1e-6, atol=1e-9)
    assert ("/" + L.tube_path("total", "line"), "LineStrips3D:strips") in data

    # .rrd in, .rrd out: the same rows
    again = tmp_path / "again.rrd"
    assert main(["view", str(out), "--save", str(again)]) == 0
    t2, v2 = scal(read_rrd(again)[0], L.RAW_S1)
    t1, v1 = scal(data, L.RAW_S1)
    np.testing.assert_array_equal(t2, t1)
    np.testing.assert_array_equal(v2, v1)


def _one_error_line(capsys, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("vmeter view: error:")
    for n in needles:
        assert n in err[0]
    assert "Traceback" not in err[0]


def test_bad_inputs_exit_2_one_line(tmp_path, mcap, capsys):
    assert main(["view", str(tmp_path / "missing.rrd"), "--save", str(tmp_path / "o.rrd")]) == 2
    _one_error_line(capsys, "missing.rrd", "no such file")

    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"this is not an rrd file at all" * 10)
    out = tmp_path / "o.rrd"
    assert main(["view", str(garbage), "--save", str(out)]) == 2
    _one_error_line(capsys, "garbage.rrd")
    assert not out.exists() and not list(tmp_path.glob(".o.rrd*"))  # (temp, lock)

    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    assert main(["view", str(txt), "--save", str(out)]) == 2
    _one_error_line(capsys, ".mcap or .rrd")

    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"\x00" * 100)
    assert main(["view", str(fake), "--save", str(out)]) == 2
    _one_error_line(capsys, "fake.mcap")

    keep = tmp_path / "keep.rrd"
    keep.write_bytes(b"precious")
    assert main(["view", str(mcap), "--save", str(keep)]) == 2
    _one_error_line(capsys, "exists")
    assert keep.read_bytes() == b"precious"

    assert main(["view", str(mcap), "--save", str(tmp_path / "x.png")]) == 2
    _one_error_line(capsys, ".rrd")



def test_bad_file_is_refused_before_a_live_viewer_starts(tmp_path, capsys):
    """A file that cannot be shown is refused before the gRPC server and web viewer start:
    the one line is the error, with no live-view address printed for nothing."""
    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"garbage, not an MCAP file")
    for path in (fake, tmp_path / "missing.rrd", tmp_path):
        assert main(["view", str(path), "--live", "--serve-s", "0"]) == 2
        _one_error_line(capsys, str(path))



@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs Linux's /proc")
def test_unwritable_save_is_one_line(mcap, capsys):
    """A --save file that cannot be created is refused before any Rerun stream exists (one
    that fails to save also printed Rerun's own warning as it was dropped)."""
    assert main(["view", str(mcap), "--save", "/proc/vmeter-cannot-write.rrd"]) == 2
    _one_error_line(capsys, "cannot write")



def test_unusable_bind_or_connect_is_one_line(mcap, capsys):
    """--bind that cannot be listened on was a socket.gaierror traceback; --connect where no
    viewer listens ended as if shown, under Rerun's own error lines; --connect to a port where
    another service listens hung in rerun's connect_grpc."""
    import socket

    with socket.socket() as s:  # a port nothing listens on once it is closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["view", str(mcap), "--live", "--bind", "999.1.1.1", "--serve-s", "0"]) == 2
    _one_error_line(capsys, "--bind 999.1.1.1")
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    assert main(["view", str(mcap), "--connect", url]) == 2
    _one_error_line(capsys, "no viewer listens")
    with socket.socket() as other:  # a service that is not a viewer: connect_grpc hung
        other.bind(("127.0.0.1", 0))
        other.listen()
        url = f"rerun+http://127.0.0.1:{other.getsockname()[1]}/proxy"
        assert main(["view", str(mcap), "--connect", url]) == 2
    _one_error_line(capsys, "not a Rerun viewer")


def _shipped_recordings():
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(["git", "ls-files", "recordings/*.mcap"], cwd=root, text=True,
                         capture_output=True).stdout.split()
    return [root / f for f in out if (root / f).is_file()]


#: What each panel of the blueprint shows (entity path prefixes, one at least per panel).
PANELS = {
    "raw": [L.RAW_S1, L.RAW_S2], "demod": [L.Y_ACT, L.Y_COR], "drive frequency": [L.DRIVE_FREQ],
    "drive gain": [L.DRIVE_GAIN], "lock": [L.DRIVE_LOCK], "dphi": [L.DPHI],
    "flow": [L.FLOW_READING, L.FLOW_TRUE], "casing": [L.CASING],
    "tube": [L.tube_path("total", "line"), L.tube_path("coriolis", "line")],
}
SPECTRA = {"transmissibility": L.TRANSMISSIBILITY, "psd": L.PSD, "cumulative RMS": L.CUM_RMS}


@pytest.mark.slow
@pytest.mark.parametrize("rec", _shipped_recordings(), ids=lambda p: p.name)
def test_view_shipped_recording_fills_every_panel(rec, tmp_path):
    """``vmeter view`` on each shipped recording: every panel gets data, the spectra included
    (the model from the recorded design, the Welch PSD of the recorded casing acceleration)."""
    out = tmp_path / "view.rrd"
    assert main(["view", str(rec), "--save", str(out)]) == 0
    data, static = read_rrd(out)
    have = {path for path, _ in data}
    for panel, paths in PANELS.items():
        for p in paths:
            assert "/" + p in have, (rec.name, panel, p)
    for panel, origin in SPECTRA.items():
        curves = [p for p in static if p.startswith(f"/{origin}/")
                  and not p.endswith(("/grid", "/labels"))]
        assert curves, (rec.name, panel)
        for c in curves:
            assert len(static[c]["LineStrips2D:strips"][0][0]) > 50, (rec.name, c)
    # the raw samples are the recording's, at the recording's rate
    from vmeter.io import open_recording

    blocks = list(open_recording(rec).blocks())
    t, v = scal(data, L.RAW_S1)
    np.testing.assert_array_equal(t, np.concatenate([b.t_ns() for b in blocks]))
    np.testing.assert_array_equal(v[:, 0], np.concatenate([b.s1_m for b in blocks]) * L.UM_PER_M)


def test_save_onto_a_disk_with_no_reserve_stops_short_of_full(small_disk, capsys, monkeypatch):
    """--save of a shipped Table 1 recording (a 10 MB .rrd) onto a disk with 6 MiB left and
    no reserve kept (as when another program filled the disk meanwhile): vmeter never lets
    Rerun's file writer meet the full disk (whose flush could then wait for ever, as it did
    in CI): the .rrd stops with one line, exit code 2, 2 MiB before the disk is full (here
    before the replay's data, which needs ~10 MB), and Rerun's own reader reads the file, whose
    raw samples (if any) end where the line says."""
    import re
    import shutil

    from vmeter.view import sink

    monkeypatch.setattr(sink, "RRD_RESERVE_BYTES", 0)

    rec = Path(__file__).resolve().parents[1] / "recordings" / "table1-exp4.mcap"
    with open(small_disk / "filler", "wb") as f:
        f.write(b"\0" * (shutil.disk_usage(small_disk).free - (6 << 20)))
    out = small_disk / "x.rrd"
    assert main(["view", str(rec), "--save", str(out)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if "vmeter view: error" in ln]
    assert len(err) == 1 and str(out) in err[0] and "the file is complete up to there" in err[0]
    assert "2.0 MiB vmeter keeps free" in err[0], err
    assert shutil.disk_usage(small_disk).free >= sink.RRD_FLOOR_BYTES
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler", "x.rrd"]
    kept_s = float(re.search(r"stopped after ([0-9.]+) s of data", err[0]).group(1))
    data, static = read_rrd(out)
    assert static  # the model went in
    raw = data.get(("/" + L.RAW_S1, "Scalars:scalars"))
    assert raw is None or raw[0][-1] / 1e9 <= kept_s + 0.01


def test_demo_on_a_nearly_full_disk_is_one_line_not_a_hang(small_disk):
    """``vmeter demo --out`` where the disk has ~1 MiB left: Rerun's ``save`` never returned
    when its first write failed (the demo hung for ever); now the .rrd is refused before
    Rerun's sink starts, in one line with exit code 2, and the recording made for the run
    that never started is removed."""
    import shutil
    import subprocess
    import sys

    with open(small_disk / "filler", "wb") as f:
        f.write(b"\0" * (shutil.disk_usage(small_disk).free - (1 << 20)))
    exe = Path(sys.executable).with_name("vmeter")
    p = subprocess.run([str(exe), "demo", "--out", str(small_disk / "demo")],
                       capture_output=True, text=True, timeout=180)
    err = p.stderr.strip()
    assert p.returncode == 2 and "Traceback" not in err and err.count("\n") == 0, err
    assert "demo.rrd: its disk has only" in err
    assert list((small_disk / "demo").iterdir()) == []


def test_rrd_that_reaches_its_disk_reserve_is_finished_and_the_run_stops(small_disk):
    """``vmeter run --duration 300 --save`` onto the 24 MiB disk (a .rrd grows ~1 MB per second
    of data): once the disk is down to the reserve (half of it), the .rrd is finished and the
    run stops with one line, exit code 2, that names the data time kept; Rerun's own reader
    reads the file, whose raw s1 samples end where the line says, and no .part is left."""
    import re
    import shutil
    import subprocess
    import sys

    exe = Path(sys.executable).with_name("vmeter")
    out = small_disk / "run.rrd"
    p = subprocess.run([str(exe), "run", "--duration", "300", "--no-record", "--save", str(out)],
                       capture_output=True, text=True, timeout=300)
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and not any("Traceback" in ln for ln in err), p.stderr
    assert len(err) == 1 and "the file is complete up to there" in err[0], err
    kept_s = float(re.search(r"stopped after ([0-9.]+) s of data", err[0]).group(1))
    assert 0 < kept_s < 300
    assert shutil.disk_usage(small_disk).free > 8 << 20
    assert sorted(q.name for q in small_disk.iterdir()) == ["run.rrd"]
    data, _ = read_rrd(out)
    t, _s1 = scal(data, L.RAW_S1)
    assert t.size and abs(t[-1] / 1e9 - kept_s) < 0.01


def test_truncated_rrd_is_shown_up_to_its_last_message_with_one_warning(mcap, tmp_path):
    """A .rrd cut in half (its writer killed): viewed up to its last complete message, with
    one vmeter warning line and nothing on stderr in Rerun's own words (a real process, so
    the native code's stderr is seen too)."""
    import os
    import subprocess
    import sys

    full = tmp_path / "full.rrd"
    assert main(["view", str(mcap), "--save", str(full)]) == 0
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    out = tmp_path / "out.rrd"
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
    p = subprocess.run([sys.executable, "-m", "vmeter.cli", "view", str(cut), "--save", str(out)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    err = p.stderr.strip().splitlines()
    assert all(ln.startswith("vmeter view:") for ln in err), err
    warned = [ln for ln in err if "warning" in ln]
    assert len(warned) == 1 and "no footer" in warned[0] and str(cut) in warned[0], err
    t_cut, v_cut = scal(read_rrd(out)[0], L.RAW_S1)
    t_full, v_full = scal(read_rrd(full)[0], L.RAW_S1)
    assert 0 < t_cut.size <= t_full.size
    np.testing.assert_array_equal(t_cut, t_full[: t_cut.size])
    np.testing.assert_array_equal(v_cut, v_full[: t_cut.size])


class _StalledStream:
    """What Rerun's RecordingStream does when its file writer has died on a full disk and the
    race leaves ``flush`` waiting: every flush runs out its timeout and raises."""

    def __init__(self):
        self.calls = 0

    def flush(self, *, timeout_sec):
        import time

        self.calls += 1
        time.sleep(timeout_sec)
        raise RuntimeError("flush timed out")


def test_a_file_flush_that_stalls_ends_once_the_file_stops_growing(tmp_path, monkeypatch):
    """A file target's flush is asked in slices and given up when its ``.part`` file has not
    grown for FILE_STALL_S, instead of waiting for ever; a flush that fails at once raises its
    own error at once."""
    import time
    import types

    from vmeter.view import sink

    monkeypatch.setattr(sink, "FLUSH_SLICE_S", 0.05)
    monkeypatch.setattr(sink, "FILE_STALL_S", 0.4)
    part = tmp_path / ".x.rrd.part"
    part.write_bytes(b"x" * 10)
    owner = types.SimpleNamespace(_final_paths={"x": (part, tmp_path / "x.rrd")})
    owner._part_bytes = types.MethodType(sink.ViewSink._part_bytes, owner)
    stalled = types.SimpleNamespace(rec=_StalledStream())
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="did not grow for 0.4 s"):
        sink.ViewSink._flush_file(owner, stalled)
    assert time.monotonic() - t0 >= 0.4 and stalled.rec.calls >= 8

    class _Failing:
        calls = 0

        def flush(self, *, timeout_sec):
            self.calls += 1
            raise RuntimeError("File-writer thread shut down prematurely")

    failing = _Failing()
    with pytest.raises(RuntimeError, match="shut down prematurely"):
        sink.ViewSink._flush_file(owner, types.SimpleNamespace(rec=failing))
    assert failing.calls == 1  # not asked again
