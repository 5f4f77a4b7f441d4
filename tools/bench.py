"""vmeter benchmarks, measured side by side in one run (``tools/bench [--json] [--quick]``).

The machine is shared and noisy: every comparison times both sides interleaved, several times,
and reports medians and their ratio.  Nothing here asserts a time; the targets are printed beside
the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))


def _interleaved(fns: dict, repeats: int) -> dict:
    """Median time of each function, run in turn ``repeats`` times.  A function that returns a
    float reports its own time (set-up outside its clock)."""
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            r = fn()
            times[k].append(r if isinstance(r, float) else time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}


def bench_plant(seconds: float = 2.0, repeats: int = 5) -> dict:
    """Plant kernel vs scipy.signal.dlsim on the same open-loop input (12 modes, 10 kHz)."""
    import scipy.signal

    from vmeter.instrument.plant import DiscretePlant
    from vmeter.model import build_model, default_design

    d = default_design()
    m = build_model(d)
    fs = d.electronics.fs_hz
    n = int(seconds * fs)
    rng = np.random.default_rng(0)
    u = rng.standard_normal((n, 7)) * np.array([1e-6, 0.1, 0.1, 0.1, 1, 1, 1])
    ss = m.state_space(1e-4)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / fs, "zoh")
    plant = DiscretePlant(m, fs)
    plant.set_flow(1e-4)
    plant.run_open_loop(u[:100])  # compile / load cache
    n_ref = min(n, int(0.5 * fs))  # dlsim is slow: time a shorter run, compare per sample
    t = _interleaved({
        "kernel": lambda: plant.run_open_loop(u),
        "dlsim": lambda: scipy.signal.dlsim((Ad, Bd, Cd, Dd, 1 / fs), u[:n_ref]),
    }, repeats)
    k_ns = t["kernel"] / n * 1e9
    r_ns = t["dlsim"] / n_ref * 1e9
    return {"plant_kernel_ns_per_sample": k_ns, "dlsim_ns_per_sample": r_ns,
            "plant_speedup_vs_dlsim": r_ns / k_ns}


_MODEL = {}


def _meter_run(seconds, record_path=None, psd_rms=0.1492, pregenerate=True):
    """Wall time of a whole run (meter and casing source built before the clock starts).

    With ``pregenerate`` the casing acceleration is generated before the clock starts (the meter
    alone is timed); otherwise the PSD-shaped noise generator runs inside the timed loop.
    """
    from vmeter import analysis
    from vmeter.instrument import MeterConfig, VirtualMeter, run_meter
    from vmeter.instrument.run import PsdCasing, SignalCasing
    from vmeter.model import build_model, default_design

    d = default_design()
    if "m" not in _MODEL:
        _MODEL["m"] = build_model(d)
    meter = VirtualMeter(d, MeterConfig(seed=1), model=_MODEL["m"])
    casing = None
    if psd_rms:
        f, p = analysis.flat_psd(psd_rms)
        casing = PsdCasing(f, p, meter.fs_hz, seed=1)
        if pregenerate:
            casing = SignalCasing(casing.next(int(round(seconds * meter.fs_hz))))
    sinks = ()
    rec = None
    if record_path is not None:
        from vmeter.io import Recorder

        rec = Recorder(record_path, config={"bench": True}, design_toml=d.to_toml(), seed=1,
                       force=True)
        sinks = (rec,)
    t = time.perf_counter()
    run_meter(meter, seconds, flow_kg_s=1e-4, casing=casing, sinks=sinks, progress=False)
    if rec is not None:
        rec.close()
    return time.perf_counter() - t


def bench_read(seconds: float = 60.0, repeats: int = 5) -> dict:
    """Reading back a real recording of the meter (every topic), full-rate samples per second."""
    from vmeter.io import open_recording

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "read.mcap"
        _meter_run(seconds, path)

        def read():
            rec = open_recording(path)
            n = 0
            for name in ("sensors", "drive", "accel", "flow_true", "drive_status", "demod",
                         "reading", "modal"):
                d = rec.stream(name)
                if name == "sensors":
                    n = d["s1_m"].shape[0]
            return n

        n = read()
        t = _interleaved({"read": read}, repeats)["read"]
        size = path.stat().st_size
    return {"read_samples_per_s_real": n / t, "read_mb_per_s_real": size / t / 1e6,
            "read_file_mb": size / 1e6}


def bench_meter(seconds: float = 60.0, repeats: int = 5) -> dict:
    """Whole meter (plant + drive + sensors + casing excitation + demodulation), one process."""
    _meter_run(1.0)  # compile / load caches
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        _meter_run(1.0, path)
        t = _interleaved({
            "still": lambda: _meter_run(seconds, psd_rms=0.0),
            "shaken": lambda: _meter_run(seconds),
            "shaken_generated": lambda: _meter_run(seconds, pregenerate=False),
            "shaken_recorded": lambda: _meter_run(seconds, path),
        }, repeats)
        size = path.stat().st_size
    return {
        "meter_realtime_factor": seconds / t["shaken"],
        "meter_realtime_factor_still_casing": seconds / t["still"],
        "meter_realtime_factor_with_psd_generator": seconds / t["shaken_generated"],
        "meter_realtime_factor_recording": seconds / t["shaken_recorded"],
        "recording_slowdown": t["shaken_recorded"] / t["shaken"] - 1.0,
        "recording_mb_per_s_of_data": size / seconds / 1e6,
    }


# VmHWM (peak RSS of this process image) resets at exec; ru_maxrss does not, and a child forked
# from a large parent would report the parent's size.
_RSS_SNIPPET = """
import sys
sys.path.insert(0, {tools!r})
from bench import _meter_run
_meter_run({seconds}, pregenerate=False)
with open("/proc/self/status") as f:
    kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
