"""Nothing lost behind a success message: one writer per file, no temporary file that outlives
its writer, a missing extra found before anything is written, a live URL a browser elsewhere
can open.

Every concurrency test starts real ``vmeter`` processes (the script of the running
interpreter), waits on events (a file appearing, a line on a pipe) and checks the surviving
file with the mcap package's own reader.
"""

from __future__ import annotations

import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
from mcap.reader import make_reader

from vmeter.errors import VmeterError
from vmeter.files import claim, lock_path, stale_temps, write_text_atomic

VMETER = Path(sys.executable).parent / "vmeter"
ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


# -- helpers -----------------------------------------------------------------------------------

def _start(args, cwd, env=None) -> subprocess.Popen:
    return subprocess.Popen([str(VMETER), *map(str, args)], cwd=cwd, env=env or ENV,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _vmeter(args, cwd, env=None, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([str(VMETER), *map(str, args)], cwd=cwd, env=env or ENV,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=timeout)


def _wait_for(event, proc: subprocess.Popen, what: str, timeout_s: float = 300) -> None:
    """Poll ``event()`` until it is true; fail when ``proc`` ended first or at the deadline."""
    deadline = time.monotonic() + timeout_s
    while not event():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended (rc {proc.returncode}) before {what}:\n{err}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def _stop(proc: subprocess.Popen, sig=signal.SIGTERM, timeout_s: float = 120):
    """Send ``sig`` and collect (rc, stdout, stderr)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


def _one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


def _mcap_facts(path: Path) -> dict:
    """What the mcap package's reader finds: a summary (finished file), the vmeter metadata,
    the number of messages."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        n = sum(1 for _ in reader.iter_messages())
    return {"finished": summary is not None, "meta": meta.get("vmeter", {}), "messages": n}


def _leftovers(folder: Path) -> list[str]:
    """Hidden files a writer leaves (temporary and lock files)."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _csv(path: Path, rows: int) -> Path:
    """A two-channel sensor log without a time column (imported with --fs)."""
    with path.open("w") as f:
        f.write("s1,s2\n")
        block = "1e-06,2e-06\n-1e-06,-2e-06\n" * 50_000
        for _ in range(rows // 100_000):
            f.write(block)
    return path


def _run_args(rec: Path, seed: int, duration_s: float):
    return ["run", "--duration", duration_s, "--realtime", "--record", rec, "--force",
            "--seed", seed]


# -- one writer per file -----------------------------------------------------------------------

def _has_data(rec) -> bool:
    """The recording exists and holds its first chunks (a chunk is closed every 0.5 s)."""
    return rec.exists() and rec.stat().st_size > 64 * 1024


def test_second_run_to_the_same_recording_is_refused(tmp_path):
    """Two ``vmeter run --record same.mcap --force`` at once: the second is refused in one
    line (exit 2, no "wrote"), and the first one's recording survives whole."""
    rec = tmp_path / "same.mcap"
    a = _start(_run_args(rec, 1, 600), tmp_path)
    try:
        _wait_for(lambda: _has_data(rec), a, "the first run wrote its first chunks")
        b = _vmeter(["run", "--duration", "1", "--record", rec, "--force", "--seed", "2"],
                    tmp_path)
    finally:
        rc_a, out_a, err_a = _stop(a)
    assert b.returncode == 2, b.stderr
    line = _one_line(b.stderr)
    assert str(rec) in line and "another vmeter writer" in line and f"pid {a.pid}" in line
    assert "wrote" not in b.stdout
    assert rc_a == 143 and err_a.strip().splitlines()[-1] == "vmeter run: terminated", err_a
    facts = _mcap_facts(rec)
    assert facts["finished"] and facts["messages"] > 0
    assert facts["meta"]["seed"] == "1" and "--seed 1" in facts["meta"]["command"]
    assert _leftovers(tmp_path) == []


def test_import_over_a_recording_being_written_is_refused(tmp_path):
    """``vmeter import … --record Y.mcap --force`` while a run writes Y.mcap: the import is
    refused in one line before it reads anything; the run's recording survives."""
    src = _csv(tmp_path / "log.csv", 100_000)
    rec = tmp_path / "Y.mcap"
    a = _start(_run_args(rec, 3, 600), tmp_path)
    try:
        _wait_for(lambda: _has_data(rec), a, "the run wrote its first chunks")
        b = _vmeter(["import", src, "--record", rec, "--force", "--fs", "1000"], tmp_path)
    finally:
        rc_a, _, err_a = _stop(a)
    assert b.returncode == 2, b.stderr
    line = _one_line(b.stderr)
    assert str(rec) in line and "another vmeter writer" in line
    assert rc_a == 143, err_a
    facts = _mcap_facts(rec)
    assert facts["finished"] and facts["messages"] > 0
    assert facts["meta"]["seed"] == "3" and facts["meta"]["command"].startswith("vmeter run")
    assert _leftovers(tmp_path) == []


def _hold(path: Path, cwd: Path) -> subprocess.Popen:
    """Another process that holds ``path``'s claim until its stdin closes."""
    code = ("import sys; from vmeter.files import claim; c = claim(sys.argv[1]); "
            "print('held', flush=True); sys.stdin.read(); c.release()")
    p = subprocess.Popen([sys.executable, "-c", code, str(path)], cwd=cwd, env=ENV,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_atomic_writer_refuses_a_file_another_process_writes(tmp_path):
    target = tmp_path / "table.csv"
    target.write_text("theirs\n")
    holder = _hold(target, tmp_path)
    try:
        with pytest.raises(VmeterError, match=rf"another vmeter writer \(pid {holder.pid}\)"):
            write_text_atomic(target, "mine\n")
    finally:
        holder.stdin.close()
        assert holder.wait(60) == 0
    assert target.read_text() == "theirs\n"
    assert _leftovers(tmp_path) == []  # the holder's lock file went with its release
    write_text_atomic(target, "mine\n")  # free again
    assert target.read_text() == "mine\n" and _leftovers(tmp_path) == []


def test_rrd_file_another_process_writes_is_refused(tmp_path):
    from vmeter.view import open_view

    target = tmp_path / "run.rrd"
    holder = _hold(target, tmp_path)
    try:
        with pytest.raises(VmeterError, match="another vmeter writer"):
            open_view(save=target, force=True)
    finally:
        holder.stdin.close()
        holder.wait(60)
    assert _leftovers(tmp_path) == [] and not target.exists()


def test_replace_refuses_when_another_program_wrote_the_file(tmp_path):
    """A program that takes no lock writes the file while vmeter writes its temporary file:
    vmeter's rename is refused and the other program's file stays."""
    target = tmp_path / "out.json"
    with claim(target) as c:
        fd, tmp = c.create_temp()
        os.write(fd, b"vmeter's\n")
        os.close(fd)
        target.write_text("someone else's\n")
        with pytest.raises(VmeterError, match="changed by another program"):
            c.replace(tmp)
    assert target.read_text() == "someone else's\n" and _leftovers(tmp_path) == []


def test_second_claim_in_the_same_process_is_refused(tmp_path):
    target = tmp_path / "x.mcap"
    with claim(target):
        with pytest.raises(VmeterError, match=rf"pid {os.getpid()}"):
            claim(target)
    assert not lock_path(target).exists()


# -- temporary files never outlive their writer ------------------------------------------------

def _part_files(folder: Path, name: str) -> list[Path]:
    return sorted(folder.glob(f".{name}.part-*"))


@pytest.fixture(scope="module")
def big_csv(tmp_path_factory) -> Path:
    """1200 s of a 10 kHz log (12e6 rows, 156 MB): an import of it takes seconds even on a
    quiet host, time to signal it however late a loaded host lets the test see its start."""
    return _csv(tmp_path_factory.mktemp("logs") / "big.csv", 12_000_000)


def test_sigterm_of_import_leaves_nothing(tmp_path, big_csv):
    src = big_csv
    out = tmp_path / "Y.mcap"
    p = _start(["import", src, "--record", out, "--fs", "10000"], tmp_path)
    _wait_for(lambda: bool(_part_files(tmp_path, "Y.mcap")), p, "the import's temporary file")
    rc, _, err = _stop(p, signal.SIGTERM)
    assert rc == 143 and err.strip().splitlines()[-1] == "vmeter import: terminated", err
    assert "Traceback" not in err
    assert not out.exists() and _leftovers(tmp_path) == []


def test_sigint_of_import_leaves_nothing(tmp_path, big_csv):
    src = big_csv
    out = tmp_path / "Y.mcap"
    p = _start(["import", src, "--record", out, "--fs", "10000"], tmp_path)
    _wait_for(lambda: bool(_part_files(tmp_path, "Y.mcap")), p, "the import's temporary file")
    rc, _, err = _stop(p, signal.SIGINT)
    assert rc == 130 and err.strip().splitlines()[-1] == "vmeter import: interrupted", err
    assert not out.exists() and _leftovers(tmp_path) == []


def test_sigkilled_imports_temp_file_is_found_and_removed_by_the_next_writer(tmp_path, big_csv):
    small = _csv(tmp_path / "small.csv", 100_000)
    first = tmp_path / "R.mcap"
    assert _vmeter(["import", small, "--record", first, "--fs", "1000"], tmp_path).returncode == 0
    p = _start(["import", big_csv, "--record", tmp_path / "Y.mcap", "--fs", "10000"], tmp_path)
    _wait_for(lambda: bool(_part_files(tmp_path, "Y.mcap")), p, "the import's temporary file")
    rc, _, _ = _stop(p, signal.SIGKILL)  # (reaped: no zombie)
    assert rc == -signal.SIGKILL
    parts = _part_files(tmp_path, "Y.mcap")
    assert len(parts) == 1 and str(p.pid) in parts[0].name
    assert [t.path for t in stale_temps(tmp_path)] == parts

    # vmeter info of a recording in that folder says so, in one line, and removes nothing
    info = _vmeter(["info", first], tmp_path)
    assert info.returncode == 0, info.stderr
    line = _one_line(info.stderr)
    assert line.startswith("vmeter info: note: found 1 temporary file") and parts[0].name in line
    assert f"pid {p.pid}" in line and _part_files(tmp_path, "Y.mcap") == parts

    # the next writer to the folder removes it (and the killed writer's lock file) and says so
    z = tmp_path / "Z.mcap"
    res = _vmeter(["import", small, "--record", z, "--fs", "1000"], tmp_path)
    assert res.returncode == 0, res.stderr
    removed = [s for s in res.stderr.splitlines() if "removed" in s]
    assert len(removed) == 1 and parts[0].name in removed[0] and f"pid {p.pid}" in removed[0]
    assert _leftovers(tmp_path) == []
    assert _mcap_facts(z)["finished"] and _mcap_facts(z)["messages"] > 0


def test_stale_temps_are_only_those_of_dead_writers_of_this_host(tmp_path):
    """A live process's temporary file (this one's, a sleeping child's) and one named for
    another host are not stale; a reaped child's is."""
    import socket as _socket

    host = "".join(c for c in _socket.gethostname().split(".")[0] if c.isalnum())[:24]
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"],
                             stdin=subprocess.PIPE)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    names = {
        "mine": f".a.csv.part-{os.getpid()}-{host}-0123abcd.tmp",
        "child": f".b.csv.part-{child.pid}-{host}-0123abcd",
        "elsewhere": f".c.csv.part-{dead.pid}-otherhost-0123abcd",
        "dead": f".d.csv.part-{dead.pid}-{host}-0123abcd.png",
        "unrelated": ".e.csv.part-notapid",
    }
    try:
        for n in names.values():
            (tmp_path / n).write_bytes(b"x" * 10)
        assert [t.path.name for t in stale_temps(tmp_path)] == [names["dead"]]
    finally:
        child.stdin.close()
        child.wait(60)
    assert {t.path.name for t in stale_temps(tmp_path)} == {names["dead"], names["child"]}


# -- the live view's URL -----------------------------------------------------------------------

@pytest.mark.slow
def test_bind_all_interfaces_prints_a_url_this_host_answers_on(tmp_path):
    p = _start(["run", "--duration", "0.5", "--no-record", "--live", "--bind", "0.0.0.0"],
               tmp_path)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(s) for s in p.stderr], daemon=True).start()
    try:
        deadline = time.monotonic() + 300
        url = None
        while url is None:
            assert time.monotonic() < deadline and p.poll() is None, "no live-view line"
            try:
                line = lines.get(timeout=1.0)
            except queue.Empty:
                continue
            if "live view at" in line:
                url = line.split("live view at", 1)[1].strip()
        u = urllib.parse.urlsplit(url)
        grpc = urllib.parse.urlsplit(urllib.parse.parse_qs(u.query)["url"][0])
        assert u.hostname not in ("0.0.0.0", "::") and grpc.hostname == u.hostname
        with socket.socket() as s:  # a name or address of this host: it can be bound here
            s.bind((u.hostname, 0))
        with urllib.request.urlopen(url, timeout=30) as r:  # and the viewer answers there
            assert r.status == 200
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(180)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()


