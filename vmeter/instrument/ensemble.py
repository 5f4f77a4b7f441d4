"""The same run over several seeds, on several cores (``vmeter run --seeds N``).

:func:`simulate_ensemble` gives each seed an independent
:func:`~vmeter.instrument.simulation.simulate` and spreads the seeds over a
:class:`concurrent.futures.ProcessPoolExecutor` whose processes are started by the
:data:`START_METHOD` of :mod:`multiprocessing` — never a ``fork`` of this (possibly threaded)
process.  The forkserver is started once per process with vmeter's instrument imported, its
kernels loaded and the default design's model built (:data:`PRELOAD`); each ensemble's workers
are forked from it, get their model (that one, else the on-disk model cache's) and take the
seeds one at a time, so a worker slowed by the machine leaves more seeds to the others.
:func:`process_map` is that pool for any picklable function.

Stopping: Ctrl-C in the caller (``KeyboardInterrupt``) and the first seed that fails stop every
worker at once (they ignore SIGINT themselves and end when the caller tells them, or when the
caller has gone) and the caller sees the one exception.  As with any of :mod:`multiprocessing`'s
start methods but ``fork``, a script that runs an ensemble must guard its top level with
``if __name__ == "__main__":`` (each worker runs it again as ``__mp_main__``).  Once every
seed is in, :func:`process_map` returns without waiting for the idle workers to exit.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from vmeter.errors import InputDataError
from vmeter.instrument.meter import MeterConfig, RunSummary, VirtualMeter
from vmeter.instrument.simulation import PsdCasing, default_workers, simulate
from vmeter.model.design import Design

#: How the workers' processes start: a fork of multiprocessing's forkserver (a single-threaded
#: process started once, with :data:`PRELOAD` imported) where it exists, else a fresh
#: interpreter ("spawn").
START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() \
    else "spawn"
#: What the forkserver imports when it starts, which each worker forked from it then has: the
#: standard library's side of a pool worker (else imported by every worker before its first
#: seed) and the instrument, with a shaken meter's numba kernels loaded and the default
#: design's model held.
PRELOAD = ("concurrent.futures.process", "multiprocessing.popen_forkserver",
           "multiprocessing.sharedctypes", "multiprocessing.synchronize",
           "vmeter.instrument._ensemble_preload")
#: How often a worker checks that its caller still runs (seconds).
_WATCH_S = 0.2


@dataclass(frozen=True)
class EnsembleSummary:
    """The distribution of a run's figures over seeds (what ``vmeter run --seeds N`` prints).

    Attributes
    ----------
    seeds : tuple of int
    rms_error_kg_s, dphi_rms_rad, reading_mean_kg_s : tuple of float
        Per seed, in the order of ``seeds``.
    workers : int
        Processes (or threads) the runs were spread over.
    wall_s : float
        Wall time of the whole ensemble.
    locked_fraction : tuple of float
        Per seed, the share of its readings after settling taken with the drive locked
        (:attr:`~vmeter.instrument.meter.RunSummary.locked_fraction`; at 0 its figures are NaN).
    """

    seeds: tuple[int, ...]
    rms_error_kg_s: tuple[float, ...]
    dphi_rms_rad: tuple[float, ...]
    reading_mean_kg_s: tuple[float, ...]
    flow_true_kg_s: float
    duration_s: float
    settle_s: float
    sensitivity_rad_s_kg: float
    workers: int
    wall_s: float
    locked_fraction: tuple[float, ...] = ()

    def stats(self, key: str = "rms_error_kg_s") -> dict:
        """Mean, sample standard deviation, min, median and max of a per-seed figure, over
        the seeds that have it (NaN: a run whose drive never locked); all NaN without any."""
        v = np.asarray(getattr(self, key), dtype=float)
        v = v[~np.isnan(v)]
        if not v.size:
            return dict.fromkeys(("mean", "std", "min", "median", "max"), math.nan)
        return {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if v.size > 1 else 0.0,
                "min": float(np.min(v)), "median": float(np.median(v)), "max": float(np.max(v))}

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds of all the runs per wall second."""
        return len(self.seeds) * self.duration_s / self.wall_s if self.wall_s > 0 else math.inf

    def as_dict(self) -> dict:
        """Plain-data form with per-figure statistics and the realtime factor, JSON-ready."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["seeds"] = list(self.seeds)
        for k in ("rms_error_kg_s", "dphi_rms_rad", "reading_mean_kg_s", "locked_fraction"):
            d[k] = list(d[k])
        d["rms_error_stats_kg_s"] = self.stats("rms_error_kg_s")
        d["dphi_rms_stats_rad"] = self.stats("dphi_rms_rad")
        d["realtime_factor"] = self.realtime_factor
        return d


# ------------------------------------------------------------------------- the process pool

#: In a worker: what its initializer was given (the function's fixed arguments).
_IN_WORKER: dict = {}


def _context():
    ctx = multiprocessing.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        ctx.set_forkserver_preload(list(PRELOAD))  # (used when the server first starts)
    return ctx


def _watch(stop, parent_pid: int) -> None:
    """In a worker: end this process when the caller sets ``stop`` (a flag in shared memory,
    without a lock: a worker killed while it looks leaves nothing held) or has gone."""
    while not stop.value:
        time.sleep(_WATCH_S)
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            break
        except PermissionError:  # (a pid reused by another user's process: the caller is gone)
            break
    os.kill(os.getpid(), signal.SIGKILL)


def _start_worker(stop, parent_pid: int, setup, setup_args) -> None:
    """A worker's initializer: leave Ctrl-C to the caller, watch it, then ``setup(*args)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch, args=(stop, parent_pid), daemon=True,
                     name="vmeter-ensemble-watch").start()
    _IN_WORKER["state"] = setup(*setup_args) if setup is not None else None


