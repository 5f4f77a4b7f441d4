"""The real ``vmeter run --realtime --record P`` killed with SIGKILL mid-run: the file reads back
(truncated, with a warning), every block whole, and holds everything a copy of the file taken
2 s before the kill held, and more (asserted on the data, not against the wall clock; the
one-second bound on what a kill loses is tested on data counts in test_recording_kill.py)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from vmeter.io import RecoveredRecordingWarning, open_recording
from vmeter.offline import analyze

VMETER = Path(__file__).resolve().parents[1] / ".venv" / "bin" / "vmeter"


@pytest.mark.slow
def test_sigkill_of_vmeter_run_loses_at_most_one_second(tmp_path):
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([str(VMETER), "run", "--duration", "30", "--realtime",
                             "--record", str(path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=env)
    try:
        # "Run start": the recorder creates the file after the meter is built and right before
        # the first chunk is simulated, so the moment the file appears is at (or, by the
        # polling step, just after) the start of simulated time; data time then follows the
        # wall clock (--realtime).  Poll finely so the reference is at most ~2 ms late.
        deadline = time.monotonic() + 120
        while not path.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "vmeter run never created its recording"
            time.sleep(0.002)
        time.sleep(2.0)
        snap = tmp_path / "snapshot.mcap"
        shutil.copy(path, snap)  # what a kill now would leave
        time.sleep(2.0)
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
    # nothing that was on disk 2 s before the kill was lost, and the run kept writing
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredRecordingWarning)
        early = list(open_recording(snap).blocks())
    print(f"recovered {got:.3f} s; the copy 2 s before the kill held {len(early)} blocks, "
          f"the killed file {len(blocks)}")
    assert len(blocks) > len(early)
    for a, b in zip(early, blocks):
        assert a.seq == b.seq and np.array_equal(a.s1_m, b.s1_m) and np.array_equal(a.a0, b.a0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = analyze(path)
    assert r["error"]["samples"] > 0 and not r["complete"]
    assert path.stat().st_size == size  # reading never changes the file