# -- a missing extra is found before anything is written ---------------------------------------

NO_MATPLOTLIB = '''\
import importlib.abc
import sys


class _NoMatplotlib(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, _NoMatplotlib())
'''


@pytest.fixture
def no_plots_env(tmp_path):
    site = tmp_path / "site-no-matplotlib"
    site.mkdir()
    (site / "sitecustomize.py").write_text(NO_MATPLOTLIB)
    env = dict(ENV, PYTHONPATH=os.pathsep.join(
        [str(site)] + ([ENV["PYTHONPATH"]] if ENV.get("PYTHONPATH") else [])))
    probe = subprocess.run([sys.executable, "-c", "import matplotlib"], env=env,
                           capture_output=True, text=True)
    assert probe.returncode == 1 and "No module named 'matplotlib'" in probe.stderr
    return env


def _refused_for_plots(res: subprocess.CompletedProcess) -> None:
    assert res.returncode == 2, res.stderr
    line = _one_line(res.stderr)
    assert "matplotlib" in line and "pip install 'vmeter[plots]'" in line


@pytest.mark.parametrize("kind", ["analyze", "replay"])
def test_without_plots_offline_out_writes_nothing(kind, tmp_path, no_plots_env):
    src = tmp_path / "sweep.mcap"
    shutil.copy(ROOT / "recordings" / "sweep-35-100hz.mcap", src)
    out = tmp_path / "out"
    args = ([kind, src, "--out", out] if kind == "analyze" else
            [kind, src, "--out", out, "--record", tmp_path / "replayed.mcap"])
    _refused_for_plots(_vmeter(args, tmp_path, env=no_plots_env))
    assert not out.exists() and not (tmp_path / "replayed.mcap").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["site-no-matplotlib", "sweep.mcap"]