def _call(fn, item):
    try:
        return fn(_IN_WORKER["state"], item)
    finally:  # what the item printed reaches the caller's streams before its result does
        sys.stdout.flush()
        sys.stderr.flush()


def process_map(fn, items, workers: int, setup=None, setup_args=(), on_done=None) -> list:
    """``[fn(state, x) for x in items]`` on ``workers`` processes, in the order of ``items``.

    Parameters
    ----------
    fn : callable
        ``fn(state, item)``, a module-level function (it is pickled by name).
    items : sequence
        Picklable; each goes to the next idle worker.
    workers : int
        Processes (>= 1).
    setup : callable, optional
        Run once in each worker before its first item; its result is the ``state`` handed to
        ``fn`` (None without it).  ``setup_args`` are pickled once per worker.
    on_done : callable, optional
        ``on_done(n_finished)`` in the caller after each item finishes.

    Raises
    ------
    BaseException
        The first item's exception (its own type and message); Ctrl-C in the caller raises
        ``KeyboardInterrupt``.  Either way every worker has been stopped before it is raised.
    """
    import concurrent.futures

    items = list(items)
    if not items:
        return []
    ctx = _context()
    stop = ctx.RawValue("b", 0)
    out = [None] * len(items)
    ex = concurrent.futures.ProcessPoolExecutor(
        max_workers=int(workers), mp_context=ctx, initializer=_start_worker,
        initargs=(stop, os.getpid(), setup, tuple(setup_args)))
    clean = False
    try:
        # SIGINT waits while the workers start (they are started by the submits), so that an
        # interrupt finds each one known to the pool and stopped with it; the pool's threads,
        # started here too, keep it blocked and leave it to this one
        can_mask = hasattr(signal, "pthread_sigmask")
        masked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if can_mask else None
        try:
            futures = {ex.submit(_call, fn, x): i for i, x in enumerate(items)}
        finally:
            if can_mask:
                signal.pthread_sigmask(signal.SIG_SETMASK, masked)
        finished = 0
        for fut in concurrent.futures.as_completed(futures):
            out[futures[fut]] = fut.result()  # the first failure is raised here
            finished += 1
            if on_done is not None:
                on_done(finished)
        clean = True
        return out
    except concurrent.futures.BrokenExecutor:
        raise RuntimeError("an ensemble worker process died") from None
    finally:
        if clean:  # every item is in: the idle workers end on their own, not waited for
            ex.shutdown(wait=False)
        else:  # an error or Ctrl-C: the workers still computing are stopped now
            stop.value = 1
            ex.shutdown(wait=True, cancel_futures=True)


# --------------------------------------------------------------------------- the ensemble

@dataclass(frozen=True)
class _Job:
    """What every seed of an ensemble shares (sent once to each worker).

    ``model`` None: the worker takes the design's model from what it holds (:func:`hold_model`)
    or from the on-disk model cache (:func:`~vmeter.model.cache.cached_model`, which the caller
    has just filled) instead of being sent the whole model (~23 MB of pickle).
    """

    design: Design
    duration_s: float
    flow_kg_s: float
    psd: tuple | None
    axis: str
    config: MeterConfig
    model: object = None

    def with_model(self) -> _Job:
        """The job with its model (when it has none: one this process holds already, else
        the on-disk cache's)."""
        if self.model is not None:
            return self
        from vmeter.model.cache import cached_model, entry_key

        model = _HELD_MODELS.get(entry_key("model", self.design))
        return dataclasses.replace(self, model=model or cached_model(self.design))


#: Models this process holds, by their model-cache key: the forkserver's (:data:`PRELOAD`),
#: which every worker forked from it shares instead of reading its own from disk.
_HELD_MODELS: dict = {}


def hold_model(model) -> None:
    """Keep ``model`` (a :class:`~vmeter.model.modal.ReducedModel`) in this process for the
    ensemble workers of its design: held by the forkserver, it is shared by every worker forked
    from it."""
    from vmeter.model.cache import entry_key

    _HELD_MODELS[entry_key("model", model.design)] = model


