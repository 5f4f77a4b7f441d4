"""Benchmark: the same study of ``n_designs`` designs on 1 and on 2 local Dask workers.

Each point is the real work (build_model + S + σ_Δφ on VC-C).  Both clusters are started, and
their workers warmed up (imports, first model), before the clock starts, so start-up does not
count.  Run: ``.venv/bin/python tools/bench_study.py [n_designs]``.
"""

from __future__ import annotations

import logging
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _spec(n_designs: int):
    from vmeter.studies.spec import spec_from_dict

    return spec_from_dict({
        "name": "bench",
        "spectra": ["VC-C"],
        "sampling": {"method": "random", "n": n_designs, "seed": 7},
        "parameters": {
            "tube.window.top_width_m": {"min": 0.042, "max": 0.054},
            "tube.window.height_m": {"min": 0.040, "max": 0.052},
            "sensors.offset_m": {"min": 0.014, "max": 0.020},
        },
    })


def bench_study(n_designs: int = 200, worker_counts=(1, 2)) -> dict:
    """Wall time of the same study on each worker count; returns times and the speedup.

    Returns
    -------
    dict
        ``{"n_designs", "seconds": {workers: s}, "speedup": t(1) / t(2)}``.
    """
    from distributed import Client, LocalCluster

    from vmeter.studies.runner import run_study

    spec = _spec(n_designs)
    warm = _spec(max(2, max(worker_counts)))
    seconds = {}
    for nw in worker_counts:
        # (distributed's HTTP server runs even without a dashboard: on a free loopback port)
        with LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                          dashboard_address="127.0.0.1:0",
                          silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            client.wait_for_workers(nw)
            with tempfile.TemporaryDirectory() as d:
                run_study(warm, Path(d) / "warm", client=client, progress=False, plots=False)
                t0 = time.perf_counter()
                res = run_study(spec, Path(d) / "run", client=client, progress=False, plots=False)
                seconds[nw] = time.perf_counter() - t0
                assert res.n_computed == n_designs, res.n_computed
    out = {"n_designs": n_designs, "seconds": seconds}
    if 1 in seconds and 2 in seconds:
        out["speedup"] = seconds[1] / seconds[2]
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 200
    r = bench_study(n)
    print(f"{'workers':>8} {'seconds':>9} {'designs/s':>10}")
    for nw, s in r["seconds"].items():
        print(f"{nw:>8} {s:9.2f} {n / s:10.2f}")
    if "speedup" in r:
        print(f"speedup 2 vs 1 workers: {r['speedup']:.2f}x (target >= 1.7x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
