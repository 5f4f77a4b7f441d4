"""vmeter benchmarks, measured side by side in one run (``tools/bench [--json] [--quick]``).

The machine is shared and noisy: every comparison times both sides interleaved, ≥ 5 times, and
reports for each figure the median over the repeats with ``<key>_min`` and ``<key>_max`` beside
it (a ratio is formed per repeat, from the two sides timed next to each other), plus the machine
load.  Nothing here asserts a time; the targets are printed beside the numbers.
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

from _timing import spread as _spread  # noqa: E402


def _interleaved_all(fns: dict, repeats: int) -> dict:
    """Times of each function, run in turn ``repeats`` times (lists, in repeat order).  A
    function that returns a float reports its own time (set-up outside its clock)."""
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            r = fn()
            times[k].append(r if isinstance(r, float) else time.perf_counter() - t)
    return times


def bench_plant(seconds: float = 10.0, repeats: int = 5) -> dict:
    """Plant kernel vs scipy.signal.dlsim on the same open-loop input (12 modes, 10 kHz, the
    same 7 inputs and 4 outputs).

    Each side is timed at its steady state: dlsim over 0.5 s of input (a Python loop, 5000
    samples), the kernel over ``seconds`` of input three times in a row (the median of the three:
    its first call after dlsim's Python runs ~30 % slower while the caches and the vector units
    warm up, which a meter run, calling it for every chunk, does not see)."""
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
    def kernel():
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            plant.run_open_loop(u)
            ts.append(time.perf_counter() - t0)
        return float(statistics.median(ts))

    t = _interleaved_all({
        "kernel": kernel,
        "dlsim": lambda: scipy.signal.dlsim((Ad, Bd, Cd, Dd, 1 / fs), u[:n_ref]),
    }, repeats)
    k_ns = [x / n * 1e9 for x in t["kernel"]]
    r_ns = [x / n_ref * 1e9 for x in t["dlsim"]]
    return {**_spread("plant_kernel_ns_per_sample", k_ns),
            **_spread("dlsim_ns_per_sample", r_ns),
            **_spread("plant_speedup_vs_dlsim", [r / k for r, k in zip(r_ns, k_ns)])}


_MODEL = {}


def _meter_run(seconds, record_path=None, psd_rms=0.1492, pregenerate=True, raw_path=None):
    """Wall time of a whole run (meter and casing source built before the clock starts).

    With ``pregenerate`` the casing acceleration is generated before the clock starts (the meter
    alone is timed) and handed over by its moving axis, as the PSD casing itself does
    (``SignalCasing`` of the one-axis signal); otherwise the PSD-shaped noise generator runs
    inside the timed loop.  ``record_path`` records the run with a :class:`~vmeter.io.Recorder`;
    ``raw_path`` gives it a :class:`bench_recording.RawSink` instead (the floor of a recording).
    """
    from vmeter.frequency import transfer
    from vmeter.instrument import MeterConfig, VirtualMeter, run_meter
    from vmeter.instrument.block import AXES
    from vmeter.instrument.simulation import PsdCasing, SignalCasing
    from vmeter.model import default_design

    d = default_design()
    meter = VirtualMeter(d, MeterConfig(seed=1), model=_model())
    casing = None
    if psd_rms:
        f, p = transfer.flat_psd(psd_rms)
        casing = PsdCasing(f, p, meter.fs_hz, seed=1)
        if pregenerate:
            whole = casing.next_axes(int(round(seconds * meter.fs_hz)))  # the "ay" axis
            casing = SignalCasing(whole.values[:, 0], axis=AXES[whole.axes[0]])
    sinks = ()
    rec = None
    if record_path is not None:
        from vmeter.io import Recorder

        rec = Recorder(record_path, config={"bench": True}, design_toml=d.to_toml(), seed=1,
                       force=True)
        sinks = (rec,)
    elif raw_path is not None:
        from bench_recording import RawSink

        rec = RawSink(raw_path)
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
            """Every topic, one pass (the blocks, as replay and the view read them)."""
            rec = open_recording(path)
            return sum(b.n_samples for b in rec.blocks())

        def read_per_stream():
            """Every topic, one stream at a time (each pass decompresses the chunks again)."""
            rec = open_recording(path)
            n = 0
            for name in ("sensors", "drive", "accel", "flow_true", "drive_status", "demod",
                         "reading", "modal"):
                d = rec.stream(name)
                if name == "sensors":
                    n = d["s1_m"].shape[0]
            return n

        n = read()
        assert read_per_stream() == n
        times = _interleaved_all({"read": read, "per_stream": read_per_stream}, repeats)
        size = path.stat().st_size
    t = statistics.median(times["read"])
    return {**_spread("read_samples_per_s_real", [n / x for x in times["read"]]),
            "read_mb_per_s_real": size / t / 1e6,
            **_spread("read_samples_per_s_per_stream", [n / x for x in times["per_stream"]]),
            "read_file_mb": size / 1e6}


def bench_meter(seconds: float = 60.0, repeats: int = 5) -> dict:
    """Whole meter (plant + drive + sensors + casing excitation + demodulation), one process.

    The host probe (:mod:`bench_host`) is timed in each round beside the four runs."""
    from bench_host import host_probe_ns

    _meter_run(1.0)  # compile / load caches
    probe = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        raw = Path(tmp) / "bench.raw"
        _meter_run(1.0, path)
        _meter_run(1.0, raw_path=raw)
        t = _interleaved_all({
            "still": lambda: _meter_run(seconds, psd_rms=0.0),
            "shaken": lambda: _meter_run(seconds),
            "shaken_generated": lambda: _meter_run(seconds, pregenerate=False),
            "shaken_recorded": lambda: _meter_run(seconds, path),
            "shaken_raw": lambda: _meter_run(seconds, raw_path=raw),
            "host": lambda: probe.append(host_probe_ns()),
        }, repeats)
        size = path.stat().st_size
        raw_size = raw.stat().st_size  # (a fresh RawSink truncates it)
        raw_mode = _raw_mode(raw)
    return {
        **_spread("meter_realtime_factor", [seconds / x for x in t["shaken"]]),
        **_spread("meter_realtime_factor_still_casing", [seconds / x for x in t["still"]]),
        **_spread("meter_realtime_factor_with_psd_generator",
                  [seconds / x for x in t["shaken_generated"]]),
        **_spread("meter_realtime_factor_recording", [seconds / x for x in t["shaken_recorded"]]),
        # per repeat: the recorded run against the same run unrecorded, timed next to it
        **_spread("recording_slowdown",
                  [r / b - 1.0 for r, b in zip(t["shaken_recorded"], t["shaken"])]),
        # the floor: the same run with only its four informative full-rate streams written raw
        **_spread("recording_floor_slowdown",
                  [r / b - 1.0 for r, b in zip(t["shaken_raw"], t["shaken"])]),
        "recording_floor_mode": raw_mode,
        "recording_floor_mb_per_s_of_data": raw_size / seconds / 1e6,
        "recording_mb_per_s_of_data": size / seconds / 1e6,
        **_spread("host_probe_ns_meter", probe),
    }


def _raw_mode(path) -> str:
    from bench_recording import RawSink

    s = RawSink(path)
    s.close()
    return s.mode


# VmHWM (peak RSS of this process image) resets at exec; ru_maxrss does not, and a child forked
# from a large parent would report the parent's size.
_RSS_SNIPPET = """
import sys
sys.path.insert(0, {tools!r})
from bench_steps import _meter_run
_meter_run({seconds}, pregenerate=False)
with open("/proc/self/status") as f:
    kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
