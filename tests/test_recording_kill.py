"""A recorder killed with SIGKILL leaves a file that reads back bit for bit up to about one
flush interval of data before the kill (checked against what the child reports it wrote, not
against the wall clock)."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from vmeter.instrument.block import synthetic_blocks
from vmeter.io import RecoveredRecordingWarning, open_recording

N_BLOCKS, N = 400, 200  # 20 ms blocks at 10 kHz, 8 s of data
KILL_AFTER = 150  # the kill once block 150 is written: 3 s of data
DEADLINE_S = 120.0
# Records synthetic blocks paced to the wall clock and prints each block's seq once written.
CHILD = textwrap.dedent(f"""
    import sys, time
    from vmeter.instrument.block import synthetic_blocks
    from vmeter.io import Recorder

    blocks = synthetic_blocks(n_blocks={N_BLOCKS}, n={N})
    with Recorder(sys.argv[1], config={{"paced": True}}, design_toml="a = 1", seed=1) as rec:
        t_start = time.monotonic()
        print("start", flush=True)
        for b in blocks:
            t_end = (b.t0_ns + b.n_samples * b.dt_ns) / 1e9
            time.sleep(max(0.0, t_start + t_end - time.monotonic()))
            rec.write(b)
            print(b.seq, flush=True)
""")


@pytest.mark.slow
def test_sigkill_leaves_recent_data(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE,
                            text=True)
    try:
        # The kill follows an event, the child's report of block KILL_AFTER written; a watchdog
        # kills a child that stalls, so the read below ends by the deadline either way.
        watchdog = threading.Timer(DEADLINE_S, proc.kill)
        watchdog.start()
        assert proc.stdout.readline().strip() == "start"
        written = []
        for line in proc.stdout:
            written.append(int(line))
            if written[-1] == KILL_AFTER:
                os.kill(proc.pid, signal.SIGKILL)
                break
        watchdog.cancel()
        assert written and written[-1] == KILL_AFTER, f"the child stopped at {written[-1:]}"
        proc.wait(timeout=30)
        written += [int(x) for x in proc.stdout.read().split()]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert written == list(range(len(written))) and 0 < len(written) < N_BLOCKS
    with pytest.warns(RecoveredRecordingWarning, match="recovered"):
        rec = open_recording(path)
    assert not rec.complete
    assert rec.config == {"paced": True} and rec.design_toml == "a = 1"
    got = list(rec.blocks())
    # whole blocks 0..k-1, bit for bit what was written
    want = synthetic_blocks(n_blocks=N_BLOCKS, n=N)
    for a, b in zip(got, want):
        for f in dataclasses.fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            assert (np.array_equal(x, y, equal_nan=True) if isinstance(x, np.ndarray)
                    else x == y), (a.seq, f.name)
    k, last = len(got), len(written)  # blocks recovered, blocks whose write() returned
    print(f"wrote {last} blocks before the kill, recovered {k}")
    assert k <= last + 1  # nothing that was not handed to the recorder
    # what was lost is at most the open chunk (flush_data_s = 0.5 s of data) and the one being
    # written: 1 s of data (50 blocks of 20 ms)
    assert (last - k) * N / 10_000 <= 1.0
    assert rec.duration_s() == pytest.approx(k * N / 10_000)
