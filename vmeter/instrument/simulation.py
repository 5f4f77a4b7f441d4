"""Whole runs of a virtual meter: casing excitation in, summary and sinks out.

:func:`run_meter` feeds a :class:`~vmeter.instrument.meter.VirtualMeter` chunk by chunk from a
casing-acceleration source, hands every block to the sinks (an MCAP recorder, a Rerun view, ...)
and keeps only the output-rate series in memory, so a long run's memory does not grow with its
length beyond 100 Hz × a few floats.  :func:`simulate` is the one-call form.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from vmeter.errors import InputDataError, check_duration_s
from vmeter.instrument.block import AXES, AxisChunk, MeterBlock
from vmeter.instrument.meter import MeterConfig, RunSummary, VirtualMeter, settle_time_s
from vmeter.instrument.pool import default_workers
from vmeter.model.design import Design


@dataclass(frozen=True)
class TimedRunSummary(RunSummary):
    """:class:`RunSummary` plus how the run kept up with the wall clock.

    Attributes
    ----------
    realtime_lag_s : float
        Wall time since the start minus simulated time, when the last chunk had been handed to
        the sinks: > 0 means the run was that far behind the wall clock (meaningful with
        ``realtime``; without it the run is far ahead and this is very negative).
    cpu_s : float
        CPU time of this process (all threads) during the run, seconds.
    """

    realtime_lag_s: float = float("nan")
    cpu_s: float = float("nan")


class AccelSource(Protocol):
    """Gives the next ``n`` samples of casing acceleration, shape (n, 6).

    A source that knows which axes move may also have ``next_axes(n)``, the same samples as an
    :class:`~vmeter.instrument.block.AxisChunk`; :func:`run_meter` then uses that.
    """

    def next(self, n: int) -> np.ndarray | None:
        """The next ``n`` samples, shape (n, 6), or None for a still casing."""


class StillCasing:
    """No casing motion."""

    def next(self, n: int):
        """None: no motion."""
        return None


class PsdCasing:
    """Gaussian casing acceleration along one axis with a given PSD (seeded, streaming)."""

    #: Worth drawing ahead on a background thread (see :func:`run_meter`'s ``background``).
    draw_ahead = True

    def __init__(self, f_hz, psd, fs_hz: float, axis: str = "ay", seed: int = 0):
        if axis not in AXES:
            raise InputDataError(f"unknown axis {axis!r} (use one of {', '.join(AXES)})")
        from dsp.generators import PsdNoise  # scipy.fft: only when the casing is shaken

        try:
            self._gen = PsdNoise(f_hz, psd, fs_hz, seed=np.random.SeedSequence([seed, 1]))
        except ValueError as exc:
            raise InputDataError(f"PSD: {exc}") from None
        self._col = AXES.index(axis)

    def next(self, n: int) -> np.ndarray:
        """The next ``n`` samples, shape (n, 6), m/s², nonzero on the chosen axis only."""
        return self.next_axes(n).full()

    def next_axes(self, n: int) -> AxisChunk:
        """The next ``n`` samples of the chosen axis alone (the same numbers as :meth:`next`)."""
        v = np.empty((n, 1))
        self._gen.generate(n, out=v[:, 0])
        return AxisChunk((self._col,), v)


class SignalCasing:
    """A given 1-D signal on one axis, or given (N, 6) samples (e.g. a sweep or a recording)."""

    def __init__(self, a0: np.ndarray, axis: str | None = "ay"):
        a0 = np.asarray(a0, dtype=float)
        self._col = None
        if a0.ndim == 1:  # one axis: kept as one column (next_axes hands it over uncopied)
            if axis not in AXES:
                raise InputDataError(f"unknown axis {axis!r} (use one of {', '.join(AXES)})")
            self._col = AXES.index(axis)
            a0 = np.ascontiguousarray(a0).reshape(-1, 1)
        self._a0 = a0
        self._k = 0

    def __len__(self) -> int:
        return self._a0.shape[0]

    def _take(self, n: int) -> np.ndarray:
        out = self._a0[self._k:self._k + n]
        self._k += n
        if out.shape[0] < n:
            out = np.vstack([out, np.zeros((n - out.shape[0], out.shape[1]))])
        return out

    def next(self, n: int) -> np.ndarray:
        """The next ``n`` samples, shape (n, 6); zeros once the signal has run out."""
        out = self._take(n)
        return out if self._col is None else AxisChunk((self._col,), out).full()

    def next_axes(self, n: int) -> AxisChunk | np.ndarray:
        """The next ``n`` samples: a one-axis signal as an
        :class:`~vmeter.instrument.block.AxisChunk`, (n, 6) samples as they are."""
        out = self._take(n)
        return out if self._col is None else AxisChunk((self._col,), out)


@dataclass
class RunResult:
    """Output-rate series of a run and its summary."""

    t_s: np.ndarray
    reading_kg_s: np.ndarray
    dphi_rad: np.ndarray
    flow_true_kg_s: np.ndarray
    locked: np.ndarray
    drive_freq_hz: np.ndarray
    y_act_abs_m: np.ndarray
    summary: RunSummary
    events: list
    density_kg_m3: np.ndarray | None = None
    #: Per reading sample: taken with the drive locked (:attr:`MeterBlock.reading_valid`).
    reading_valid: np.ndarray | None = None


def _chunk_plan(n_total: int, chunk: int, fs: float, change_s: list[float]) -> list[int]:
    """Chunk lengths of a run: ``chunk`` samples, each ended at the next fluid change (which
    :func:`run_meter`'s loop applies at the first chunk starting at or after it)."""
    plan, k, i = [], 0, 0
    while k < n_total:
        n = min(chunk, n_total - k)
        while i < len(change_s) and change_s[i] <= k / fs + 1e-12:
            i += 1
        if i < len(change_s):
            n = min(n, max(1, int(round(change_s[i] * fs)) - k))
        plan.append(n)
        k += n
    return plan


class _DrawAhead:
    """``draw(n)`` (a casing source's ``next_axes`` or ``next``) for the chunks of a plan, each
    drawn on ``executor`` while the one before runs (the same calls in the same order: the
    same numbers)."""

    def __init__(self, draw, plan: list[int], executor):
        self._draw, self._plan, self._ex = draw, plan, executor
        self._i = 0
        self._future = executor.submit(draw, plan[0]) if plan else None

    def next(self, n: int):
        """The next chunk of the plan (``n`` samples, drawn ahead); the one after it is
        started."""
        out = self._future.result()
        self._i += 1
        self._future = (self._ex.submit(self._draw, self._plan[self._i])
                        if self._i < len(self._plan) else None)
        return out

    def close(self) -> None:
        """Drop a draw not started; wait for one still running."""
        if self._future is not None and not self._future.cancel():
            self._future.exception()


def _draw(casing):
    """How to take a chunk from a casing source: its ``next_axes`` when it has one (the moving
    axes alone: see :class:`~vmeter.instrument.block.AxisChunk`), else ``next``."""
    return getattr(casing, "next_axes", casing.next)


def run_meter(meter: VirtualMeter, duration_s: float, *, flow_kg_s: float | Callable = 0.0,
              casing: AccelSource | None = None, sinks: tuple = (), chunk_s: float | None = None,
              realtime: bool = False, progress: bool | None = None, settle_s: float | None = None,
              on_block: Callable[[MeterBlock], None] | None = None,
              fluid_changes: tuple[tuple[float, str], ...] = (),
              background: bool | None = None) -> RunResult:
    """Run ``meter`` for ``duration_s`` seconds of simulated time.

    Parameters
    ----------
    flow_kg_s : float or callable
        True mass flow: a constant, or ``f(t_s_array) -> flow array`` (steps, ramps).
    casing : AccelSource, optional
        Casing acceleration; default a still casing.
    sinks : tuple
        Objects with ``write(block)`` (e.g. :class:`vmeter.io.Recorder`).
    chunk_s : float, optional
        Simulated time per chunk.  Default: 1 s with ``realtime`` (the pace's granularity),
        else 4 s (a chunk has a fixed cost of a few tenths of a millisecond across the two
        threads: 4 s chunks made 60 s runs 5-15 % faster than 2 s ones, for ~5 MB more peak
        memory; any split gives the same numbers).
    realtime : bool
        Pace the run to the wall clock.
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal and the run is long).
    fluid_changes : tuple of (t_s, fluid)
        Change the fluid at these times (e.g. ``((10.0, "water"),)``).
    background : bool, optional
        Use one background thread beside this one: it draws the next chunk's sensor noise and
        PSD casing excitation, and runs each chunk's demodulation (with compensation and
        density) while the next chunk's plant runs here (the kernels release the GIL).
        Default: when this process may use two or more cores, the run is not paced
        (``realtime``) and no sink runs a thread of its own (``runs_a_thread``: a recorder's
        writer, which then gets the second core: on 2 cores a recorded run is faster that way
        than with both).  Ensembles, which fill the cores with runs, turn it
        off.  The numbers are the same either way.
    """
    check_duration_s(duration_s)
    casing = casing or StillCasing()
    fs = meter.fs_hz
    n_total = int(round(duration_s * fs))
    if chunk_s is None:
        chunk_s = 1.0 if realtime else 4.0
    chunk = max(1, int(round(chunk_s * fs)))
    settle = settle_time_s(meter.design) if settle_s is None else settle_s
    changes = sorted(fluid_changes)
    if background is None:  # (a paced run has time to spare: it keeps its blocks prompt)
        background = (default_workers() >= 2 and not realtime
                      and not any(getattr(s, "runs_a_thread", False) for s in sinks))
    plan = _chunk_plan(n_total, chunk, fs, [t for t, _ in changes])
    executor = None
    if background:
        import concurrent.futures

        executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="vmeter-ahead")
        meter.background(executor)
        if getattr(casing, "draw_ahead", False):
            casing = _DrawAhead(_draw(casing), plan, executor)
    if plan and (not changes or changes[0][0] > 0):
        # the first chunk's noise drawn behind its casing chunk on the executor, while the
        # plant is discretised for the run's flow here
        meter.prepare(plan[0], None if callable(flow_kg_s) else float(flow_kg_s))
    try:
        return _run_chunks(meter, duration_s, plan, fs, flow_kg_s, casing, sinks, realtime,
                           progress, settle, on_block, changes, executor)
    finally:
        if executor is not None:
            meter.background(None)
            if isinstance(casing, _DrawAhead):
                casing.close()
            executor.shutdown(wait=True)