print(kb / 1024)
"""


def bench_rss(durations=(60.0, 600.0), repeats: int = 5) -> dict:
    """Peak RSS of whole runs (PSD casing generated in the loop) in fresh processes, the
    durations interleaved (chunked: must not grow with the duration)."""
    vals = {s: [] for s in durations}
    for _ in range(repeats):
        for s in durations:
            code = _RSS_SNIPPET.format(tools=str(ROOT / "tools"), seconds=s)
            r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                               check=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
            vals[s].append(float(r.stdout.strip().splitlines()[-1]))
    out = {}
    for s, v in vals.items():
        out.update(_spread(f"peak_rss_mb_{int(s)}s", v))
    return out


def _vmeter_cmd() -> list[str]:
    return [sys.executable, "-m", "vmeter.cli"]


def _user_env() -> dict:
    """The environment of a timed command: this tree's vmeter, and Python's bytecode cache as
    on a user's machine (``PYTHONDONTWRITEBYTECODE``, set in some sandboxes, dropped)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _process_s(cmd, env, cwd) -> float:
    """Wall time of ``cmd`` as a whole process (it must succeed)."""
    t = time.perf_counter()
    subprocess.run(cmd, capture_output=True, check=True, env=env, cwd=cwd)
    return time.perf_counter() - t


