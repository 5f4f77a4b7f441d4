"""A seeded import fuzz per format: 1000 damaged copies of a real file each, imported in this
process through the command line (``vmeter import``), the HDF5 ones through their reader
processes.

Seed files are written by each format's own library (the writers of test_import_bad.py: the
csv text, soundfile, npTDMS, pyuff, h5py, mcap), small so a thousand imports stay quick.  The
damage is seeded: truncations, 1-20 random bytes changed, a slice cut out, a slice repeated,
and bytes changed inside the first 2 kB (headers and metadata, where a change matters most).
Counted, and all must be zero:

* uncaught exceptions (an exit code other than 0 and 2, or a traceback);
* hangs: an import that takes over 20 s (a Python-level loop is stopped there by an alarm);
* lines on stderr (file descriptor 2: C libraries included) not written by vmeter, and more
  than one error line.

A failed import must leave nothing behind.  The counts are printed (``pytest -s``)."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from test_import_bad import WRITERS

from vmeter.cli import main as cli_main

MUTATIONS = 1000
HANG_S = 20.0
SMALL = {"csv": 400, "wav": 400, "tdms": 400, "uff": 400, "hdf5": 400, "mcap": 200}


class _Hang(Exception):
    pass


def _mutate(good: bytes, rng) -> bytes:
    b = bytearray(good)
    kind = int(rng.integers(0, 5))
    if kind == 0:  # truncated
        return bytes(b[: int(rng.integers(1, len(b)))])
    if kind == 1:  # bytes anywhere
        for j in rng.integers(0, len(b), int(rng.integers(1, 21))):
            b[j] = int(rng.integers(0, 256))
    elif kind == 2:  # a slice cut out
        a = int(rng.integers(0, len(b)))
        del b[a:a + int(rng.integers(1, 200))]
    elif kind == 3:  # a slice repeated
        a = int(rng.integers(0, len(b)))
        b[a:a] = b[a:a + int(rng.integers(1, 200))]
    else:  # bytes in the headers and metadata
        for j in rng.integers(0, min(len(b), 2048), int(rng.integers(1, 4))):
            b[j] = int(rng.integers(0, 256))
    return bytes(b)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("fmt", list(WRITERS))
def test_import_fuzz(fmt, tmp_path, capfd, monkeypatch):
    import test_import_bad

    write, ext, mapping = WRITERS[fmt]
    monkeypatch.setattr(test_import_bad, "N", SMALL[fmt])  # a small seed file
    good = write(tmp_path / f"good{ext}").read_bytes()
    (tmp_path / f"good{ext}").unlink()
    src, out = tmp_path / f"m{ext}", tmp_path / "o.mcap"
    rng = np.random.default_rng(20261225)
    counts = {"ok": 0, "refused": 0, "uncaught": 0, "hangs": 0, "foreign_stderr": 0,
              "left_behind": 0}
    examples: list[str] = []

    def alarm(*_):
        raise _Hang

    old = signal.signal(signal.SIGALRM, alarm)
    try:
        for i in range(MUTATIONS):
            src.write_bytes(_mutate(good, rng))
            t0 = time.monotonic()
            signal.setitimer(signal.ITIMER_REAL, HANG_S)
            try:
                rc = cli_main(["import", str(src), "--record", str(out), "--map", mapping,
                               "--read-timeout", "1"])
            except _Hang:
                rc = "hang"
            except BaseException as exc:  # noqa: BLE001 - counted
                rc = f"{type(exc).__name__}: {exc}"
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            took = time.monotonic() - t0
            err = capfd.readouterr().err
            lines = err.splitlines()
            foreign = [ln for ln in lines if not ln.startswith("vmeter import: ")]
            errors = [ln for ln in lines if ln.startswith("vmeter import: error: ")]
            if rc == "hang" or took > HANG_S:
                counts["hangs"] += 1
                examples.append(f"#{i} hang ({took:.1f} s)")
            elif rc == 0:
                counts["ok"] += 1
            elif rc == 2 and len(errors) == 1:
                counts["refused"] += 1
            else:
                counts["uncaught"] += 1
                examples.append(f"#{i} rc={rc!r}: {err[-300:]!r}")
            if foreign or "Traceback" in err or len(errors) > 1:
                counts["foreign_stderr"] += 1
                examples.append(f"#{i} stderr: {(foreign or errors)[:2]!r}")
            if rc == 0:
                out.unlink()
            if sorted(os.listdir(tmp_path)) != [src.name]:
                counts["left_behind"] += 1
                examples.append(f"#{i} left: {sorted(os.listdir(tmp_path))}")
                for p in tmp_path.iterdir():
                    if p != src:
                        p.unlink()
    finally:
        signal.signal(signal.SIGALRM, old)
    print(f"\nimport fuzz {fmt}: {MUTATIONS} mutations: {counts}")
    assert counts["refused"] > 0  # the damage is seen
    bad = {k: counts[k] for k in ("uncaught", "hangs", "foreign_stderr", "left_behind")}
    assert not any(bad.values()), f"{fmt}: {bad}; e.g. " + "; ".join(examples[:8])
