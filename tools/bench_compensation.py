"""Benchmark of the vibration compensation: the meter's real-time factor with ``--compensate``
off / model / adaptive, timed interleaved in one run (medians, min–max, ratios side by side).

Usage: ``python tools/bench_compensation.py [seconds] [repeats] [--json]``; or call
:func:`bench_compensation` (``tools/bench`` can add it as one step).
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script from a checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vmeter.frequency import transfer  # noqa: E402
from vmeter.instrument.compensation import CompensationConfig  # noqa: E402
from vmeter.instrument.meter import MeterConfig, VirtualMeter  # noqa: E402
from vmeter.instrument.simulation import PsdCasing, SignalCasing, run_meter  # noqa: E402
from vmeter.model import build_model, default_design  # noqa: E402

KINDS = ("off", "model", "adaptive")


def bench_compensation(seconds: float = 20.0, repeats: int = 5) -> dict:
    """Real-time factor of the whole meter (shaken casing, generated before the clock starts)
    with each compensation kind; the kinds are run in turn, ``repeats`` times."""
    d = default_design()
    model = build_model(d)
    f, p = transfer.flat_psd(0.1492)
    a0 = PsdCasing(f, p, d.electronics.fs_hz, seed=1).next(int(round(seconds * d.electronics.fs_hz)))

    def one(kind: str) -> float:
        meter = VirtualMeter(d, MeterConfig(seed=1, compensation=CompensationConfig(kind)),
                             model=model)
        t = time.perf_counter()
        run_meter(meter, seconds, casing=SignalCasing(a0), progress=False)
        return time.perf_counter() - t

    for kind in KINDS:  # compile / load the numba caches
        one(kind) if seconds <= 2 else _warm(d, model, kind)
    times = {k: [] for k in KINDS}
    for _ in range(repeats):
        for k in KINDS:
            times[k].append(one(k))
    out: dict = {}
    for k in KINDS:
        med = statistics.median(times[k])
        out[f"compensation_{k}_realtime_factor"] = seconds / med
        out[f"compensation_{k}_realtime_factor_min"] = seconds / max(times[k])
        out[f"compensation_{k}_realtime_factor_max"] = seconds / min(times[k])
    for k in ("model", "adaptive"):  # per round: the kind against off, timed next to it
        ratios = [a / b for a, b in zip(times[k], times["off"])]
        out[f"compensation_{k}_slowdown"] = statistics.median(ratios)
        out[f"compensation_{k}_slowdown_min"] = min(ratios)
        out[f"compensation_{k}_slowdown_max"] = max(ratios)
    out["compensation_bench_seconds"] = seconds
    out["compensation_bench_repeats"] = repeats
    return out


def _warm(d, model, kind):
    meter = VirtualMeter(d, MeterConfig(seed=1, compensation=CompensationConfig(kind)), model=model)
    run_meter(meter, 0.5, progress=False)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    as_json = "--json" in argv
    nums = [a for a in argv if a != "--json"]
    seconds = float(nums[0]) if nums else 20.0
    repeats = int(nums[1]) if len(nums) > 1 else 5
    res = bench_compensation(seconds, repeats)
    if as_json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"meter with compensation, {seconds:g} s shaken runs, {repeats} interleaved repeats")
    for k in KINDS:
        lo, hi = (res[f"compensation_{k}_realtime_factor_{m}"] for m in ("min", "max"))
        extra = "" if k == "off" else f"   ({res[f'compensation_{k}_slowdown']:.2f}x the time of off)"
        print(f"  {k:9s} {res[f'compensation_{k}_realtime_factor']:7.0f}x real time  "
              f"(min-max {lo:.0f}-{hi:.0f}){extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
