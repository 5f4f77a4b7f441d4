"""A recorder killed with SIGKILL leaves a file readable up to at most ~1 s before the kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from vmeter.io import RecoveredRecordingWarning, open_recording

# Records synthetic blocks paced to the wall clock (data time = wall time since start).
CHILD = textwrap.dedent("""
    import sys, time
    from vmeter.instrument.block import synthetic_blocks
    from vmeter.io import Recorder

    blocks = synthetic_blocks(n_blocks=400, n=200)      # 20 ms blocks at 10 kHz, 8 s
    with Recorder(sys.argv[1], config={"paced": True}, design_toml="a = 1", seed=1) as rec:
        t_start = time.monotonic()
        print(f"{t_start!r}", flush=True)
        for b in blocks:
            t_end = (b.t0_ns + b.n_samples * b.dt_ns) / 1e9
            time.sleep(max(0.0, t_start + t_end - time.monotonic()))
            rec.write(b)
""")


@pytest.mark.slow
def test_sigkill_leaves_recent_data(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE,
                            text=True)
    try:
        t_start = float(proc.stdout.readline())  # CLOCK_MONOTONIC is system-wide on Linux
        time.sleep(3.0)
        elapsed = time.monotonic() - t_start
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    with pytest.warns(RecoveredRecordingWarning, match="recovered"):
        rec = open_recording(path)
    assert not rec.complete
    recovered_s = rec.duration_s()
    print(f"killed after {elapsed:.3f} s of data, recovered {recovered_s:.3f} s")
    assert recovered_s >= elapsed - 1.0, (recovered_s, elapsed)
    assert recovered_s <= elapsed + 0.1
    assert rec.config == {"paced": True} and rec.design_toml == "a = 1"
    blocks = list(rec.blocks())
    assert [b.seq for b in blocks] == list(range(len(blocks)))
