"""Benchmark of MCAP recording: write and read throughput on synthetic meter blocks.

Usage: ``.venv/bin/python tools/bench_recording.py [--block-samples N] [--seconds S]``

A *sample* is one full-rate instant: s1, s2, the actuator moment, six casing-acceleration axes and
the true flow (10 float64 values), plus the output-rate streams that go with it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dsp.jit import njit
from vmeter.instrument.block import synthetic_blocks
from vmeter.io import Recorder, open_recording
from vmeter.io.schema import STREAMS


class RawSink:
    """The floor of any full-rate recording, for comparison with :class:`Recorder`: a sink
    whose own thread writes only the four full-rate streams that carry information in a shaken
    run (s1, s2, M_act and the first moving casing axis), as raw float64, with no container,
    framing, index, checksum or compression, and nothing of the output-rate streams.  The
    file cannot be read back as a recording; it is the bytes a complete recording would have
    to write at the least.

    With ``O_DIRECT`` (where the file system takes it) the operating system copies nothing:
    the disk reads the bytes from a page-aligned buffer, and the one copy is numpy's into it.
    Otherwise the writes go through the page cache (``direct`` in :attr:`mode` tells which).
    ``runs_a_thread`` is false, so a run keeps its own background thread beside this one
    (cheaper here than giving this thread the second core).
    """

    runs_a_thread = False
    _ALIGN = 4096

    def __init__(self, path, direct: bool = True):
        import mmap
        import os
        import queue
        import threading

        self._os = os
        self._fd = None
        if direct and hasattr(os, "O_DIRECT"):
            try:
                self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_DIRECT)
            except OSError:
                self._fd = None
        self.mode = "direct" if self._fd is not None else "page cache"
        if self._fd is None:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        self._buf = mmap.mmap(-1, 1 << 20)  # page-aligned; grown on demand
        self._q: queue.Queue = queue.Queue(maxsize=16)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def write(self, block) -> None:
        self._q.put(block)

    def close(self) -> None:
        self._q.put(None)
        self._thread.join()
        self._os.close(self._fd)
        if self._error is not None:
            raise self._error

    def _loop(self) -> None:
        import mmap

        while True:
            b = self._q.get()
            if b is None:
                return
            if self._error is not None:
                continue
            try:
                cols = [b.s1_m, b.s2_m, b.m_act_nm]
                c = b.casing_chunk()
                if len(c.axes):
                    cols.append(c.values[:, 0])
                need = sum(8 * a.shape[0] for a in cols)
                size = -(-need // self._ALIGN) * self._ALIGN
                if size > len(self._buf):
                    self._buf = mmap.mmap(-1, size)
                flat = np.frombuffer(self._buf, np.uint8)
                off = 0
                for a in cols:
                    flat[off:off + 8 * a.shape[0]].view("<f8")[:] = a
                    off += 8 * a.shape[0]
                self._os.write(self._fd, memoryview(self._buf)[:size])
            except BaseException as exc:  # noqa: BLE001 - raised by close
                self._error = exc


def bench_read_write(data_s: float = 2.0, block_samples: int = 1000, fs_hz: float = 10_000.0,
                     repeats: int = 3, folder=None) -> dict:
    """Median write and read throughput, full-rate samples per second of wall clock.

    Parameters
    ----------
    data_s : float
        Seconds of data per run (at ``fs_hz``).
    block_samples : int
        Full-rate samples per meter block (one message per topic per block).
    repeats : int
        Runs; medians are reported.
    folder : path-like, optional
        Where the temporary recording goes (default: a temporary folder).

    Returns
    -------
    dict
        ``write_samples_per_s``, ``read_samples_per_s`` (medians, wall clock; writing includes
        ``close``), ``write_values_per_s``/``read_values_per_s`` (float64 values of the
        full-rate streams), ``*_per_cpu_s`` (per second of process CPU time, all threads: less
        sensitive to a busy machine), ``bytes_per_sample``, ``samples`` and the parameters.
    """
    n_blocks = max(1, int(round(data_s * fs_hz / block_samples)))
    blocks = synthetic_blocks(n_blocks=n_blocks, n=block_samples, fs_hz=fs_hz,
                              decim=min(100, block_samples))
    n_samples = n_blocks * block_samples
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        path = Path(tmp) / "bench.mcap"
        w_times, r_times, w_cpu, r_cpu = [], [], [], []
        for _ in range(repeats):
            c = time.process_time()
            t = time.perf_counter()
            with Recorder(path, config={"bench": True}, design_toml="", seed=0, force=True,
                          flush_interval_s=0.5) as rec:
                for b in blocks:
                    rec.write(b)
            w_times.append(time.perf_counter() - t)
            w_cpu.append(time.process_time() - c)
            c = time.process_time()
            t = time.perf_counter()
            r = open_recording(path)
            got = 0
            for s in STREAMS:
                got = max(got, r.stream(s)["t_ns"].size)
            r_times.append(time.perf_counter() - t)
            r_cpu.append(time.process_time() - c)
            assert got == n_samples
        size = path.stat().st_size
    w = statistics.median(w_times)
    r = statistics.median(r_times)
    return {
        "write_samples_per_s": n_samples / w,
        "write_samples_per_s_min": n_samples / max(w_times),
        "write_samples_per_s_max": n_samples / min(w_times),
        "read_samples_per_s": n_samples / r,
        "read_samples_per_s_min": n_samples / max(r_times),
        "read_samples_per_s_max": n_samples / min(r_times),
        "write_values_per_s": 10 * n_samples / w,
        "read_values_per_s": 10 * n_samples / r,
        "write_samples_per_cpu_s": n_samples / statistics.median(w_cpu),
        "read_samples_per_cpu_s": n_samples / statistics.median(r_cpu),
        "bytes_per_sample": size / n_samples,
        "samples": n_samples,
        "block_samples": block_samples,
        "repeats": repeats,
    }


@njit(cache=True)
def _modal_steps(state, lam, b, u, c, y):  # pragma: no cover - numba
    """Stand-in meter work: a complex-diagonal modal plant, 2 inputs, 2 outputs, per sample."""
    for k in range(u.shape[0]):
        acc0 = 0.0
        acc1 = 0.0
        for i in range(state.shape[0]):
            state[i] = lam[i] * state[i] + b[i, 0] * u[k, 0] + b[i, 1] * u[k, 1]
            acc0 += (c[0, i] * state[i]).real
            acc1 += (c[1, i] * state[i]).real
        y[k, 0] = acc0
        y[k, 1] = acc1


def bench_meter_slowdown(data_s: float = 2.0, block_samples: int = 1000, n_modes: int = 12,
                         repeats: int = 5, folder=None) -> dict:
    """Slowdown of a stand-in meter loop (12-mode modal plant per sample, numba) by recording.

    Runs without and with a recorder alternate (``repeats`` pairs); each pair gives one ratio.

    Returns
    -------
    dict
        ``meter_samples_per_s`` (median, no recording), ``recorded_samples_per_s``,
        ``slowdown`` (median of the pairs' wall-clock ratios - 1) with ``slowdown_min`` /
        ``slowdown_max``, and ``cpu_extra`` (median of the pairs' process-CPU ratios - 1, all
        threads: what recording costs when no core is free) with its min and max.
    """
    fs_hz = 10_000.0
    n_blocks = max(1, int(round(data_s * fs_hz / block_samples)))
    blocks = synthetic_blocks(n_blocks=n_blocks, n=block_samples, fs_hz=fs_hz,
                              decim=min(100, block_samples), n_modes=n_modes)
    rng = np.random.default_rng(0)
    lam = np.exp((-0.01 + 1j * rng.uniform(0.01, 0.5, n_modes)))
    bmat = rng.standard_normal((n_modes, 2)) + 0j
    cmat = rng.standard_normal((2, n_modes)) + 0j
    state = np.zeros(n_modes, np.complex128)
    y = np.empty((block_samples, 2))
    u = [np.column_stack([b.m_act_nm, b.a0[:, 0]]) for b in blocks]
    _modal_steps(state, lam, bmat, u[0], cmat, y)  # compile / load cache

    def run(rec):
        c = time.process_time()
        t = time.perf_counter()
        for b, ub in zip(blocks, u):
            _modal_steps(state, lam, bmat, ub, cmat, y)
            if rec is not None:
                rec.write(b)
        if rec is not None:
            rec.close()
        return time.perf_counter() - t, time.process_time() - c

    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        path = Path(tmp) / "bench.mcap"
        bare, recorded = [], []
        for _ in range(repeats):
            bare.append(run(None))
            recorded.append(run(Recorder(path, config={}, design_toml="", seed=0, force=True)))
    wall = [r[0] / b[0] - 1.0 for b, r in zip(bare, recorded)]
    cpu = [r[1] / b[1] - 1.0 for b, r in zip(bare, recorded)]
    n = n_blocks * block_samples
    return {"meter_samples_per_s": n / statistics.median(b[0] for b in bare),
            "recorded_samples_per_s": n / statistics.median(r[0] for r in recorded),
            "slowdown": statistics.median(wall), "slowdown_min": min(wall),
            "slowdown_max": max(wall), "cpu_extra": statistics.median(cpu),
            "cpu_extra_min": min(cpu), "cpu_extra_max": max(cpu),
            "block_samples": block_samples, "repeats": repeats}


def bench_real_meter_cost(data_s: float = 60.0, repeats: int = 5, folder=None) -> dict:
    """What full-rate recording costs a real run: the default design's meter, shaken by a flat
    floor PSD (pregenerated, handed over by its moving axis), with and without a :class:`Recorder`, alternating.

    Returns
    -------
    dict
        ``slowdown`` (median wall-clock ratio - 1 of the pairs, with min and max),
        ``cpu_extra`` (median process-CPU ratio - 1, all threads, with min and max) and
        ``realtime_factor`` (median, no recording).
    """
    from vmeter.frequency import transfer
    from vmeter.instrument import MeterConfig, VirtualMeter, run_meter
    from vmeter.instrument.simulation import PsdCasing, SignalCasing
    from vmeter.model import build_model, default_design

    d = default_design()
    model = build_model(d)
    f, p = transfer.flat_psd(0.1492)

    def run(path):
        meter = VirtualMeter(d, MeterConfig(seed=1), model=model)
        whole = PsdCasing(f, p, meter.fs_hz, seed=1).next_axes(int(round(data_s * meter.fs_hz)))
        casing = SignalCasing(whole.values[:, 0], axis="ay")  # by its moving axis, as PsdCasing
        rec = None if path is None else Recorder(path, config={"bench": True},
                                                 design_toml=d.to_toml(), seed=1, force=True)
        c = time.process_time()
        t = time.perf_counter()
        run_meter(meter, data_s, flow_kg_s=1e-4, casing=casing,
                  sinks=() if rec is None else (rec,), progress=False)
        if rec is not None:
            rec.close()
        return time.perf_counter() - t, time.process_time() - c

    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        path = Path(tmp) / "bench.mcap"
        run(None), run(path)  # compile / warm up
        bare, recorded = [], []
        for _ in range(repeats):
            bare.append(run(None))
            recorded.append(run(path))
    wall = [r[0] / b[0] - 1.0 for b, r in zip(bare, recorded)]
    cpu = [r[1] / b[1] - 1.0 for b, r in zip(bare, recorded)]
    return {"slowdown": statistics.median(wall), "slowdown_min": min(wall),
            "slowdown_max": max(wall), "cpu_extra": statistics.median(cpu),
            "cpu_extra_min": min(cpu), "cpu_extra_max": max(cpu),
            "realtime_factor": data_s / statistics.median(b[0] for b in bare),
            "data_s": data_s, "repeats": repeats}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="data seconds per run")
    ap.add_argument("--block-samples", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--real-seconds", type=float, default=60.0,
                    help="data seconds per run of the real-meter recording cost")
    args = ap.parse_args()
    for n in args.block_samples:
        print(json.dumps(bench_read_write(args.seconds, n, repeats=args.repeats)))
        print(json.dumps(bench_meter_slowdown(args.seconds, n, repeats=args.repeats)))
    print(json.dumps({"real_meter": bench_real_meter_cost(args.real_seconds, args.repeats)}))


if __name__ == "__main__":
    main()