def test_without_plots_experiment_writes_nothing(tmp_path, no_plots_env):
    out = tmp_path / "report"
    _refused_for_plots(_vmeter(["experiment", "table1", "--out", out, "--no-progress"],
                               tmp_path, env=no_plots_env))
    assert not out.exists()  # a run with matplotlib then finds nothing in its way


def test_recording_removed_while_written_is_an_error_not_a_wrote_line(tmp_path):
    """Another program (no vmeter lock) deletes the recording a run is writing: the run ends
    with one error line, exit 2, and no ``wrote`` line for a file that is not there."""
    rec = tmp_path / "gone.mcap"
    a = _start(_run_args(rec, 4, 5), tmp_path)
    try:
        _wait_for(rec.exists, a, "the run created its recording")
        rec.unlink()
        out, err = a.communicate(timeout=600)
    finally:
        if a.poll() is None:
            a.kill()
            a.communicate()
    assert a.returncode == 2, err
    line = _one_line(err)
    assert str(rec) in line and "removed or replaced by another program" in line
    assert "wrote" not in out and _leftovers(tmp_path) == []


def test_a_claim_removes_killed_writers_lock_files_only(tmp_path):
    """The lock file a killed writer left (its pid dead) goes with the next claim in the
    folder; a live holder's and another program's lock files stay."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale_lock = lock_path(tmp_path / "killed.mcap")
    stale_lock.write_text(f"{dead.pid}\n")
    foreign = tmp_path / ".notes.txt.lock"  # another program's, with a dead pid in it too
    foreign.write_text(f"{dead.pid}\n")
    holder = _hold(tmp_path / "busy.csv", tmp_path)
    try:
        with claim(tmp_path / "new.csv"):
            pass
        assert not stale_lock.exists() and foreign.exists()
        assert lock_path(tmp_path / "busy.csv").exists()
    finally:
        holder.stdin.close()
        holder.wait(60)
    assert _leftovers(tmp_path) == [".notes.txt.lock"]


_FORKED_CLAIM = """
import os, subprocess, sys
from vmeter.files import claim, lock_path

target = sys.argv[1]
with claim(target) as c:
    pid = os.fork()
    if pid == 0:  # the child: its copy goes (as a worker's would)
        c.release()
        os._exit(0)
    assert os.waitpid(pid, 0)[1] == 0
    held = lock_path(target).exists()
    other = subprocess.run(
        [sys.executable, "-c", "import sys; from vmeter.files import claim; claim(sys.argv[1])",
         target], capture_output=True, text=True)
    print(held, other.returncode, "another vmeter writer" in other.stderr)
"""


def test_a_forked_childs_copy_of_a_claim_leaves_the_lock_alone(tmp_path):
    """A fork of a claiming process releases its copy of the claim and the lock stays the
    parent's.  The fork is made in a fresh, single-threaded interpreter: this one runs pytest's
    timeout thread, and forking a threaded process is deprecated from Python 3.12."""
    target = tmp_path / "x.csv"
    r = subprocess.run([sys.executable, "-c", _FORKED_CLAIM, str(target)], capture_output=True,
                       text=True, env=ENV, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "1", "True"]
    assert _leftovers(tmp_path) == []
