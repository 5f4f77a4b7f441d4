"""The host's speed now: a fixed numba loop timed beside the benchmarks (``tools/bench``).

This machine is a shared VM whose speed per core swings between runs, and from one process
to the next.  The probe is the plant's
shape of work without any of vmeter's code: 16 independent complex one-pole recursions in
split real/imaginary arrays, stepped 2·10⁵ times (vectorised multiply-adds, loads and stores,
one sample's state feeding the next).  Its time moves with the host, not with vmeter: timed
next to a benchmark's repeats, it tells a slow repeat of the host from a slow change.
"""

from __future__ import annotations

import time

import numpy as np

from dsp.jit import njit

_STEPS = 200_000
_LANES = 16


@njit(cache=True, fastmath=True, nogil=True)
def _recursions(lr, li, br, bi, xr, xi, u):
    n = lr.shape[0]
    for k in range(u.shape[0]):
        uk = u[k]
        for i in range(n):
            r = xr[i]
            m = xi[i]
            xr[i] = lr[i] * r - li[i] * m + br[i] * uk
            xi[i] = lr[i] * m + li[i] * r + bi[i] * uk
    return xr[0] + xi[0]


def _arrays():
    rng = np.random.default_rng(0)
    ang = rng.uniform(0.01, 0.5, _LANES)
    mag = 0.9999
    u = rng.standard_normal(_STEPS)
    return (mag * np.cos(ang), mag * np.sin(ang), rng.standard_normal(_LANES),
            rng.standard_normal(_LANES), np.zeros(_LANES), np.zeros(_LANES), u)


_ARGS: list = []


def host_probe_ns() -> float:
    """Thread CPU per step of the probe, ns (compiled and warmed on the first call)."""
    if not _ARGS:
        _ARGS.extend(_arrays())
        _recursions(*_ARGS[:6], _ARGS[6][:100])
    t = time.thread_time()
    _recursions(*_ARGS)
    return (time.thread_time() - t) / _STEPS * 1e9


def cpu_ticks() -> tuple[int, int]:
    """All CPUs' ticks so far from ``/proc/stat``: (steal, total); (0, 0) where it is not.

    Steal is time the hypervisor gave this VM's virtual CPUs to someone else while they had
    work: a step's share of it (:func:`steal_fraction`) is time its runs did not get."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    # user nice system idle iowait irq softirq steal (guest counted in user)
    return (v[7] if len(v) > 7 else 0), sum(v[:8])


def steal_fraction(before: tuple[int, int], after: tuple[int, int]) -> float:
    """Share of all CPU time between two :func:`cpu_ticks` readings that was stolen."""
    total = after[1] - before[1]
    return (after[0] - before[0]) / total if total > 0 else 0.0


def _probe_ns(args) -> float:
    t = time.thread_time()
    _recursions(*args)
    return (time.thread_time() - t) / _STEPS * 1e9


def two_core_efficiency(bursts: int = 20) -> float:
    """The probe on both cores at once against it alone: (median ns/step alone) / (median
    ns/step of the slower of two threads running it together, started together; the probe
    releases the GIL).  1.0 means the second core adds a full core of this kind of work; what
    an ensemble of two workers can gain at most, before its own costs (starting the workers,
    the Python in each seed)."""
    import statistics
    import threading

    host_probe_ns()  # compiled and warm before the threads start
    mine_args, other_args = _arrays(), _arrays()

    def burst(args) -> float:
        return statistics.median(_probe_ns(args) for _ in range(bursts))

    alone = burst(mine_args)
    start = threading.Barrier(2)
    other: list[float] = []

    def second():
        start.wait()
        other.append(burst(other_args))

    t = threading.Thread(target=second, name="two-core-probe")
    t.start()
    start.wait()
    mine = burst(mine_args)
    t.join()
    return 0.5 * (alone + burst(mine_args)) / max(mine, other[0])