def _flat_floor_csv(folder) -> Path:
    """The flat floor of the meter's shaken runs (0.1492 m/s² RMS) as a PSD file in ``folder``."""
    from vmeter.frequency import transfer
    from vmeter.psdfile import write_psd_csv

    return write_psd_csv(Path(folder) / "floor.csv", *transfer.flat_psd(0.1492))


def bench_warm_start(repeats: int = 5) -> dict:
    """``vmeter run --duration 1 --no-record`` as a whole process (numba cache and the model
    cache, $VMETER_CACHE_DIR or ~/.cache/vmeter, warm: the first run fills them).

    Warm includes Python's bytecode cache, as on a user's machine: ``PYTHONDONTWRITEBYTECODE``
    (set in some sandboxes; then every start compiles vmeter's ~50 modules from source) is
    dropped from the child's environment, and ``warm_start_s_no_bytecode_cache`` times the
    same command with it set.  ``warm_start_s_numba_alone``: a process that imports numba and
    calls one cached kernel of vmeter's (numba's first call builds its registries), the floor
    under the warm start that vmeter's code does not set."""
    cmd = _vmeter_cmd() + ["run", "--duration", "1", "--no-record"]
    env = _user_env()
    env_nobc = {**env, "PYTHONDONTWRITEBYTECODE": "1"}
    floor = [sys.executable, "-c", "import numpy as np\n"
             "from dsp import _kernels\nfrom dsp.blocks import gaussian_state\n"
             "_kernels.normal_fill(gaussian_state(0), np.empty(16))\n"]
    _process_s(cmd, env, ROOT)  # warm the caches
    t = _interleaved_all({"bc": lambda: _process_s(cmd, env, ROOT),
                          "nobc": lambda: _process_s(cmd, env_nobc, ROOT),
                          "numba": lambda: _process_s(floor, env, ROOT)}, repeats)
    return {**_spread("warm_start_s", t["bc"]),
            **_spread("warm_start_s_no_bytecode_cache", t["nobc"]),
            **_spread("warm_start_s_numba_alone", t["numba"])}


def bench_run_psd(seconds: float = 600.0, repeats: int = 5) -> dict:
    """``vmeter run --psd FILE --duration 600`` as whole processes, unrecorded
    (``--no-record``) and recorded to MCAP, beside the same command for 1 s (warm caches, as
    :func:`bench_warm_start`), interleaved.

    ``run_psd_600s_realtime_factor`` and ``..._recorded_realtime_factor``: the factor the
    command itself reports (its JSON ``realtime_factor``: the run, its sinks written as it
    goes).  ``..._with_exit`` beside them: 600 s over the process's wall time less its start-up,
    so that finishing the file and leaving count too; the start-up of a round is the 1 s
    command's wall time less its own run.  On a loaded host the start-up's spread (seconds)
    swamps the run's, so the command's own figure is the guard rail."""
    env = _user_env()
    with tempfile.TemporaryDirectory() as tmp:
        psd = _flat_floor_csv(tmp)

        def cmd(duration, record):
            out = ["--record", f"{tmp}/run.mcap", "--force"] if record else ["--no-record"]
            return _vmeter_cmd() + ["run", "--psd", str(psd), "--duration", f"{duration:g}",
                                    "--json", *out]

        def once(duration, record):
            t = time.perf_counter()
            r = subprocess.run(cmd(duration, record), capture_output=True, text=True, check=True,
                               env=env, cwd=tmp)
            wall = time.perf_counter() - t
            return wall, float(json.loads(r.stdout)["realtime_factor"])

        once(1.0, False)  # warm the caches
        once(seconds, True)
        got: dict = {"start": [], "plain": [], "recorded": []}
        for _ in range(repeats):
            got["start"].append(once(1.0, False))
            got["plain"].append(once(seconds, False))
            got["recorded"].append(once(seconds, True))
    startup = [w - 1.0 / rtf for w, rtf in got["start"]]
    out = {**_spread("run_psd_startup_s", startup)}
    for key, name in (("plain", "run_psd_600s_realtime_factor"),
                      ("recorded", "run_psd_600s_recorded_realtime_factor")):
        out.update(_spread(name, [rtf for _, rtf in got[key]]))
        out.update(_spread(name + "_with_exit", [seconds / max(w - s0, 1e-9)
                                                 for (w, _), s0 in zip(got[key], startup)]))
        out.update(_spread(name.replace("realtime_factor", "process_s"), [w for w, _ in got[key]]))
    return out


