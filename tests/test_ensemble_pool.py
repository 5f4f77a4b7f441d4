"""Ensembles on a process pool and on threads give the single runs' numbers exactly; the pool
stops every worker on a failure, on Ctrl-C and when its caller is killed."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from vmeter.errors import InputDataError
from vmeter.frequency import transfer
from vmeter.instrument.ensemble import simulate_ensemble
from vmeter.instrument.pool import START_METHOD, process_map
from vmeter.instrument.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent


@pytest.mark.parametrize("pool", ["process", "thread"])
def test_pool_gives_the_single_runs(air, pool):
    d = air.design
    psd = transfer.flat_psd(0.1)
    seeds = (7, 8, 9)
    e = simulate_ensemble(d, 3.0, 0.0, psd=psd, seeds=seeds, workers=2, model=air, pool=pool)
    alone = [simulate(d, 3.0, 0.0, psd=psd, seed=s, model=air) for s in seeds]
    assert list(e.rms_error_kg_s) == [r.reading_rms_error_kg_s for r in alone]
    assert list(e.dphi_rms_rad) == [r.dphi_rms_rad for r in alone]
    assert e.workers == 2


def test_pool_without_a_model_reads_the_cached_one(air):
    """No model given: the workers take the design's model from the on-disk cache; the numbers
    are those of single runs on a freshly built model."""
    d = air.design
    psd = transfer.flat_psd(0.1)
    e = simulate_ensemble(d, 2.0, 0.0, psd=psd, seeds=(3, 4), workers=2, pool="process")
    alone = [simulate(d, 2.0, 0.0, psd=psd, seed=s, model=air) for s in (3, 4)]
    assert list(e.rms_error_kg_s) == [r.reading_rms_error_kg_s for r in alone]


def test_the_start_method_is_no_fork():
    import multiprocessing

    assert START_METHOD in ("forkserver", "spawn")
    assert START_METHOD in multiprocessing.get_all_start_methods()


def test_bad_pool(air):
    with pytest.raises(ValueError, match="pool"):
        simulate_ensemble(air.design, 1.0, seeds=(0, 1), workers=2, model=air, pool="gpu")


@pytest.mark.parametrize("bad", [np.nan, -1.0])
def test_bad_input_on_the_pool_is_the_one_error_of_a_run_here(air, bad):
    """On worker processes the input is checked by each worker's first seed, not here: the
    caller still sees one InputDataError, the one the same ensemble on one worker raises."""
    f = np.linspace(10, 500, 50)
    p = np.full(50, 1e-5)
    p[3] = bad
    said = []
    for workers in (1, 2):
        with pytest.raises(InputDataError) as e:
            simulate_ensemble(air.design, 1.0, psd=(f, p), seeds=(0, 1, 2), workers=workers)
        said.append(str(e.value))
    assert said[0] == said[1] and "psd" in said[0]


# Module-level functions: the workers import this module to unpickle them.

def _square(state, x):
    return state * x * x


def _times(k):
    return k


def _fail_on_3(state, x):
    if x == 3:
        raise ValueError("item 3")
    return x


def _die_on_1(state, x):
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)  # a worker killed mid-run
    return x


def _hold_or_fail(folder, x):
    """Item 0 records its pid and holds its worker; item 1 fails once item 0 is running."""
    folder = Path(folder)
    if x == 0:
        (folder / f"pid-{os.getpid()}").write_text("")
        time.sleep(600)
    while not list(folder.glob("pid-*")):
        time.sleep(0.01)
    raise ValueError("item 1 failed")


def test_process_map_order_and_state():
    assert process_map(_square, list(range(7)), 3, setup=_times, setup_args=(2,)) == \
        [2 * x * x for x in range(7)]
    assert process_map(_square, [], 2) == []


def test_a_failing_item_is_raised_as_itself():
    with pytest.raises(ValueError, match="item 3"):
        process_map(_fail_on_3, [0, 1, 2, 3, 4], 2)


def test_a_failure_stops_the_worker_still_running(tmp_path):
    """The first failure is raised without waiting for the other worker's item, and that
    worker is gone when it is."""
    with pytest.raises(ValueError, match="item 1 failed"):
        process_map(_hold_or_fail, [0, 1], 2, setup=str, setup_args=(str(tmp_path),))
    (pid_file,) = tmp_path.glob("pid-*")
    assert not _alive(int(pid_file.name[4:]))


def test_a_dead_worker_is_one_error():
    with pytest.raises(RuntimeError, match="died"):
        process_map(_die_on_1, [0, 1, 2, 3], 2)


def test_workers_output_is_flushed():
    """What a worker prints reaches the caller's stdout (a pipe: block-buffered)."""
    code = ("import os, sys\n"
            f"sys.path.insert(0, {str(HERE)!r})\n"
            "from test_ensemble_pool import process_map, _say\n"
            "if __name__ == '__main__':\n"
            "    pids = process_map(_say, list(range(6)), 2)\n"
            "    print(f'items {len(pids)}', end='; ')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env=env)
    assert r.returncode == 0, r.stderr
    said = r.stdout.split("; ")[:-1]
    assert said[-1] == "items 6", said
    assert sorted(said[:-1]) == [f"item {x}" for x in range(6)]


def _say(state, x):
    print(f"item {x}", end="; ")
    return os.getpid()


@pytest.mark.parametrize("pool,workers", [("process", 2), ("thread", 2), ("auto", 1)])
def test_progress_bar_counts_every_seed_and_changes_nothing(air, pool, workers, capsys):
    psd = transfer.flat_psd(0.05)
    kw = dict(psd=psd, seeds=range(3), workers=workers, model=air, pool=pool)
    d = air.design
    quiet = simulate_ensemble(d, 3.0, 0.0, progress=False, **kw)  # (long enough to lock)
    assert capsys.readouterr().err == ""
    shown = simulate_ensemble(d, 3.0, 0.0, progress=True, **kw)
    err = capsys.readouterr().err
    assert "ensemble" in err and "3/3" in err, err
    assert all(x == x for x in quiet.rms_error_kg_s)  # (no NaN: the drive locked)
    assert shown.rms_error_kg_s == quiet.rms_error_kg_s  # the same numbers, bit for bit


def _parents() -> dict[int, int]:
    """Each process's parent, from /proc."""
    parent = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                stat = (p / "stat").read_text()
            except OSError:
                continue
            parent[int(p.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    return parent


def _descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (children, grandchildren, ...), from /proc."""
    parent = _parents()
    out, todo = set(), [pid]
    while todo:
        q = todo.pop()
        kids = [c for c, pp in parent.items() if pp == q]
        out.update(kids)
        todo.extend(kids)
    return out


def _busy_grandchildren(pid: int, cpu_s: float) -> set[int]:
    """The processes two levels below ``pid`` (the workers the forkserver forked) that have
    used ``cpu_s`` of CPU: running their seeds, past their start-up."""
    tick = os.sysconf("SC_CLK_TCK")
    kids = _descendants(pid)
    out = set()
    for p in kids:
        try:
            f = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(f[1]) in kids and (int(f[11]) + int(f[12])) / tick >= cpu_s:
            out.add(p)
    return out


def _wait_for(cond, what: str, limit_s: float = 120.0) -> None:
    deadline = time.monotonic() + limit_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not: it waits only for its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):  # (gone before the open, or before the read)
        return False


_HOLD = """
import os, sys, time
sys.path.insert(0, {here!r})
from test_ensemble_pool import process_map, _hold

if __name__ == "__main__":
    process_map(_hold, list(range(4)), 2, setup=str, setup_args=({folder!r},))
"""


def _hold(folder, x):
    (Path(folder) / f"pid-{os.getpid()}").write_text("")
    time.sleep(600)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_killed_caller_leaves_no_worker_behind(tmp_path, sig):
    """The workers end with the process that started them, however it is killed (a SIGTERM
    from a process manager or a CI timeout must not leave them computing the rest of the
    seeds)."""
    script = tmp_path / "ens.py"
    script.write_text(textwrap.dedent(_HOLD.format(here=str(HERE), folder=str(tmp_path))))
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path)
    try:
        _wait_for(lambda: len(list(tmp_path.glob("pid-*"))) == 2, "both workers")
        workers = {int(p.name[4:]) for p in tmp_path.glob("pid-*")}
        below = _descendants(proc.pid)
        assert workers <= below
        os.kill(proc.pid, getattr(signal, sig))
        proc.wait(timeout=60)
        _wait_for(lambda: not any(_alive(p) for p in below), "the workers to end", 30)
    finally:
        for p in _descendants(proc.pid) | {proc.pid}:  # not left running past the test
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.skipif(not Path("/proc/self/stat").exists() or START_METHOD != "forkserver",
                    reason="reads /proc; finds the workers below the forkserver")
def test_ctrl_c_ends_an_ensemble_with_one_line(tmp_path):
    """Ctrl-C (SIGINT to the terminal's process group) during ``vmeter run --seeds``: one line,
    exit code 130, no worker left."""
    vmeter = Path(sys.executable).parent / "vmeter"
    # (4 seeds of 30000 s: minutes of work, so that the ensemble is still running when the
    # signal comes however slow the host is)
    proc = subprocess.Popen([str(vmeter), "run", "--seeds", "4", "--duration", "30000",
                             "--no-record"], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        # the two workers running their seeds
        _wait_for(lambda: len(_busy_grandchildren(proc.pid, 1.0)) == 2, "the workers to start",
                  300)
        below = _descendants(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err
        assert err.strip() == "vmeter run: interrupted", err
        _wait_for(lambda: not any(_alive(p) for p in below), "the workers to end", 30)
    finally:
        for p in _descendants(proc.pid) | {proc.pid}:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _parent_pid(state, x):
    return os.getppid()


@pytest.mark.skipif(not Path("/proc/self/stat").exists() or START_METHOD != "forkserver",
                    reason="reads /proc; the server is multiprocessing's forkserver")
def test_start_server_starts_the_server_the_workers_come_from():
    """``start_server`` returns with the server started (once, however often it is called),
    and the workers of the next map are forked from that server."""
    code = textwrap.dedent(f"""
        import os, sys
        from pathlib import Path
        sys.path.insert(0, {str(HERE)!r})
        from vmeter.instrument.pool import process_map, start_server
        from test_ensemble_pool import _parent_pid, _parents

        def servers():
            out = []
            for pid, parent in _parents().items():
                try:
                    cmd = Path(f"/proc/{{pid}}/cmdline").read_bytes()
                except OSError:
                    continue
                if parent == os.getpid() and b"multiprocessing.forkserver" in cmd:
                    out.append(pid)
            return out

        if __name__ == "__main__":
            assert servers() == []
            start_server()
            start_server()
            (server,) = servers()
            assert set(process_map(_parent_pid, range(4), 2)) == {{server}}
            assert servers() == [server]
            print("ok")
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok"
