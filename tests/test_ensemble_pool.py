"""Ensembles on forked processes and on threads give the single runs' numbers exactly."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from vmeter.frequency import transfer
from vmeter.instrument.simulation import simulate, simulate_ensemble

ROOT = Path(__file__).resolve().parents[1]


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


def test_bad_pool(air):
    with pytest.raises(ValueError, match="pool"):
        simulate_ensemble(air.design, 1.0, seeds=(0, 1), workers=2, model=air, pool="gpu")


def test_forked_map_order_and_errors():
    import os

    from vmeter.instrument.simulation import _forked_map

    assert _forked_map(lambda x: x * x, list(range(7)), 3) == [x * x for x in range(7)]
    assert _forked_map(lambda x: x, [], 2) == []

    def boom(x):
        if x == 3:
            raise ValueError("seed 3")
        return x

    for _ in range(3):  # whichever worker takes item 3, its own exception comes out
        with pytest.raises(ValueError, match="seed 3"):
            _forked_map(boom, [0, 1, 2, 3, 4], 2)

    def die(x):
        if x == 1 and os.getpid() != parent:
            os._exit(3)  # a child killed mid-run
        return x

    parent = os.getpid()
    try:
        r = _forked_map(die, [0, 1, 2, 3], 2)
    except RuntimeError as exc:
        assert "died" in str(exc)
    else:  # this process took item 1 (the child never did)
        assert r == [0, 1, 2, 3]


def test_forked_workers_are_reaped():
    """A child's exit is not waited for in the map; it is reaped later (no zombie stays)."""
    from pathlib import Path

    from vmeter.instrument.simulation import _UNREAPED, _forked_map, _reap

    for _ in range(3):
        assert _forked_map(lambda x: x, list(range(4)), 3) == [0, 1, 2, 3]
    pids = list(_UNREAPED)
    _reap(block=True)
    assert _UNREAPED == []
    assert not [p for p in pids if Path(f"/proc/{p}").exists()]


def test_forked_workers_output_is_flushed():
    """What a worker prints reaches the pipe, whichever process ran it (stdout to a pipe is
    block-buffered: a child must flush before it leaves)."""
    import os
    import subprocess
    import sys

    code = ("import os, time\n"
            "from vmeter.instrument.simulation import _forked_map\n"
            "def say(x):\n"
            "    time.sleep(0.05)  # slow enough for both workers to take items\n"
            "    print(f'item {x}', end='; ')\n"
            "    return os.getpid()\n"
            "pids = _forked_map(say, list(range(6)), 2)\n"
            "print(f'workers {len(set(pids))}', end='; ')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env=env)
    assert r.returncode == 0, r.stderr
    said = r.stdout.split("; ")[:-1]
    assert said[-1] == "workers 2", said
    assert sorted(said[:-1]) == [f"item {x}" for x in range(6)]


@pytest.mark.parametrize("pool,workers", [("process", 2), ("thread", 2), ("auto", 1)])
def test_progress_bar_counts_every_seed_and_changes_nothing(air, pool, workers, capsys):
    psd = transfer.flat_psd(0.05)
    kw = dict(psd=psd, seeds=range(3), workers=workers, model=air, pool=pool)
    d = air.design
    quiet = simulate_ensemble(d, 1.0, 0.0, progress=False, **kw)
    assert capsys.readouterr().err == ""
    shown = simulate_ensemble(d, 1.0, 0.0, progress=True, **kw)
    err = capsys.readouterr().err
    assert "ensemble" in err and "3/3" in err, err
    assert shown.rms_error_kg_s == quiet.rms_error_kg_s  # the same numbers, bit for bit


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_killed_ensemble_leaves_no_worker_behind(tmp_path, sig):
    """The forked workers end with the process that forked them, however it is killed (a
    SIGTERM from a process manager or a CI timeout once left the child computing the rest of
    the seeds, holding the parent's pipes)."""
    script = tmp_path / "ens.py"
    script.write_text(textwrap.dedent(f"""
        import os, time
        from vmeter.instrument.simulation import _forked_map

        def fn(x):
            with open({str(tmp_path)!r} + f"/pid-{{os.getpid()}}", "w"):
                pass
            time.sleep(120)

        _forked_map(fn, list(range(4)), 2)
    """))
    proc = subprocess.Popen([sys.executable, str(script)], cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("pid-*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    pids = {int(p.name[4:]) for p in tmp_path.glob("pid-*")}
    assert proc.pid in pids and len(pids) == 2, pids
    (child,) = pids - {proc.pid}
    os.kill(proc.pid, getattr(signal, sig))
    proc.wait(timeout=30)
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = _alive(child)
    if left:  # not left running past the test either way
        os.kill(child, signal.SIGKILL)
    assert not left


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not: it waits only for its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
