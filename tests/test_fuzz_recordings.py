"""Fuzzing: 10^4 seeded mutations of a real 3 s recording through ``vmeter info``, ``analyze``
and ``replay``, in-process through the command line's entry point.

Each mutation is a truncation, byte flips, a slice cut out, or a slice duplicated, placed
anywhere in the file or (more often than by chance) in its first bytes (metadata, attachment,
schemas) or its last (summary, footer).  Every command must end with exit code 0 or 2 (one
line on stderr); any exception, and any RuntimeWarning (turned into an error), is a failure.

Every mutation goes through ``info``.  Those ``info`` accepts go through ``analyze``, once per
distinct content: two mutated files whose readable content (the sound chunks' bytes, which
messages are kept, metadata, design, completeness and notes) is identical give ``analyze`` the
same input, so it runs once for them.  A seeded subset of the distinct accepted files goes
through ``replay --no-record``.  The model a design builds is cached while the design is
unchanged (the same frozen design object value), the cost the fuzz would otherwise spend.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import tempfile
import time
import traceback
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from vmeter.cli import main as cli_main

N_MUTATIONS = int(os.environ.get("VMETER_FUZZ_N", "10000"))  # fewer: a quick local check
N_REPLAY = 40
SEED = 20240610


def mutate(data: bytes, rng: np.random.Generator, head: int) -> tuple[bytes, str]:
    """One seeded mutation: ("trunc" | "flip" | "cut" | "dup")."""
    n = len(data)

    def pos() -> int:
        r = rng.random()
        if r < 0.5:
            return int(rng.integers(0, n))
        if r < 0.8:
            return int(rng.integers(0, min(n, head)))
        return int(rng.integers(max(0, n - 4096), n))

    kind = ("trunc", "flip", "cut", "dup")[int(rng.integers(0, 4))]
    if kind == "trunc":
        return data[:pos()], kind
    b = bytearray(data)
    if kind == "flip":
        for _ in range(int(rng.integers(1, 5))):
            b[pos()] ^= int(rng.integers(1, 256))
        return bytes(b), kind
    p = pos()
    length = int(min(n - p, rng.geometric(1 / 200)))
    if kind == "cut":
        return bytes(b[:p] + b[p + length:]), kind
    return bytes(b[:p + length] + b[p:]), kind


def _cli(args: list[str]) -> tuple[int, str]:
    """Run the command line in-process: (exit code, stderr).  Exceptions propagate."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            rc = cli_main(args)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 1
    return rc, err.getvalue()


