"""The same run over several seeds, on several cores (``vmeter run --seeds N``).

:func:`simulate_ensemble` gives each seed an independent
:func:`~vmeter.instrument.simulation.simulate` and spreads the seeds over the process pool of
:mod:`vmeter.instrument.pool`, whose workers are forked from a server that holds the default
design's model and the kernels (:data:`~vmeter.instrument.pool.PRELOAD`); each worker gets its
model (that one, else the on-disk model cache's) and takes the seeds one at a time, so a
worker slowed by the machine leaves more seeds to the others.  Ctrl-C and a failing seed stop
every worker, and a script that runs an ensemble must guard its top level with
``if __name__ == "__main__":``, as :mod:`vmeter.instrument.pool` says.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from vmeter.errors import InputDataError
from vmeter.instrument.meter import MeterConfig, RunSummary, VirtualMeter
from vmeter.instrument.pool import default_workers, process_map
from vmeter.instrument.simulation import PsdCasing, simulate
from vmeter.model.design import Design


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
        'process' (and 'auto'): ``workers`` processes
        (:func:`~vmeter.instrument.pool.process_map`; no GIL is shared, so the Python part of
        each chunk and of each meter's set-up runs in parallel too).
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
    n_pool = min(workers, len(seeds))
    if n_pool == 1 or pool == "thread":
        # the seeds run here: bad input fails now, once, and the kernels load before the clock
        _warm(job)
    # (on worker processes, each checks the input with its first seed, and the first failure
    # is raised as itself: this process then never loads a kernel)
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


__all__ = ["EnsembleSummary", "hold_model", "simulate_ensemble"]
