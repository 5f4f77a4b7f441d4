"""Benchmark: a tolerance study (``vmeter study --tolerances``) of N samples on 1 and on 2 local
Dask workers, the two timed in turn.

Each sample is the real work (build_model + S + σ_Δφ on VC-C) of a shipped tolerance spec with
its N replaced: examples/studies/tolerances-dual.toml (the dual-tube design, each tube's own wall
and diameter, E, sensor and actuator positions) or examples/studies/tolerances.toml (the same on
the single-tube default design).  Both clusters are started, and their workers warmed up (imports, first model), before
any clock starts; then each repeat runs the whole study on 1 worker and then on 2, each into a
fresh directory (nothing resumed), and the ratio is formed per repeat from the two runs timed
next to each other.  The two runs' samples.csv must be equal.  Load average and the host probe
of :mod:`bench_host` (two cores at once against one) are taken beside each repeat: the machine
is shared.  Run: ``.venv/bin/python tools/bench_tolerances.py [n_samples] [repeats] [SPEC]``
(default: the dual-tube spec).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from _timing import spread  # noqa: E402

SPEC_DUAL = ROOT / "examples" / "studies" / "tolerances-dual.toml"
SPEC_SINGLE = ROOT / "examples" / "studies" / "tolerances.toml"


def bench_tolerances(n_samples: int = 1000, repeats: int = 3, spec_path=SPEC_DUAL,
                     suffix: str = "") -> dict:
    """Wall times of the same tolerance study on 1 and on 2 workers, interleaved.

    Parameters
    ----------
    n_samples : int
    repeats : int
    spec_path : path
        The tolerance spec (its N replaced by ``n_samples``).
    suffix : str
        Appended to every key (``"_single"`` beside the dual-tube figures).

    Returns
    -------
    dict
        ``tolerances_speedup_2_workers`` (median, ``_min``, ``_max`` over the repeats),
        ``tolerances_seconds_1_worker`` / ``_2_workers``, ``tolerances_samples_per_s_2_workers``,
        ``host_two_core_efficiency_tolerances``, ``tolerances_load_avg_1min`` (per repeat, the
        median), ``tolerances_n_samples`` and ``tolerances_design``.
    """
    from bench_host import two_core_efficiency
    from distributed import Client, LocalCluster

    from vmeter.studies.tolerances import load_tolerance_spec, run_tolerance_study

    logging.getLogger("distributed").setLevel(logging.ERROR)  # no INFO lines as clusters close
    spec = dataclasses.replace(load_tolerance_spec(spec_path), n=n_samples)
    warm = dataclasses.replace(spec, n=4, seed=spec.seed + 1)
    clusters, clients = {}, {}
    t = {1: [], 2: []}
    eff, load = [], []
    try:
        for nw in (1, 2):
            clusters[nw] = LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                                        dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
            clients[nw] = Client(clusters[nw])
            clients[nw].wait_for_workers(nw)
        with tempfile.TemporaryDirectory() as d:
            for nw in (1, 2):
                run_tolerance_study(warm, Path(d) / f"warm{nw}", client=clients[nw],
                                    progress=False, plots=False)
            for r in range(repeats):
                texts = {}
                for nw in (1, 2):
                    out = Path(d) / f"run{r}-{nw}"
                    t0 = time.perf_counter()
                    res = run_tolerance_study(spec, out, client=clients[nw], progress=False,
                                              plots=False)
                    t[nw].append(time.perf_counter() - t0)
                    assert res.n_computed == res.n_points, (res.n_computed, res.n_points)
                    texts[nw] = (out / "samples.csv").read_text()
                assert texts[1] == texts[2], "1 and 2 workers gave different samples"
                load.append(os.getloadavg()[0])
                eff.append(two_core_efficiency())
                print(f"[bench] tolerances repeat {r + 1}/{repeats}: 1 worker {t[1][-1]:.1f} s, "
                      f"2 workers {t[2][-1]:.1f} s, load {load[-1]:.2f}", file=sys.stderr)
    finally:
        for nw in clients:
            clients[nw].close()
            clusters[nw].close()
    out = {**spread("tolerances_speedup_2_workers", [a / b for a, b in zip(t[1], t[2])]),
           **spread("tolerances_seconds_1_worker", t[1]),
           **spread("tolerances_seconds_2_workers", t[2]),
           **spread("tolerances_samples_per_s_2_workers", [n_samples / b for b in t[2]]),
           **spread("host_two_core_efficiency_tolerances", eff),
           "tolerances_load_avg_1min": statistics.median(load),
           "tolerances_n_samples": n_samples, "tolerances_repeats": repeats,
           "tolerances_design": spec.base.name}
    return {(k + suffix if not k.endswith(("_min", "_max")) else
             k[:-4] + suffix + k[-4:]): v for k, v in out.items()}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 1000
    rep = int(argv[1]) if len(argv) > 1 else 3
    spec = argv[2] if len(argv) > 2 else SPEC_DUAL
    r = bench_tolerances(n, rep, spec)
    k = "tolerances_speedup_2_workers"
    print(f"{r['tolerances_design']}: {n} samples, {rep} repeats interleaved, load average "
          f"{r['tolerances_load_avg_1min']:.2f}")
    for nw, key in ((1, "tolerances_seconds_1_worker"), (2, "tolerances_seconds_2_workers")):
        print(f"  {nw} worker{'s' if nw > 1 else ' '}: {r[key]:.1f} s "
              f"({r[key + '_min']:.1f}–{r[key + '_max']:.1f})")
    print(f"  speedup 2 vs 1 workers: {r[k]:.2f}x ({r[k + '_min']:.2f}–{r[k + '_max']:.2f}); "
          f"target >= 1.7x")
    print(f"  host probe, two cores at once vs alone: {r['host_two_core_efficiency_tolerances']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
