"""The mcap package's reader on the recording fuzz of ``tests/test_fuzz_recordings.py``.

Usage: ``.venv/bin/python tools/fuzz_mcap_reader.py [--n N] [--json]``

Makes the fuzz test's recording (a real 3 s run, recorded by the command line), applies the same
seeded mutations (truncations, byte flips, cut or duplicated slices) and reads each mutated file
with each of mcap's readers -- :class:`mcap.reader.SeekingReader` (what
:func:`mcap.reader.make_reader` gives for a file: the summary section first) and
:class:`mcap.reader.NonSeekingReader` (the records in order) -- with ``validate_crcs=True`` and
the protobuf decoder factory of ``mcap-protobuf-support``: every decoded message, the metadata
and the attachments.  Counts per reader

* ``ok``: read to the end without an exception;
* ``mcap_error``: stopped by one of mcap's own exceptions (:class:`mcap.exceptions.McapError`,
  :class:`mcap.stream_reader.CRCValidationError`) or protobuf's ``DecodeError`` -- errors a
  caller can expect and turn into one line;
* ``other_error``: stopped by anything else (``struct.error``, ``KeyError``, ``IndexError``,
  ``UnicodeDecodeError``, lz4 errors, ``MemoryError``, ...), by type -- what a caller
  cannot tell from a bug without catching every exception;

and, for the files vmeter's reader (:func:`vmeter.io.open_recording`) accepts: how often mcap's
reader gives fewer messages than vmeter's (a truncated file: mcap's reader stops at the first
damaged record, vmeter's reads up to the last sound one, and so on).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.stream_reader import CRCValidationError
from mcap_protobuf.decoder import DecoderFactory

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_fuzz_recordings import N_MUTATIONS, SEED, mutate  # noqa: E402

from vmeter.cli import main as cli_main  # noqa: E402
from vmeter.errors import RecordingError  # noqa: E402


def mcap_read(data: bytes, kind: str = "seeking") -> tuple[str, int]:
    """(outcome, messages decoded before it) of one of mcap's readers on one file."""
    n = 0
    cls = SeekingReader if kind == "seeking" else NonSeekingReader

    def reader():  # a NonSeekingReader reads its stream once: one per pass
        return cls(io.BytesIO(data), validate_crcs=True, decoder_factories=[DecoderFactory()])

    try:
        for _ in reader().iter_decoded_messages(log_time_order=False):
            n += 1
        for _ in reader().iter_metadata():
            pass
        for _ in reader().iter_attachments():
            pass
    except (McapError, CRCValidationError, DecodeError) as exc:
        return f"mcap_error:{type(exc).__name__}", n
    except Exception as exc:  # noqa: BLE001 - what is counted
        return f"other_error:{type(exc).__module__}.{type(exc).__name__}", n
    return "ok", n


def vmeter_read(path: Path) -> int | None:
    """Messages vmeter's reader keeps from a file; None when it refuses the file."""
    from vmeter.io import open_recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            rec = open_recording(path)
        except RecordingError:
            return None
    return sum(t["messages"] for t in rec.topics().values())


READERS = ("seeking", "non_seeking")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=N_MUTATIONS)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        psd = tmp / "flat.csv"
        psd.write_text("frequency_hz,psd\n1,1e-6\n1000,1e-6\n")
        path = tmp / "run3.mcap"
        with contextlib.redirect_stdout(io.StringIO()):
            rc = cli_main(["run", "--duration", "3", "--psd", str(psd), "--seed", "5",
                           "--record", str(path), "--json"])
        assert rc == 0
        data = path.read_bytes()
        n_sound = {}
        for r in READERS:
            sound, n_sound[r] = mcap_read(data, r)
            assert sound == "ok", (r, sound)
        head = max(data.find(b"\x06", 8), 4096)
        rng = np.random.default_rng(SEED)
        outcomes = {r: Counter() for r in READERS}
        kinds: dict[str, dict[str, Counter]] = {r: {} for r in READERS}
        fewer = dict.fromkeys(READERS, 0)
        accepted = 0
        target = tmp / "mutated.mcap"
        for _ in range(a.n):
            mutated, kind = mutate(data, rng, head)
            target.write_bytes(mutated)
            n_vmeter = vmeter_read(target)
            accepted += n_vmeter is not None
            for r in READERS:
                outcome, n_mcap = mcap_read(mutated, r)
                outcomes[r][outcome.split(":")[0]] += 1
                kinds[r].setdefault(outcome, Counter())[kind] += 1
                if n_vmeter is not None:
                    fewer[r] += n_mcap < n_vmeter
    out = {"mutations": a.n, "vmeter_accepts": accepted}
    for r in READERS:
        out[r] = {"messages_in_sound_file": n_sound[r], **dict(outcomes[r]),
                  "fewer_messages_than_vmeter_where_vmeter_accepts": fewer[r],
                  "by_outcome": {k: dict(v) for k, v in sorted(kinds[r].items())}}
    print(json.dumps(out, indent=2) if a.json else out)
    return out


if __name__ == "__main__":
    main()