def bench_ensemble_command(seconds: float = 120.0, n_seeds: int = 4, repeats: int = 5) -> dict:
    """``vmeter run --psd FILE --duration 120 --seeds 4 --json`` as whole processes (warm
    caches, as :func:`bench_warm_start`) on 2 workers against 1, interleaved: what a user of
    the command waits for, the workers' server's start included (the command starts it as it
    begins, so that it loads beside the command's own start-up)."""
    env = _user_env()
    with tempfile.TemporaryDirectory() as tmp:
        psd = _flat_floor_csv(tmp)

        def once(workers):
            return _process_s(_vmeter_cmd() + [
                "run", "--psd", str(psd), "--duration", f"{seconds:g}", "--seeds", str(n_seeds),
                "--workers", str(workers), "--json"], env, tmp)

        once(2)  # warm the caches
        t = _interleaved_all({1: lambda: once(1), 2: lambda: once(2)}, repeats)
    return {**_spread("ensemble_command_s_1_worker", t[1]),
            **_spread("ensemble_command_s_2_workers", t[2]),
            **_spread("ensemble_command_speedup_2_workers", [a / b for a, b in zip(t[1], t[2])])}


def bench_ensemble_start(repeats: int = 3) -> dict:
    """What a process's first ensemble pays to start the pool: in a fresh process, the wall
    time of a 2-worker ensemble of 2 × 1 s seeds, first call less second call (the first
    starts multiprocessing's forkserver with the kernels loaded, once per process)."""
    code = ("import json, time\n"
            "from vmeter.frequency import transfer\n"
            "from vmeter.instrument.ensemble import simulate_ensemble\n"
            "from vmeter.model import default_design\n"
            "if __name__ == '__main__':\n"
            "    d = default_design(); psd = transfer.flat_psd(0.1492)\n"
            "    w = [simulate_ensemble(d, 1.0, 0.0, psd=psd, seeds=(0, 1), workers=2).wall_s\n"
            "         for _ in range(2)]\n"
            "    print(json.dumps(w))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    firsts, seconds = [], []
    for _ in range(repeats):
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, env=env)
        a, b = json.loads(r.stdout.strip().splitlines()[-1])
        firsts.append(a)
        seconds.append(b)
    return {**_spread("ensemble_pool_start_s", [a - b for a, b in zip(firsts, seconds)]),
            **_spread("ensemble_first_wall_s", firsts), **_spread("ensemble_later_wall_s", seconds)}


def bench_commands(repeats: int = 5) -> dict:
    """Whole-process wall time of the commands users run on the virtual meter and its
    recordings (warm caches, as :func:`bench_warm_start`), interleaved: ``vmeter demo`` (the
    main job: a 60 s shaken run recorded to MCAP and .rrd), ``vmeter experiment table1
    --no-record``, ``vmeter replay`` / ``vmeter analyze`` of the shipped Table 1
    experiment-4 recording, and ``vmeter estimate`` (Eq 16 for a flat floor spectrum).  Outputs
    go to a temporary folder."""
    shipped = ROOT / "recordings" / "table1-exp4.mcap"
    env = _user_env()
    with tempfile.TemporaryDirectory() as tmp:
        env["VMETER_RECORDINGS_DIR"] = tmp  # (replay writes its run there)
        count = iter(range(10**6))
        cmds = {
            "demo": lambda: ["demo", "--out", f"{tmp}/demo-{next(count)}"],
            "table1": lambda: ["experiment", "table1", "--no-record", "--out", f"{tmp}/t1",
                               "--force"],
            "replay": lambda: ["replay", str(shipped), "--json"],
            "analyze": lambda: ["analyze", str(shipped), "--json"],
            "estimate": lambda: ["estimate", "--rms", "0.1492", "--json"],
        }

        def once(args):
            return _process_s(_vmeter_cmd() + args, env, tmp)

        for make in cmds.values():  # warm the caches
            once(make())
        t = _interleaved_all({k: (lambda make=make: once(make())) for k, make in cmds.items()},
                             repeats)
    out: dict = {}
    for k, v in t.items():
        out.update(_spread(f"command_s_{k}", v))
    return out