def _content_key(rec) -> str:
    """A digest of everything the reader gives from a file (see the module notes)."""
    path = rec.path
    h = hashlib.sha256()
    s = rec._s  # the reader's index: what is kept, where
    with open(path, "rb") as f:
        for body, length, _ in s.segments:
            f.seek(body)
            h.update(f.read(length))
    for name, ix in sorted(s.streams.items()):
        h.update(repr((name, ix.seg, ix.pos, ix.events)).encode())
    note = (rec.recovered_note or "").replace(str(path), "")
    h.update(json.dumps([rec.config, rec.design_toml, rec.seed, rec.version, rec.command,
                         rec.complete, note], sort_keys=True, default=str).encode())
    return h.hexdigest()


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A real 3 s run with a flat floor PSD, recorded by the command line."""
    folder = tmp_path_factory.mktemp("fuzz")
    psd = folder / "flat.csv"
    psd.write_text("frequency_hz,psd\n1,1e-6\n1000,1e-6\n")
    path = folder / "run3.mcap"
    rc, err = _cli(["run", "--duration", "3", "--psd", str(psd), "--seed", "5", "--record",
                    str(path), "--json"])
    assert rc == 0, err
    return path


@pytest.fixture()
def cached_models(monkeypatch):
    """Cache build_model per (hashable) design value while the fuzz runs."""
    from vmeter.model import modal

    real = modal.build_model

    @functools.lru_cache(maxsize=64)
    def cached(design):
        return real(design)

    def build_model(design, *args, **kw):
        if args or kw:
            return real(design, *args, **kw)
        try:
            hash(design)
        except TypeError:
            return real(design)
        return cached(design)

    monkeypatch.setattr(modal, "build_model", build_model)


@pytest.fixture()
def cached_parser(monkeypatch):
    """Build the argument parser once (argparse set-up is half the cost of a small command)."""
    import vmeter.cli

    monkeypatch.setattr(vmeter.cli, "build_parser", functools.lru_cache(vmeter.cli.build_parser))


@pytest.fixture()
def scratch(tmp_path):
    """A folder for the mutated file: in memory (/dev/shm) when there is one, else tmp_path.
    (Rewriting a 1 MB file 10^4 times costs ~6 ms each on this disk, 0.6 ms in memory.)"""
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        with tempfile.TemporaryDirectory(dir=shm, prefix="vmeter-fuzz-") as d:
            yield Path(d)
    else:
        yield tmp_path


@pytest.fixture()
def opened(monkeypatch):
    """The Recordings opened (spied on, unchanged), so that the content key needs no re-read."""
    from vmeter.io import reader

    seen = []
    real = reader.Recording.__init__

    def init(self, *args, **kw):
        real(self, *args, **kw)
        seen.append(self)

    monkeypatch.setattr(reader.Recording, "__init__", init)
    return seen


@pytest.mark.slow
def test_fuzz_info_analyze_replay(recording, scratch, cached_models, cached_parser, opened):
    tmp_path = scratch
    data = recording.read_bytes()
    # the head: everything before the first chunk (metadata, attachment, schemas, channels)
    head = data.find(b"\x06", 8)
    head = max(head, 4096)
    rng = np.random.default_rng(SEED)
    target = tmp_path / "mutated.mcap"
    failures: list[str] = []
    codes: Counter = Counter()
    kinds: Counter = Counter()
    analyzed: dict[str, int] = {}
    accepted: list[tuple[str, bytes]] = []
    t_start = time.perf_counter()

    def check(cmd, i, kind, args):
        try:
            rc, err = _cli(args)
        except Exception as exc:  # noqa: BLE001 - every escape is a failure, reported below
            failures.append(f"mutation {i} ({kind}) {cmd}: {type(exc).__name__}: {exc}\n"
                            + traceback.format_exc(limit=-4))
            return None
        codes[(cmd, rc)] += 1
        if rc not in (0, 2):
            failures.append(f"mutation {i} ({kind}) {cmd}: exit code {rc}: {err.strip()}")
        elif rc == 2 and (sum(ln.startswith(f"vmeter {cmd}: error:") for ln in
                              err.splitlines()) != 1 or "Traceback" in err):
            failures.append(f"mutation {i} ({kind}) {cmd}: not one error line: {err!r}")
        return rc

    for i in range(N_MUTATIONS):
        mutated, kind = mutate(data, rng, head)
        kinds[kind] += 1
        target.write_bytes(mutated)
        opened.clear()
        if check("info", i, kind, ["info", str(target), "--json"]) != 0:
            continue
        assert len(opened) == 1
        key = _content_key(opened[0])
        if key in analyzed:
            analyzed[key] += 1
            continue
        analyzed[key] = 1
        accepted.append((key, mutated))
        check("analyze", i, kind, ["analyze", str(target), "--json"])
    t_analyze = time.perf_counter() - t_start
    pick = np.random.default_rng(SEED + 1).permutation(len(accepted))[:N_REPLAY]
    for j in sorted(pick):
        target.write_bytes(accepted[j][1])
        check("replay", int(j), "accepted", ["replay", str(target), "--no-record", "--json"])
    elapsed = time.perf_counter() - t_start
    print(f"\nfuzz: {N_MUTATIONS} mutations {dict(kinds)}; exit codes {dict(sorted(codes.items()))}; "
          f"info accepted {sum(analyzed.values())}, {len(analyzed)} distinct contents analysed; "
          f"{len(pick)} replayed; {t_analyze:.1f} s for info+analyze, {elapsed:.1f} s in all")
    assert not failures, f"{len(failures)} failures; first: " + "\n".join(failures[:5])
    assert codes[("info", 0)] > 0 and codes[("info", 2)] > 0  # both outcomes were exercised
    assert codes[("analyze", 0)] > 0 and codes[("replay", 0)] > 0


@pytest.mark.slow
@pytest.mark.parametrize("streams", [("accel",), ("sensors", "accel"),
                                     ("sensors", "accel", "drive", "flow_true", "reading")])
def test_partial_recordings_through_the_cli(recording, tmp_path, streams):
    """A recording written with write_stream holding only some topics (an imported lab log) goes
    through info, analyze and replay; info names what is missing."""
    from vmeter.io import Recorder, open_recording

    src = open_recording(recording)
    path = tmp_path / "partial.mcap"
    with Recorder(path, config={"import": True}, design_toml=src.design_toml, seed=None,
                  streams=()) as rec:
        for s in streams:
            for k, part in enumerate(src.iter_stream(s, 4096)):
                t = part.pop("t_ns")
                if s == "accel":
                    a = part.pop("a0")
                    part = dict(zip(("ax_m_s2", "ay_m_s2", "az_m_s2", "rx_rad_s2", "ry_rad_s2",
                                     "rz_rad_s2"), a.T))
                rec.write_stream(s, seq=k, t0_ns=int(t[0]), dt_ns=int(t[1] - t[0]), **part)
    got = open_recording(path)
    assert got.streams == tuple(s for s in ("sensors", "drive", "accel", "reading", "flow_true")
                                if s in streams)
    for s in streams:
        a, b = got.stream(s), src.stream(s)
        assert all(np.array_equal(a[k], b[k]) for k in b), s
    rc, err = _cli(["info", str(path), "--json"])
    assert rc == 0, err
    for cmd in (["analyze", str(path), "--json"], ["replay", str(path), "--no-record", "--json"]):
        rc, err = _cli(cmd)
        assert rc == 0, (cmd[0], err)
