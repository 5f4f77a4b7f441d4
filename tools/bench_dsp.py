"""Benchmark of the fused demodulation kernel against numpy mixing + ``scipy.signal.sosfilt``.

Usage: ``python tools/bench_dsp.py [seconds] [fs_hz]``; or call :func:`bench_demod`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script from a checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dsp.demod import PhaseDemodulator, reference_chain  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_time, spread  # noqa: E402


def bench_demod(seconds: float = 60.0, fs_hz: float = 1e4, repeats: int = 5,
                cutoff_hz: float = 5.0, order: int = 4, decimation: int = 100,
                seed: int = 0) -> dict:
    """Time the fused :class:`~dsp.demod.PhaseDemodulator` and :func:`~dsp.demod.reference_chain`
    on the same synthetic signals (88 Hz carrier, small quadrature part, noise), side by side.

    numba is warmed up first; each variant runs ``repeats`` times alternately and the medians are
    reported.

    Returns
    -------
    dict
        ``n_samples``, ``fused_s``, ``reference_s`` (median wall times of one pass),
        ``fused_ns_per_sample``, ``reference_ns_per_sample``, ``speedup`` (median over the
        repeats of reference / fused, timed next to each other; ``speedup_min``/``_max``),
        ``realtime_factor_fused`` (signal seconds per wall second) and ``max_abs_dphi_diff``.
    """
    n = int(round(seconds * fs_hz))
    rng = np.random.default_rng(seed)
    theta = np.mod(2 * np.pi * 88.0 * np.arange(n) / fs_hz, 2 * np.pi)
    a = np.cos(theta) + 1e-3 * rng.standard_normal(n)
    b = 1e-3 * np.sin(theta) + 1e-3 * rng.standard_normal(n)
    demod = PhaseDemodulator(fs_hz, cutoff_hz, order, decimation)
    demod.process(a[:1000], b[:1000], theta[:1000])  # numba warm-up (compile or load cache)

    out = {}

    def fused():
        demod.reset()
        out["fused"] = demod.process(a, b, theta)

    def ref():
        out["ref"] = reference_chain(a, b, theta, fs_hz, cutoff_hz, order, decimation)

    fused()
    ref()
    t_f, t_r = [], []
    for _ in range(repeats):  # interleave so both see the same machine load
        t_f.append(median_time(fused, 1))
        t_r.append(median_time(ref, 1))
    tf, tr = float(np.median(t_f)), float(np.median(t_r))
    ratios = [r / f for r, f in zip(t_r, t_f)]  # per repeat, the two timed next to each other
    return {
        "speedup_min": float(np.min(ratios)),
        "speedup_max": float(np.max(ratios)),
        "n_samples": n,
        "fused_s": tf,
        "reference_s": tr,
        "fused_ns_per_sample": tf / n * 1e9,
        "reference_ns_per_sample": tr / n * 1e9,
        "speedup": float(np.median(ratios)),
        "realtime_factor_fused": seconds / tf,
        "max_abs_dphi_diff": float(np.max(np.abs(out["fused"].dphi - out["ref"].dphi))),
    }


def bench_psd_generator(seconds: float = 60.0, fs_hz: float = 1e4, repeats: int = 5,
                        chunk_s: float = 4.0) -> dict:
    """The PSD casing generator as a run uses it (the flat 10–500 Hz PSD, 4 s chunks): drawn
    at fs/8 and interpolated (the default) against the full-rate blocks (``nfft`` given, as
    before the interpolation), interleaved; ns per sample and the ratio per repeat."""
    from dsp.generators import PsdNoise
    from vmeter.frequency import transfer

    f, p = transfer.flat_psd(0.1492)
    n = int(round(seconds * fs_hz))
    chunk = int(round(chunk_s * fs_hz))
    gens = {"interpolated": PsdNoise(f, p, fs_hz, seed=1),
            "full_rate": PsdNoise(f, p, fs_hz, seed=1, nfft=32768)}
    out = np.empty(chunk)

    def timed(g):
        g.reset()
        t = time.perf_counter()
        for _ in range(n // chunk):
            g.generate(chunk, out=out)
        return (time.perf_counter() - t) / (n // chunk * chunk) * 1e9

    for g in gens.values():
        timed(g)  # compile / load the kernels
    ns = {k: [] for k in gens}
    for _ in range(repeats):
        for k, g in gens.items():
            ns[k].append(timed(g))
    return {**spread("psd_generator_ns_per_sample", ns["interpolated"]),
            **spread("psd_generator_full_rate_ns_per_sample", ns["full_rate"]),
            **spread("psd_generator_speedup_interpolated",
                     [b / a for a, b in zip(ns["interpolated"], ns["full_rate"])]),
            "psd_generator_interpolation": gens["interpolated"].interpolation}


if __name__ == "__main__":
    args = [float(v) for v in sys.argv[1:3]]
    res = bench_demod(*args)
    for k, v in res.items():
        print(f"{k:26s} {v:.6g}")
