"""Benchmark of the model: FE assembly + modal reduction, and Eq 16 on 10⁴ frequencies.

Usage: ``python tools/bench_model.py [repeats]``; or call :func:`bench_model`.
Targets: ``build_model_s`` < 2 s (default design), ``eq16_10k_s`` < 20 ms.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script from a checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vmeter.frequency import transfer  # noqa: E402
from vmeter.model import build_model, default_design  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import spread, times  # noqa: E402

TARGETS = {"build_model_s": 2.0, "eq16_10k_s": 0.020}




def bench_model(repeats: int = 5) -> dict:
    """Wall times of the model's two hot paths (medians, with ``_min`` and ``_max``).

    Returns
    -------
    dict
        ``build_model_s``: :func:`vmeter.model.build_model` of the default design (FE assembly,
        flow pre-stress solve, eigen-solve, reduction, mode classification);
        ``eq16_10k_s``: :func:`vmeter.frequency.transfer.sigma_dphi` (with demodulation) of a flat
        10–500 Hz PSD given on 10⁴ frequencies, the model already built;
        ``n_dof``, ``n_modes``, ``eq16_grid_points`` and the ``targets``.
    """
    design = default_design()
    model = build_model(design)  # warm-up (imports, caches)
    build_s = times(lambda: build_model(design), repeats)
    f = np.linspace(10.0, 500.0, 10_000)
    psd = np.full(f.size, 0.1492**2 / 490.0)
    transfer.sigma_dphi(model, f, psd)  # warm-up
    eq16_s = times(lambda: transfer.sigma_dphi(model, f, psd), max(repeats, 11))
    return {
        **spread("build_model_s", build_s),
        **spread("eq16_10k_s", eq16_s),
        "n_dof": int(model.fe.M.shape[0]),
        "n_modes": model.n_modes,
        "eq16_grid_points": int(transfer.integration_grid(model, f).size),
        "targets": dict(TARGETS),
    }


if __name__ == "__main__":
    r = bench_model(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
    print(json.dumps(r, indent=2))
