"""Whole runs of a virtual meter: casing excitation in, summary and sinks out.

:func:`run_meter` feeds a :class:`~vmeter.instrument.meter.VirtualMeter` chunk by chunk from a
casing-acceleration source, hands every block to the sinks (an MCAP recorder, a Rerun view, ...)
and keeps only the output-rate series in memory, so a long run's memory does not grow with its
length beyond 100 Hz × a few floats.  :func:`simulate` is the one-call form.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from dsp.generators import PsdNoise
from vmeter.errors import InputDataError
from vmeter.instrument.block import AXES, MeterBlock
from vmeter.instrument.meter import MeterConfig, RunSummary, VirtualMeter, settle_time_s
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


class Sink(Protocol):
    def write(self, block: MeterBlock) -> None: ...


class AccelSource(Protocol):
    """Gives the next ``n`` samples of casing acceleration, shape (n, 6)."""

    def next(self, n: int) -> np.ndarray | None: ...


class StillCasing:
    """No casing motion."""

    def next(self, n: int):
        return None


class PsdCasing:
    """Gaussian casing acceleration along one axis with a given PSD (seeded, streaming)."""

    def __init__(self, f_hz, psd, fs_hz: float, axis: str = "ay", seed: int = 0):
        if axis not in AXES:
            raise InputDataError(f"unknown axis {axis!r} (use one of {', '.join(AXES)})")
        try:
            self._gen = PsdNoise(f_hz, psd, fs_hz, seed=np.random.SeedSequence([seed, 1]))
        except ValueError as exc:
            raise InputDataError(f"PSD: {exc}") from None
        self._col = AXES.index(axis)

    def next(self, n: int) -> np.ndarray:
        a0 = np.zeros((n, 6))
        a0[:, self._col] = self._gen.generate(n)
        return a0


class SignalCasing:
    """A given 1-D signal on one axis, or given (N, 6) samples (e.g. a sweep or a recording)."""

    def __init__(self, a0: np.ndarray, axis: str | None = "ay"):
        a0 = np.asarray(a0, dtype=float)
        if a0.ndim == 1:
            full = np.zeros((a0.shape[0], 6))
            full[:, AXES.index(axis)] = a0
            a0 = full
        self._a0 = a0
        self._k = 0

    def __len__(self) -> int:
        return self._a0.shape[0]

    def next(self, n: int) -> np.ndarray:
        out = self._a0[self._k:self._k + n]
        self._k += n
        if out.shape[0] < n:
            out = np.vstack([out, np.zeros((n - out.shape[0], 6))])
        return out


class GeneratorCasing:
    """Any object with ``generate(n)`` (a :mod:`dsp.generators` generator) on one axis."""

    def __init__(self, gen, axis: str = "ay"):
        self._gen = gen
        self._col = AXES.index(axis)

    def next(self, n: int) -> np.ndarray:
        a0 = np.zeros((n, 6))
        a0[:, self._col] = self._gen.generate(n)
        return a0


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


def run_meter(meter: VirtualMeter, duration_s: float, *, flow_kg_s: float | Callable = 0.0,
              casing: AccelSource | None = None, sinks: tuple = (), chunk_s: float = 1.0,
              realtime: bool = False, progress: bool | None = None, settle_s: float | None = None,
              on_block: Callable[[MeterBlock], None] | None = None,
              fluid_changes: tuple[tuple[float, str], ...] = ()) -> RunResult:
    """Run ``meter`` for ``duration_s`` seconds of simulated time.

    Parameters
    ----------
    flow_kg_s : float or callable
        True mass flow: a constant, or ``f(t_s_array) -> flow array`` (steps, ramps).
    casing : AccelSource, optional
        Casing acceleration; default a still casing.
    sinks : tuple
        Objects with ``write(block)`` (e.g. :class:`vmeter.io.recording.Recorder`).
    chunk_s : float
        Simulated time per chunk.
    realtime : bool
        Pace the run to the wall clock.
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal and the run is long).
    fluid_changes : tuple of (t_s, fluid)
        Change the fluid at these times (e.g. ``((10.0, "water"),)``).
    """
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise InputDataError(f"duration must be > 0 s, got {duration_s}")
    casing = casing or StillCasing()
    fs = meter.fs_hz
    n_total = int(round(duration_s * fs))
    chunk = max(1, int(round(chunk_s * fs)))
    settle = settle_time_s(meter.design) if settle_s is None else settle_s
    changes = sorted(fluid_changes)
    if progress is None:
        progress = sys.stderr.isatty() and duration_s >= 20
    bar = None
    if progress:
        from tqdm import tqdm  # noqa: PLC0415

        bar = tqdm(total=round(duration_s, 3), unit="s", desc="virtual meter", file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s sim [{elapsed}<{remaining}]")
    parts = {k: [] for k in ("t", "r", "d", "f", "l", "fr", "a", "rho")}
    events = []
    lock_time = None
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    lag_s = float("nan")
    k = 0
    while k < n_total:
        n = min(chunk, n_total - k)
        t_s = k / fs
        while changes and changes[0][0] <= t_s + 1e-12:
            meter.set_fluid(changes.pop(0)[1])
        if changes:  # end the chunk at the next fluid change
            n = min(n, max(1, int(round(changes[0][0] * fs)) - k))
        a0 = casing.next(n)
        if callable(flow_kg_s):
            flow = np.asarray(flow_kg_s((meter.t_index + np.arange(n)) / fs), dtype=float)
        else:
            flow = float(flow_kg_s)
        block = meter.process(a0, flow, n=n)
        for s in sinks:
            s.write(block)
        if on_block is not None:
            on_block(block)
        t_out = block.out_t_ns() * 1e-9
        parts["t"].append(t_out)
        parts["r"].append(block.flow_reading_kg_s)
        parts["d"].append(block.dphi_rad)
        idx = np.minimum(((block.out_t_ns() - block.t0_ns) // block.dt_ns).astype(int), n - 1)
        parts["f"].append(block.flow_true_kg_s[idx])
        parts["l"].append(block.locked)
        parts["fr"].append(block.drive_freq_hz)
        parts["a"].append(np.abs(block.y_act))
        parts["rho"].append(block.density_kg_m3 if block.density_kg_m3 is not None
                            else np.full(block.n_out, np.nan))
        for e in block.events:
            events.append(e)
            if e.kind == "lock_acquired" and lock_time is None:
                lock_time = e.t_ns * 1e-9
        k += n
        if bar is not None:
            bar.update(n / fs)
        lag_s = (time.perf_counter() - wall0) - k / fs
        if realtime and lag_s < 0:
            time.sleep(-lag_s)
    wall = time.perf_counter() - wall0
    cpu_s = time.process_time() - cpu0
    if bar is not None:
        bar.close()
    cat = {key: (np.concatenate(v) if v else np.zeros(0)) for key, v in parts.items()}
    t = cat["t"]
    sel = t >= settle
    if not np.any(sel):
        sel = np.ones_like(t, dtype=bool)
    flow_true = cat["f"]
    ft_sel = flow_true[sel]
    if ft_sel.size and np.all(ft_sel == ft_sel[0]):
        ft = float(ft_sel[0])
    else:
        ft = float(np.mean(ft_sel)) if ft_sel.size else 0.0
    r = cat["r"][sel]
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
        realtime_lag_s=float(lag_s),
        cpu_s=float(cpu_s),
    )
    return RunResult(t_s=t, reading_kg_s=cat["r"], dphi_rad=cat["d"], flow_true_kg_s=flow_true,
                     locked=cat["l"], drive_freq_hz=cat["fr"], y_act_abs_m=cat["a"],
                     summary=summary, events=events, density_kg_m3=cat["rho"])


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