def bench_cold_start() -> dict:
    """A fresh process building and running a meter with the numba cache and the model cache
    empty."""
    code = ("import time; t=time.perf_counter(); import sys; sys.path.insert(0, %r); "
            "from bench_steps import _meter_run; _meter_run(0.5); print(time.perf_counter()-t)"
            % str(ROOT / "tools"))
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp, "VMETER_CACHE_DIR": str(Path(tmp) / "models")}
        cold = float(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                    text=True, check=True, env=env).stdout.split()[-1])
    return {"cold_start_s": cold}


def _grandchildren() -> set[int]:
    """The processes two or more levels below this one, from /proc: an ensemble's pool
    workers (children of the forkserver)."""
    parent = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                parent[int(p.name)] = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    level = {c for c, pp in parent.items() if pp == os.getpid()}
    out: set[int] = set()
    while level:
        level = {c for c, pp in parent.items() if pp in level}
        out |= level
    return out


def _wait_for_the_pool_to_end(limit_s: float = 10.0) -> None:
    """Until no pool worker of this process runs (or ``limit_s``)."""
    deadline = time.monotonic() + limit_s
    while _grandchildren() and time.monotonic() < deadline:
        time.sleep(0.005)


_CEILING_WORKER = """
import sys
from vmeter.frequency import transfer
from vmeter.instrument.ensemble import simulate_ensemble
from vmeter.model import default_design

d, psd = default_design(), transfer.flat_psd(0.1492)
simulate_ensemble(d, 1.0, 0.0, psd=psd, seeds=(0,), workers=1)  # warm: kernels and caches
print("ready", flush=True)
for line in sys.stdin:  # "SECONDS SEED SEED ...": those seeds in turn, then "done"
    secs, *seeds = line.split()
    simulate_ensemble(d, float(secs), 0.0, psd=psd, seeds=[int(x) for x in seeds], workers=1)
    print("done", flush=True)
"""