print(kb / 1024)
"""


def bench_rss(durations=(60.0, 600.0)) -> dict:
    """Peak RSS of whole runs in fresh processes (chunked: must not grow with the duration)."""
    out = {}
    for s in durations:
        code = _RSS_SNIPPET.format(tools=str(ROOT / "tools"), seconds=s)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
        out[f"peak_rss_mb_{int(s)}s"] = float(r.stdout.strip().splitlines()[-1])
    return out


def bench_cold_start() -> dict:
    """A fresh process building and running a meter: with the numba cache warm, and cold."""
    code = ("import time; t=time.perf_counter(); import sys; sys.path.insert(0, %r); "
            "from bench import _meter_run; _meter_run(0.5); print(time.perf_counter()-t)"
            % str(ROOT / "tools"))
    warm = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                check=True).stdout.split()[-1])
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
        cold = float(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                    text=True, check=True, env=env).stdout.split()[-1])
    return {"cold_start_s": cold, "warm_start_s": warm}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tools/bench", description=__doc__)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    ap.add_argument("--skip-study", action="store_true", help="skip the Dask study benchmark")
    args = ap.parse_args(argv)
    q = args.quick
    rep = 3 if q else 5
    res: dict = {"machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}}

    def step(name, fn):
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        t = time.perf_counter()
        res.update(fn())
        print(f"[bench] {name} done in {time.perf_counter() - t:.1f} s", file=sys.stderr)

    from bench_model import bench_model

    step("model", lambda: bench_model())
    step("plant", lambda: bench_plant(1.0 if q else 2.0, rep))
    from bench_dsp import bench_demod

    step("demod", lambda: {f"demod_{k}" if not k.startswith("demod") else k: v
                           for k, v in bench_demod(20.0 if q else 60.0, repeats=rep).items()})
    res["demod_speedup_vs_sosfilt"] = res.get("demod_speedup")
    step("meter", lambda: bench_meter(10.0 if q else 60.0, rep))
    step("read", lambda: bench_read(10.0 if q else 60.0, rep))
    step("rss", lambda: bench_rss((60.0, 120.0) if q else (60.0, 600.0)))
    step("cold start", bench_cold_start)
    from bench_recording import bench_read_write

    step("recording", lambda: bench_read_write(repeats=rep))
    if not args.skip_study:
        from bench_study import bench_study

        step("study", lambda: {f"study_{k}": v for k, v in bench_study(50 if q else 200).items()})
    res["machine"]["load_avg_1min_end"] = os.getloadavg()[0]
    res["machine"]["self_cpu_s"] = resource.getrusage(resource.RUSAGE_SELF).ru_utime
    if args.json:
        print(json.dumps(res, indent=2, default=float))
    else:
        _print_table(res)
    return 0


TARGETS = [
    ("build_model_s", "build default model (FE + reduction)", "s", "< 2 s"),
    ("eq16_10k_s", "Eq 16 on 10^4 frequencies", "s", "< 0.02 s"),
    ("meter_realtime_factor", "whole meter, shaken casing, 12 modes, 10 kHz", "x real time", ">= 1000"),
    ("meter_realtime_factor_still_casing", "whole meter, still casing", "x real time", ""),
    ("meter_realtime_factor_with_psd_generator", "whole meter + PSD casing generator", "x real time", ""),
    ("plant_speedup_vs_dlsim", "plant kernel vs scipy.signal.dlsim", "x", ">= 50"),
    ("demod_speedup_vs_sosfilt", "demod kernel vs numpy mix + sosfilt", "x", ">= 5"),
    ("peak_rss_mb_60s", "peak RSS, 60 s run", "MB", ""),
    ("peak_rss_mb_600s", "peak RSS, 600 s run", "MB", "< 300, flat"),
    ("peak_rss_mb_120s", "peak RSS, 120 s run", "MB", ""),
    ("cold_start_s", "fresh process, numba cache empty", "s", ""),
    ("warm_start_s", "fresh process, numba cache warm", "s", ""),
    ("recording_slowdown", "full-rate MCAP recording slows a run by", "fraction", "<= 0.25"),
    ("write_samples_per_s", "MCAP write", "samples/s", ""),
    ("read_samples_per_s", "MCAP read back, synthetic 1000-sample blocks", "samples/s", ""),
    ("read_samples_per_s_real", "MCAP read back, a real 60 s recording (all topics)", "samples/s", ">= 5e6"),
    ("study_speedup", "200-design study, 2 workers vs 1", "x", ">= 1.7"),
]


def _print_table(res: dict) -> None:
    print(f"{'measure':52s} {'value':>12s}  {'unit':12s} target")
    for key, label, unit, target in TARGETS:
        if key in res and res[key] is not None:
            v = res[key]
            s = f"{v:.3g}" if isinstance(v, float) else str(v)
            print(f"{label:52s} {s:>12s}  {unit:12s} {target}")
    m = res["machine"]
    print(f"\n{m['cpus']} CPUs, load average {m['load_avg_1min']:.2f} at start, "
          f"{m['load_avg_1min_end']:.2f} at end")


if __name__ == "__main__":
    sys.exit(main())