def _run_chunks(meter, duration_s, plan, fs, flow_kg_s, casing, sinks, realtime, progress,
                settle, on_block, changes, executor=None) -> RunResult:
    """The chunk loop of :func:`run_meter` and the run's summary.

    With an ``executor`` a chunk's second half (:meth:`VirtualMeter.finish`: compensation,
    demodulation, density, the block) runs on it while the next chunk's plant runs here; the
    blocks reach the sinks one chunk later, in order."""
    if progress is None:
        progress = sys.stderr.isatty() and duration_s >= 20
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(duration_s, 3), unit="s", desc="virtual meter", file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s sim [{elapsed}<{remaining}]")
    parts = {k: [] for k in ("t", "r", "d", "f", "l", "fr", "a", "rho", "v")}
    events = []
    lock_time = None
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    lag_s = float("nan")
    k = 0
    done = 0  # samples whose blocks have reached the sinks

    def emit(block):
        nonlocal lock_time, done, lag_s
        n = block.n_samples
        for s in sinks:
            s.write(block)
        if on_block is not None:
            on_block(block)
        t_out_ns = block.out_t_ns()
        parts["t"].append(t_out_ns * 1e-9)
        parts["r"].append(block.flow_reading_kg_s)
        parts["d"].append(block.dphi_rad)
        idx = np.minimum(((t_out_ns - block.t0_ns) // block.dt_ns).astype(int), n - 1)
        parts["f"].append(block.flow_true_kg_s[idx])
        parts["l"].append(block.locked)
        parts["v"].append(block.valid_readings())
        parts["fr"].append(block.drive_freq_hz)
        parts["a"].append(np.abs(block.y_act))
        parts["rho"].append(block.density_kg_m3 if block.density_kg_m3 is not None
                            else np.full(block.n_out, np.nan))
        for e in block.events:
            events.append(e)
            if e.kind == "lock_acquired" and lock_time is None:
                lock_time = e.t_ns * 1e-9
        done += n
        if bar is not None:
            bar.update(n / fs)
        lag_s = (time.perf_counter() - wall0) - done / fs
        if realtime and lag_s < 0:
            time.sleep(-lag_s)

    pending = None  # the previous chunk's second half, running on the executor
    draw = _draw(casing)
    try:
        for n in plan:
            t_s = k / fs
            if changes and changes[0][0] <= t_s + 1e-12 and pending is not None:
                emit(pending.result())  # the old fluid's chunk finished before the change
                pending = None
            while changes and changes[0][0] <= t_s + 1e-12:
                meter.set_fluid(changes.pop(0)[1])
            a0 = draw(n)
            if callable(flow_kg_s):
                flow = np.asarray(flow_kg_s((meter.t_index + np.arange(n)) / fs), dtype=float)
            else:
                flow = float(flow_kg_s)
            if executor is None:
                emit(meter.process(a0, flow, n=n))
            else:
                part = meter.start(a0, flow, n=n)  # this chunk's plant, while the last one ends
                if pending is not None:
                    emit(pending.result())
                pending = executor.submit(meter.finish, part)
            k += n
        if pending is not None:
            emit(pending.result())
            pending = None
    finally:
        if pending is not None:  # an error: let the running half end before the meter is left
            pending.cancel() or pending.exception()
    wall = time.perf_counter() - wall0
    cpu_s = time.process_time() - cpu0
    if bar is not None:
        bar.close()
    cat = {key: (np.concatenate(v) if v else np.zeros(0)) for key, v in parts.items()}
    t = cat["t"]
    sel = t >= settle
    if not np.any(sel):  # a run shorter than the settling: statistics from its start (say so)
        sel = np.ones_like(t, dtype=bool)
        settle = 0.0
    flow_true = cat["f"]
    ft_sel = flow_true[sel]
    if ft_sel.size and np.all(ft_sel == ft_sel[0]):
        ft = float(ft_sel[0])
    else:
        ft = float(np.mean(ft_sel)) if ft_sel.size else 0.0
    r = cat["r"][sel]
    valid = cat["v"][sel].astype(bool)
    locked_fraction = float(np.mean(valid)) if valid.size else 0.0
    if not np.any(valid):  # the drive never locked: no reading to make statistics of
        r = r[:0]
    summary = TimedRunSummary(
        flow_true_kg_s=ft,
        reading_mean_kg_s=float(np.mean(r)) if r.size else float("nan"),
        reading_rms_error_kg_s=float(np.sqrt(np.mean((r - flow_true[sel]) ** 2))) if r.size else float("nan"),
        dphi_rms_rad=float(np.std(cat["d"][sel])) if r.size else float("nan"),
        lock_time_s=lock_time,
        saturated_samples=int(getattr(meter, "saturated_samples", 0)),
        realtime_factor=float(duration_s / wall) if wall > 0 else float("inf"),
        duration_s=float(duration_s),
        settle_s=float(settle),
        sensitivity_rad_s_kg=float(meter.sensitivity_rad_s_kg),
        density_reading_kg_m3=float(np.mean(cat["rho"][sel])) if r.size else float("nan"),
        locked_fraction=locked_fraction,
        realtime_lag_s=float(lag_s),
        cpu_s=float(cpu_s),
    )
    return RunResult(t_s=t, reading_kg_s=cat["r"], dphi_rad=cat["d"], flow_true_kg_s=flow_true,
                     locked=cat["l"], drive_freq_hz=cat["fr"], y_act_abs_m=cat["a"],
                     summary=summary, events=events, density_kg_m3=cat["rho"],
                     reading_valid=cat["v"].astype(bool))


def simulate(design: Design, duration_s: float, flow_kg_s: float = 0.0, psd=None,
             axis: str = "ay", seed: int = 0, config: MeterConfig | None = None,
             model=None, **kwargs) -> RunSummary:
    """Run a fresh virtual meter of ``design`` and return its summary.

    ``psd`` is ``(f_hz, psd)`` of a random casing acceleration along ``axis`` (Eq 16's input).
    """
    cfg = config or MeterConfig(seed=seed)
    meter = VirtualMeter(design, cfg, model=model)
    casing = None
    if psd is not None:
        casing = PsdCasing(psd[0], psd[1], meter.fs_hz, axis=axis, seed=seed)
    return run_meter(meter, duration_s, flow_kg_s=flow_kg_s, casing=casing, **kwargs).summary