class _TwoProcesses:
    """Two warm, independent vmeter processes, each running its half of the seeds in turn
    when told: what two workers could give on this host with no pool at all (the ceiling of
    :func:`bench_ensemble`'s 2-worker figure)."""

    def __init__(self):
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.procs = [subprocess.Popen([sys.executable, "-c", _CEILING_WORKER], cwd=ROOT, env=env,
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                      for _ in range(2)]
        for p in self.procs:
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError("a ceiling worker did not start")

    def run(self, seconds: float, seeds) -> float:
        """Wall time from telling both to both being done."""
        halves = [list(seeds)[0::2], list(seeds)[1::2]]
        t = time.perf_counter()
        for p, half in zip(self.procs, halves):
            p.stdin.write(" ".join([repr(float(seconds))] + [str(x) for x in half]) + "\n")
            p.stdin.flush()
        for p in self.procs:
            if p.stdout.readline().strip() != "done":
                raise RuntimeError("a ceiling worker failed")
        return time.perf_counter() - t

    def close(self) -> None:
        for p in self.procs:
            p.stdin.close()
            p.wait(timeout=60)


def bench_ensemble(seconds: float = 120.0, n_seeds: int = 4, repeats: int = 5,
                   suffix: str = "") -> dict:
    """Throughput of an ensemble (``vmeter run --seeds``) on 2 workers against 1, the two timed
    in turn; PSD casing generated in the loop, as users run it, and no model handed over (the
    workers read it from the model cache, as the command's do).  2 workers are
    ``simulate_ensemble``'s process pool (forked from its forkserver, which the warm-up call
    starts: :func:`bench_ensemble_start` times that start); 1 worker runs the seeds in turn in
    this process.  4 seeds × 120 s is well under a second of work on one core: starting the
    pool's workers and their set-up weigh on it as on a short user ensemble.  ``suffix`` is
    appended to the keys (a second, longer ensemble beside it).

    Beside them in each repeat, the ceiling: two warm independent processes (no pool), each
    running half of the seeds in turn.  ``ensemble_ceiling_2_processes`` is the 1-worker time
    over theirs, what two workers can give on this host at all (two cores that slow each other
    down, as hyperthreads of one core do, hold it below 2), and
    ``ensemble_share_of_ceiling_2_workers`` the pool's speed-up over it, per repeat."""
    from vmeter.frequency import transfer
    from vmeter.instrument.ensemble import simulate_ensemble
    from vmeter.model import default_design

    d = default_design()
    psd = transfer.flat_psd(0.1492)

    def run(workers):
        wall = simulate_ensemble(d, seconds, 0.0, psd=psd, seeds=range(n_seeds),
                                 workers=workers).wall_s
        # the pool's workers end after it has returned: they are let go before the next
        # timing, so that their exit does not slow it
        _wait_for_the_pool_to_end()
        return wall

    from bench_host import two_core_efficiency

    run(2)  # warm-up
    two = _TwoProcesses()
    try:
        two.run(seconds, range(n_seeds))  # warm-up
        eff: list = []
        t = _interleaved_all({1: lambda: run(1), 2: lambda: run(2),
                              "ceiling": lambda: two.run(seconds, range(n_seeds)),
                              "probe": lambda: eff.append(two_core_efficiency())}, repeats)
    finally:
        two.close()
    ceiling = [a / c for a, c in zip(t[1], t["ceiling"])]
    speedup = [a / b for a, b in zip(t[1], t[2])]
    return {**_spread("host_two_core_efficiency" + suffix, eff),
            **_spread("ensemble_speedup_2_workers" + suffix, speedup),
            **_spread("ensemble_ceiling_2_processes" + suffix, ceiling),
            **_spread("ensemble_share_of_ceiling_2_workers" + suffix,
                      [s / c for s, c in zip(speedup, ceiling)]),
            **_spread("ensemble_realtime_factor_2_workers" + suffix,
                      [n_seeds * seconds / b for b in t[2]]),
            "ensemble_seeds" + suffix: n_seeds, "ensemble_seconds_per_seed" + suffix: seconds}


def _model():
    from vmeter.model import build_model, default_design

    if "m" not in _MODEL:
        _MODEL["m"] = build_model(default_design())
    return _MODEL["m"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tools/bench", description=__doc__)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats")
    ap.add_argument("--skip-study", action="store_true", help="skip the Dask study benchmark")
    ap.add_argument("--only", metavar="STEP[,STEP]", default=None,
                    help="run only these steps (e.g. 'meter,ensemble,ensemble start,warm start,"
                         "run psd': the guard rails); the names are those printed as [bench] ...")
    args = ap.parse_args(argv)
    only = None if args.only is None else {w.strip() for w in args.only.split(",") if w.strip()}
    q = args.quick
    rep = 3 if q else 5
    from bench_host import cpu_ticks, host_probe_ns, steal_fraction

    res: dict = {"machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
                             "repeats": rep, "repeats_meter_and_ensemble": 2 * rep + 1, "load_avg_1min_per_step": {},
                             "host_probe_ns_per_step": {}, "steal_fraction_per_step": {}}}

    def step(name, fn):
        if only is not None and name not in only:
            return
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        t = time.perf_counter()
        ticks = cpu_ticks()
        res.update(fn())
        res["machine"]["steal_fraction_per_step"][name] = steal_fraction(ticks, cpu_ticks())
        res["machine"]["load_avg_1min_per_step"][name] = os.getloadavg()[0]
        res["machine"]["host_probe_ns_per_step"][name] = host_probe_ns()
        print(f"[bench] {name} done in {time.perf_counter() - t:.1f} s", file=sys.stderr)

    from bench_model import bench_model

    step("model", lambda: bench_model())
    step("plant", lambda: bench_plant(2.0 if q else 10.0, rep))
    from bench_dsp import bench_demod

    step("demod", lambda: {f"demod_{k}" if not k.startswith("demod") else k: v
                           for k, v in bench_demod(20.0 if q else 60.0, repeats=rep).items()})
    for suffix in ("", "_min", "_max"):
        if "demod_speedup" + suffix in res:
            res["demod_speedup_vs_sosfilt" + suffix] = res["demod_speedup" + suffix]
    from bench_dsp import bench_psd_generator

    step("psd generator", lambda: bench_psd_generator(20.0 if q else 60.0, repeats=rep))
    # the two shortest and noisiest comparisons (a few seconds each): more rounds
    step("meter", lambda: bench_meter(10.0 if q else 60.0, 2 * rep + 1))
    step("ensemble", lambda: bench_ensemble(20.0 if q else 120.0, 4, 2 * rep + 1))
    # the same per-worker costs (the fork, copy-on-write) spread over a longer ensemble
    step("ensemble long", lambda: bench_ensemble(60.0 if q else 300.0, 8, rep, "_long"))
    from bench_compensation import bench_compensation

    step("compensation", lambda: bench_compensation(5.0 if q else 20.0, rep))
    step("read", lambda: bench_read(10.0 if q else 60.0, rep))
    step("rss", lambda: bench_rss((60.0, 120.0) if q else (60.0, 600.0), rep))
    step("ensemble start", lambda: bench_ensemble_start(2 if q else 3))
    step("ensemble command", lambda: bench_ensemble_command(60.0 if q else 120.0, 4, rep))
    step("warm start", lambda: bench_warm_start(rep))
    step("run psd", lambda: bench_run_psd(120.0 if q else 600.0, rep))
    step("commands", lambda: bench_commands(rep))
    step("cold start", bench_cold_start)
    from bench_import import bench_import, bench_import_hour

    step("import", lambda: bench_import(10.0 if q else 60.0, rep))
    if not q:
        step("import hour", bench_import_hour)
    from bench_recording import bench_read_write

    step("recording", lambda: bench_read_write(repeats=rep))
    if not args.skip_study:
        from bench_study import bench_study

        step("study", lambda: {f"study_{k}": v for k, v in bench_study(50 if q else 200).items()})
        from bench_tolerances import SPEC_SINGLE, bench_tolerances

        step("tolerances", lambda: bench_tolerances(50 if q else 1000, 2 if q else 3))
        step("tolerances single", lambda: bench_tolerances(100 if q else 1000, 2 if q else 3,
                                                           SPEC_SINGLE, "_single"))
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
    ("meter_realtime_factor_with_psd_generator", "whole meter + PSD casing generator (as run)", "x real time", ">= 2000"),
    ("meter_realtime_factor", "whole meter, shaken casing pregenerated", "x real time", ""),
    ("host_probe_ns_meter", "host probe beside those runs (fixed loop; lower = faster host)", "ns/step", ""),
    ("meter_realtime_factor_still_casing", "whole meter, still casing", "x real time", ""),
    ("compensation_off_realtime_factor", "whole meter, shaken, --compensate off", "x real time", ""),
    ("compensation_model_realtime_factor", "whole meter, shaken, --compensate model", "x real time", ""),
    ("compensation_adaptive_realtime_factor", "whole meter, shaken, --compensate adaptive", "x real time", ""),
    ("compensation_model_slowdown", "--compensate model: time / time off (interleaved)", "x", ""),
    ("compensation_adaptive_slowdown", "--compensate adaptive: time / time off (interleaved)", "x", ""),
    ("plant_speedup_vs_dlsim", "plant kernel vs scipy.signal.dlsim", "x", ">= 200"),
    ("demod_speedup_vs_sosfilt", "demod kernel vs numpy mix + sosfilt", "x", ">= 10"),
    ("psd_generator_ns_per_sample", "PSD casing generator (fs/8, interpolated)", "ns/sample", ""),
    ("psd_generator_full_rate_ns_per_sample", "the same drawn at fs (before)", "ns/sample", ""),
    ("psd_generator_speedup_interpolated", "PSD generator, interpolated vs full rate", "x", ""),
    ("ensemble_speedup_2_workers", "ensemble (--seeds), 2 workers vs 1", "x", ">= 1.4"),
    ("ensemble_ceiling_2_processes", "the same work in 2 independent processes vs 1 (no pool)", "x", ""),
    ("ensemble_share_of_ceiling_2_workers", "the pool's speed-up over that ceiling", "", ""),
    ("ensemble_pool_start_s", "first ensemble of a process: starting the forkserver", "s", ""),
    ("ensemble_command_s_2_workers", "vmeter run --seeds 4 --duration 120, whole process, 2 workers", "s", ""),
    ("ensemble_command_s_1_worker", "the same on 1 worker", "s", ""),
    ("ensemble_command_speedup_2_workers", "the command on 2 workers vs 1", "x", ""),
    ("ensemble_speedup_2_workers_long", "the same, 8 seeds x 300 s (--quick: x 60 s)", "x", ""),
    ("host_two_core_efficiency", "host probe on 2 cores at once vs alone, per core (1 = ideal)", "", ""),
    ("peak_rss_mb_60s", "peak RSS, 60 s run", "MB", ""),
    ("peak_rss_mb_600s", "peak RSS, 600 s run", "MB", "< 300, flat"),
    ("peak_rss_mb_120s", "peak RSS, 120 s run", "MB", ""),
    ("cold_start_s", "fresh process, numba cache empty", "s", ""),
    ("warm_start_s", "vmeter run --duration 1 --no-record, whole process", "s", "<= 1.0"),
    ("warm_start_s_no_bytecode_cache", "the same with PYTHONDONTWRITEBYTECODE=1", "s", ""),
    ("warm_start_s_numba_alone", "numba imported and one cached kernel called, whole process", "s", ""),
    ("run_psd_600s_realtime_factor", "vmeter run --psd F --duration 600 --no-record", "x real time", ">= 1500"),
    ("run_psd_600s_recorded_realtime_factor", "the same recorded to MCAP", "x real time", ">= 500"),
    ("run_psd_600s_recorded_realtime_factor_with_exit", "the same, finishing the file and exit", "x real time", ""),
    ("run_psd_startup_s", "start-up of those commands (the 1 s run less its run)", "s", ""),
    ("command_s_demo", "vmeter demo (the main job), whole process", "s", ""),
    ("command_s_table1", "vmeter experiment table1 --no-record, whole process", "s", ""),
    ("command_s_replay", "vmeter replay of a shipped Table 1 recording", "s", ""),
    ("command_s_analyze", "vmeter analyze of the same recording", "s", ""),
    ("command_s_estimate", "vmeter estimate --rms 0.1492 (Eq 16), whole process", "s", ""),
    ("recording_slowdown", "full-rate MCAP recording slows a run by", "fraction", "<= 0.15"),
    ("recording_floor_slowdown", "its floor: 4 full-rate streams written raw, no container", "fraction", ""),
    ("write_samples_per_s", "MCAP write", "samples/s", ""),
    ("read_samples_per_s", "MCAP read back, synthetic 1000-sample blocks", "samples/s", ""),
    ("read_samples_per_s_real", "MCAP read back, a real 60 s recording (all topics, one pass)", "samples/s", ">= 5e6"),
    ("read_samples_per_s_per_stream", "the same, one stream at a time", "samples/s", ""),
    ("study_speedup", "200-design study, 2 workers vs 1", "x", ">= 1.7"),
    ("tolerances_speedup_2_workers", "tolerance study, dual tube, 1000 samples, 2 workers vs 1",
     "x", ">= 1.7"),
    ("host_two_core_efficiency_tolerances", "host probe beside those repeats (1 = ideal)", "", ""),
    ("tolerances_speedup_2_workers_single", "the same, single tube (--quick: 100 and 50 samples)",
     "x", ""),
    ("import_short_samples_per_s_tdms", "vmeter import of 60 s, 4 channels, 10 kHz: TDMS",
     "samples/s", ""),
    ("import_short_samples_per_s_hdf5", "the same, HDF5", "samples/s", ""),
    ("import_short_samples_per_s_csv", "the same, CSV", "samples/s", ""),
    ("import_short_samples_per_s_wav", "the same, WAV", "samples/s", ""),
    ("import_samples_per_s_csv", "vmeter import of a one-hour CSV log (3.4 GB)", "samples/s",
     ">= 1e7"),
    ("import_hour_peak_rss_mb", "vmeter import of a one-hour TDMS log, peak RSS", "MB", "< 500"),
    ("analyze_hour_peak_rss_mb", "vmeter analyze of that one-hour import, peak RSS", "MB", ""),
    ("analyze_samples_per_s", "vmeter analyze of that one-hour import (4 channels)", "samples/s", ">= 1e7"),
]


def _print_table(res: dict) -> None:
    print(f"{'measure':52s} {'median':>10s} {'min–max':>19s}  {'unit':12s} target")
    for key, label, unit, target in TARGETS:
        if key in res and res[key] is not None:
            v = res[key]
            s = f"{v:.3g}" if isinstance(v, float) else str(v)
            lo, hi = res.get(f"{key}_min"), res.get(f"{key}_max")
            rng = f"{lo:.3g}–{hi:.3g}" if lo is not None and hi is not None else ""
            print(f"{label:52s} {s:>10s} {rng:>19s}  {unit:12s} {target}")
    m = res["machine"]
    print(f"\n{m['cpus']} CPUs, load average {m['load_avg_1min']:.2f} at start, "
          f"{m['load_avg_1min_end']:.2f} at end")
    probes = m.get("host_probe_ns_per_step", {})
    if probes:
        print("host probe after each step, ns/step: "
              + ", ".join(f"{k} {v:.1f}" for k, v in probes.items()))
    steal = m.get("steal_fraction_per_step", {})
    if steal:
        print("CPU time stolen by the hypervisor during each step: "
              + ", ".join(f"{k} {100 * v:.1f} %" for k, v in steal.items()))

