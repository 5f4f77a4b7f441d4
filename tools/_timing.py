"""Timing helpers shared by the benchmarks in tools/."""

import statistics
import time


def times(fn, repeats: int) -> list[float]:
    """Wall times of ``repeats`` calls of ``fn``."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def median_time(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn``."""
    return float(statistics.median(times(fn, repeats)))


def spread(key: str, values) -> dict:
    """``{key: median, key_min: min, key_max: max}`` of per-repeat values."""
    v = [float(x) for x in values]
    return {key: statistics.median(v), f"{key}_min": min(v), f"{key}_max": max(v)}
