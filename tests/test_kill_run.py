"""The real ``vmeter run --realtime --record P`` killed with SIGKILL mid-run: the file reads back
(truncated, with a warning), every block whole, and holds everything that a copy of the file,
taken once it held whole blocks, held, and more.  The test waits on events in the file (it
appears, it holds a block, it holds a block more), never on the wall clock; the one-second bound
on what a kill loses is tested on data counts in test_recording_kill.py."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from vmeter.errors import RecordingError
from vmeter.io import RecoveredRecordingWarning, open_recording
from vmeter.offline import analyze

#: The ``vmeter`` command installed beside the running interpreter.
VMETER = Path(sys.executable).with_name("vmeter")
#: Wait this long at most for the run to write what the test waits for.
DEADLINE_S = 120.0


def _blocks_on_disk(path: Path, copy: Path) -> int:
    """The whole blocks that a kill now would leave: those of a copy of the file, read back."""
    shutil.copy(path, copy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredRecordingWarning)
        try:
            return sum(1 for _ in open_recording(copy).blocks())
        except RecordingError:  # no complete header or chunk on disk yet
            return 0


def _wait_for(proc: subprocess.Popen, what: str, done) -> None:
    """Poll ``done()`` until it holds; fail when the run ends first or by the deadline."""
    deadline = time.monotonic() + DEADLINE_S
    while not done():
        assert proc.poll() is None, f"vmeter run ended before {what}: {proc.stderr.read()!r}"
        assert time.monotonic() < deadline, f"vmeter run: no {what} in {DEADLINE_S:g} s"
        time.sleep(0.05)


@pytest.mark.slow
def test_sigkill_of_vmeter_run_keeps_what_was_on_disk(tmp_path):
    path = tmp_path / "killed.mcap"
    snap = tmp_path / "snapshot.mcap"   # what a kill at that moment would have left
    probe = tmp_path / "probe.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([str(VMETER), "run", "--duration", "30", "--realtime",
                             "--record", str(path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=env)
    try:
        # Events, not the wall clock: the recording appears, holds whole blocks (the snapshot
        # is taken then), and later holds more whole blocks than the snapshot; then the kill.
        _wait_for(proc, "recording", path.exists)
        _wait_for(proc, "whole block on disk", lambda: _blocks_on_disk(path, snap) > 0)
        n_snap = _blocks_on_disk(snap, probe)
        _wait_for(proc, "block after the snapshot",
                  lambda: _blocks_on_disk(path, probe) > n_snap)
        assert proc.poll() is None, "vmeter run ended before it was killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    size = path.stat().st_size
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec = open_recording(path)
    assert not rec.complete
    notes = [str(w.message) for w in caught if issubclass(w.category, RecoveredRecordingWarning)]
    assert len(notes) == 1 and "recovered" in notes[0]
    got = rec.duration_s()
    # the recovered part is usable: every block complete, times contiguous
    blocks = list(rec.blocks())
    assert blocks and [b.seq for b in blocks] == list(range(len(blocks)))
    assert sum(b.n_samples for b in blocks) * blocks[0].dt_ns / 1e9 == pytest.approx(got)
    assert all(b.t0_ns == a.t0_ns + a.n_samples * a.dt_ns for a, b in zip(blocks, blocks[1:]))
    # nothing that was on disk at the snapshot was lost, and the run kept writing
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredRecordingWarning)
        early = list(open_recording(snap).blocks())
    print(f"recovered {got:.3f} s; the snapshot held {len(early)} blocks, "
          f"the killed file {len(blocks)}")
    assert len(blocks) > len(early)
    for a, b in zip(early, blocks):
        assert a.seq == b.seq and np.array_equal(a.s1_m, b.s1_m) and np.array_equal(a.a0, b.a0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = analyze(path)
    assert r["error"]["samples"] > 0 and not r["complete"]
    assert path.stat().st_size == size  # reading never changes the file