def _warm(job: _Job) -> None:
    """Build the meter's shared parts (model caches) and load the kernels a run of ``job``
    calls: its casing is handed over as a run's is (one axis,
    :meth:`~vmeter.instrument.simulation.PsdCasing.next_axes`)."""
    warm = VirtualMeter(job.design, job.config, model=job.model)
    casing = None
    if job.psd is not None:
        casing = PsdCasing(job.psd[0], job.psd[1], warm.fs_hz, axis=job.axis,
                           seed=0).next_axes(16)
    warm.process(casing, 0.0, n=16)


def _setup(job) -> _Job:
    if isinstance(job, bytes):  # (pickled once by the caller for all the workers)
        import pickle

        job = pickle.loads(job)
    return job.with_model()  # (the kernels: loaded in the forkserver, else by the first seed)


def _one(job: _Job, seed: int) -> RunSummary:
    cfg = dataclasses.replace(job.config, seed=seed)
    # the ensemble fills the cores with runs: none draws ahead on a thread of its own
    return simulate(job.design, job.duration_s, job.flow_kg_s, psd=job.psd, axis=job.axis,
                    seed=seed, config=cfg, model=job.model, progress=False, background=False)


def simulate_ensemble(design: Design, duration_s: float, flow_kg_s: float = 0.0, psd=None,
                      axis: str = "ay", seeds=(0, 1), workers: int | None = None,
                      config: MeterConfig | None = None, model=None,
                      pool: str = "auto", progress: bool | None = None) -> EnsembleSummary:
    """The same run over several seeds (sensor noise and casing excitation), on several cores.

    Each seed is an independent :func:`~vmeter.instrument.simulation.simulate`; the runs share
    one model and go to a pool of ``workers``.  Seed ``s`` gives the same numbers as
    ``simulate(..., seed=s)`` alone, whatever ``workers`` and ``pool`` are.

    Parameters
    ----------
    pool : {'auto', 'process', 'thread'}
        'process' (and 'auto'): ``workers`` processes (:func:`process_map`; no GIL is shared,
        so the Python part of each chunk and of each meter's set-up runs in parallel too).
        'thread': threads of this process (the kernels release the GIL, the Python part does
        not).  One worker runs the seeds in turn in this process.
    progress : bool, optional
        Show a progress bar over the seeds (default: when stderr is a terminal and the
        ensemble simulates 20 s or more).
    """
    import concurrent.futures

    if pool not in ("auto", "process", "thread"):
        raise ValueError(f"pool must be 'auto', 'process' or 'thread', got {pool!r}")
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise InputDataError("an ensemble needs at least one seed")
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise InputDataError(f"workers must be >= 1, got {workers}")
    for_workers = _Job(design=design, duration_s=float(duration_s), flow_kg_s=float(flow_kg_s),
                       psd=None if psd is None else (np.asarray(psd[0]), np.asarray(psd[1])),
                       axis=axis, config=config or MeterConfig(), model=model)
    job = for_workers.with_model()
    if model is None:
        from vmeter.frequency.design_check import check_design

        check_design(design, job.model)
    _warm(job)  # bad input fails here, once, before any worker starts (and before the clock)
    n_pool = min(workers, len(seeds))
    if progress is None:
        progress = sys.stderr.isatty() and len(seeds) * float(duration_s) >= 20
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(seeds), unit="seed", desc="ensemble", file=sys.stderr)
    lock = threading.Lock()

    def shown(n_done: int) -> None:
        if bar is not None:
            with lock:
                bar.update(n_done - bar.n)

    def counted(seed):  # this process or threads: each finished seed shown as it ends
        r = _one(job, seed)
        if bar is not None:
            with lock:
                bar.update(1)
        return r

    t0 = time.perf_counter()
    try:
        if n_pool == 1:
            res = [counted(s) for s in seeds]
        elif pool == "thread":
            with concurrent.futures.ThreadPoolExecutor(n_pool) as ex:
                res = list(ex.map(counted, seeds))
        else:
            if model is not None:  # pickled here once, not once per worker
                import pickle

                for_workers = pickle.dumps(for_workers, protocol=pickle.HIGHEST_PROTOCOL)
            res = process_map(_one, seeds, n_pool, setup=_setup, setup_args=(for_workers,),
                              on_done=shown)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    r0 = res[0]
    return EnsembleSummary(
        seeds=seeds, rms_error_kg_s=tuple(r.reading_rms_error_kg_s for r in res),
        dphi_rms_rad=tuple(r.dphi_rms_rad for r in res),
        reading_mean_kg_s=tuple(r.reading_mean_kg_s for r in res),
        flow_true_kg_s=r0.flow_true_kg_s, duration_s=float(duration_s), settle_s=r0.settle_s,
        sensitivity_rad_s_kg=r0.sensitivity_rad_s_kg, workers=n_pool, wall_s=wall,
        locked_fraction=tuple(r.locked_fraction for r in res),
    )


__all__ = ["EnsembleSummary", "START_METHOD", "hold_model", "process_map", "simulate_ensemble"]
