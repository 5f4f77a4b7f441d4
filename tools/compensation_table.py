"""Vibration compensation under Table 1 experiment 4's disturbance: the reduction of the RMS Δφ
(time domain) for the four cases of :mod:`vmeter.experiments.compensation_trial`, model and
adaptive side by side, beside the frequency-domain estimate (Eq 16 with T_res = T_true − T_model·H_acc plus the accelerometer
noise through T_model).

    tools/compensation_table.py [--periods N] [--json] [--range {unlimited,design,both}]

The runs have the displacement sensors' noise off (the RMS Δφ is the vibration's alone).
``--range unlimited`` (default) takes the sensors' range away, as Table 1's no-range runs do:
experiment 4 puts ~4 % of the samples of the shipped design at its 85 µm range, and what the
clip does to s1, s2 is not a linear function of the casing acceleration, so no filter removes
it; ``design`` keeps it (``both`` prints both tables).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import dataclasses  # noqa: E402

import numpy as np  # noqa: E402

from vmeter.experiments.compensation_trial import (  # noqa: E402
    compensation_table,
    exp4_estimate,
    run_exp4,
    unlimited_range,
)
from vmeter.instrument.compensation import CompensationConfig  # noqa: E402
from vmeter.model import build_model, default_design  # noqa: E402
from vmeter.model.design import Accelerometer  # noqa: E402


def _db(x: float) -> str:
    return f"{x:7.1f}" if x < 1e3 else "   >300"


def print_table(rows, title: str, file=sys.stdout) -> None:
    print(title, file=file)
    print(f"  uncompensated RMS dphi {rows[0].rms_off_rad * 1e3:.4f} mrad "
          f"(Eq 16: {rows[0].estimate_off_rad * 1e3:.4f} mrad); window ends "
          f"{rows[0].window_end_after_lock_s:.1f} s after lock", file=file)
    head = (f"  {'case':<36} {'model':>7} {'adapt.':>7} {'adapt.0':>7}   "
            f"{'est. model':>10} {'est./time':>9}")
    print(head, file=file)
    print("  " + "-" * (len(head) - 2), file=file)
    for r in rows:
        ratio = "-" if r.estimate_model_rad == 0 else f"{r.estimate_ratio:9.3f}"
        print(f"  {r.case:<36} {_db(r.model_db)} {_db(r.adaptive_db)} {_db(r.adaptive_zero_db)}   "
              f"{_db(r.estimate_db):>10} {ratio:>9}", file=file)
    print("  (dB = 20·log10(RMS off / RMS compensated); adapt.: adaptive started from the "
          "model's weights, adapt.0: from zero)", file=file)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=1,
                    help="measurement periods of the multisine (~20 s each; default 1)")
    ap.add_argument("--range", choices=["unlimited", "design", "both"], default="both")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.periods < 1:
        print("compensation_table: --periods must be >= 1", file=sys.stderr)
        return 2
    design = default_design()
    model = build_model(design)
    out = {}
    t0 = time.perf_counter()
    variants = {"unlimited": [("unlimited", unlimited_range(design))],
                "design": [("design", design)],
                "both": [("unlimited", unlimited_range(design)), ("design", design)]}[args.range]
    for label, d in variants:
        out[label] = compensation_table(d, model=model, periods=args.periods)
    if args.json:
        print(json.dumps({k: [r.as_dict() for r in v] for k, v in out.items()}, indent=2))
        return 0
    titles = {"unlimited": "Table 1 experiment 4 (0.149 m/s2 RMS on a_y), sensors without range limit",
              "design": "Table 1 experiment 4, sensors with the design's 85 um range (exp 4 clips)"}
    for label, rows in out.items():
        print_table(rows, titles[label])
        print()
    if args.range != "design":
        # beyond the four cases: an accelerometer the model filter takes as ideal
        acc = Accelerometer(axes=("ay", "rz"), bandwidth_hz=200.0, gain_error=0.01)
        d = dataclasses.replace(unlimited_range(design), accelerometer=acc)
        off = run_exp4(d, None, model=model, periods=args.periods).rms_rad
        r = {k: run_exp4(d, CompensationConfig(k), model=model, periods=args.periods).rms_rad
             for k in ("model", "adaptive")}
        est = exp4_estimate(model, model, d)["sigma_compensated_rad"]
        print("Accelerometer on ay, rz with a 200 Hz 2nd-order low-pass and +1 % gain, exact model "
              "(no range limit):")
        print(f"  model {20 * np.log10(off / r['model']):.1f} dB, adaptive "
              f"{20 * np.log10(off / r['adaptive']):.1f} dB; estimate of the model filter "
              f"{20 * np.log10(off / est):.1f} dB (est./time {est / r['model']:.3f})")
        print()
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
