"""``vmeter optimize``: a design with less vibration flow error (differential evolution on
Dask), checked in the time domain and written as a design TOML."""

from __future__ import annotations

import math
from pathlib import Path

from vmeter.cli import _args, _studies
from vmeter.errors import VmeterError, check_duration_s
from vmeter.files import dumps_json, write_text_atomic


def register(sub) -> None:
    """Add ``vmeter optimize`` to the command parsers."""
    p = sub.add_parser("optimize", help="find a design with less vibration error (differential evolution on Dask)",
                       description="Minimise the vibration flow error σΔφ/S on a floor spectrum under "
                                   "S ≥ --min-sensitivity, mode separation and geometry bounds; check the "
                                   "best design with a time-domain run and write it as a design TOML.")
    p.add_argument("--spectrum", default="VC-C", help="curve name, PSD CSV or recording (default VC-C)")
    p.add_argument("--base", help="base design TOML (default: the default design)")
    p.add_argument("--min-sensitivity", type=float, metavar="RAD_S_KG",
                   help="lower bound on S, rad·s/kg (default: the base design's S)")
    p.add_argument("--min-separation", type=float, default=10.0, metavar="HZ",
                   help="no other mode within this of f_act (default 10 Hz, at least 2× the LPF cut-off)")
    p.add_argument("--max-f-act", type=float, default=100.0, metavar="HZ",
                   help="upper bound on the actuation frequency (default 100 Hz: the flat part of the VC curves)")
    p.add_argument("--maxiter", type=int, default=15, help="generations (default 15)")
    p.add_argument("--popsize", type=int, default=8, help="population per variable (default 8)")
    p.add_argument("--seed", type=_args.seed, default=0)
    p.add_argument("--check-duration", type=float, default=60.0, metavar="S",
                   help="time-domain check length, s (0: skip; default 60)")
    p.add_argument("--out", default="optimized.toml", help="design TOML to write (default optimized.toml)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    _studies.cluster_flags(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    _studies.compensate_flags(p)
    p.set_defaults(func=_optimize)


def _optimize(args) -> int:
    from vmeter.frequency.transfer import sensitivity
    from vmeter.model import build_model
    from vmeter.model.design import load_design
    from vmeter.studies.floor_spectra import load_spectrum
    from vmeter.studies.optimize import DEFAULT_BOUNDS, Problem, optimize_design, time_domain_check
    from vmeter.studies.runner import dask_client

    _studies.check_workers(args, "optimize")
    out = Path(args.out)
    if out.exists() and not args.force:
        raise VmeterError(f"--out {out}: exists (use --force to overwrite)")
    if out.suffix.lower() != ".toml":
        raise VmeterError(f"--out {out}: must be a .toml file")
    if args.maxiter < 1 or args.popsize < 2:
        raise VmeterError("--maxiter must be >= 1 and --popsize >= 2")
    if args.min_sensitivity is not None and not (math.isfinite(args.min_sensitivity) and args.min_sensitivity >= 0):
        raise VmeterError(f"--min-sensitivity: must be a number >= 0, got {args.min_sensitivity}")
    # checked before the search (minutes of it), not after
    if not (math.isfinite(args.min_separation) and args.min_separation >= 0):
        raise VmeterError(f"--min-separation: must be a number of Hz >= 0, got {args.min_separation}")
    if not (math.isfinite(args.max_f_act) and args.max_f_act > 0):
        raise VmeterError(f"--max-f-act: must be a frequency > 0 Hz, got {args.max_f_act}")
    if args.check_duration != 0:  # 0 skips the time-domain check
        check_duration_s(args.check_duration, "--check-duration")
    base = load_design(args.base)
    from vmeter.frequency.design_check import check_design

    check_design(base)  # the check every command makes when it loads a design
    comp, err = _studies.compensation(args, base)
    sp = load_spectrum(args.spectrum, "ay", (build_model(base),))
    s_min = args.min_sensitivity if args.min_sensitivity is not None else float(sensitivity(build_model(base)))
    problem = Problem(base=base, keys=tuple(DEFAULT_BOUNDS), bounds=tuple(DEFAULT_BOUNDS.values()),
                      spectrum=(sp.name, sp.f_hz, sp.psd, sp.log), min_sensitivity=s_min,
                      min_separation_hz=args.min_separation, max_f_act_hz=args.max_f_act,
                      compensate=comp, compensate_youngs_error=err or 0.0)
    problem.check_spectrum()  # a floor that cannot tell the base design's error: one line
    with dask_client(args.scheduler, args.workers, args.scheduler_timeout) as client:
        res = optimize_design(problem, client, maxiter=args.maxiter, popsize=args.popsize, seed=args.seed)
    col = f"flow_error_kg_s:{sp.name}"
    check = None
    if args.check_duration > 0:
        check = time_domain_check(res.design, problem.spectrum, res.row[col], duration_s=args.check_duration,
                                  seed=args.seed, compensate=comp, youngs_error_rel=err or 0.0)
    write_text_atomic(out, f"# vmeter optimize: {sp.name}, S >= {s_min:.4g} rad·s/kg\n"
                      + res.design.to_toml() + "\n")
    summary = {
        "out": str(out), "spectrum": sp.name, "min_sensitivity_rad_s_kg": s_min,
        "overrides": res.overrides, "evaluations": res.n_evaluations, "message": res.message,
        "base": {"sensitivity_rad_s_kg": res.base_row["sensitivity_rad_s_kg"], "flow_error_kg_s": res.base_row[col]},
        "best": {"sensitivity_rad_s_kg": res.row["sensitivity_rad_s_kg"], "flow_error_kg_s": res.row[col],
                 "valid": res.row["valid"], "reason": res.row["reason"], "f_act_hz": res.row["f_act_hz"]},
        "improvement": res.improvement, "time_domain": check, "compensate": comp,
        "compensate_youngs_error": err or 0.0,
    }
    if args.json:
        print(dumps_json(summary))
    else:
        print(f"base: S {res.base_row['sensitivity_rad_s_kg']:.4g} rad·s/kg, error {res.base_row[col] * 3.6e6:.4g} g/h")
        print(f"best: S {res.row['sensitivity_rad_s_kg']:.4g} rad·s/kg, error {res.row[col] * 3.6e6:.4g} g/h "
              f"({res.improvement:.2f}x lower), {res.n_evaluations} evaluations -> {out}")
        print("  " + ", ".join(f"{k}={v:.4g}" for k, v in res.overrides.items()))
        if check is not None:
            print(f"time domain ({check['duration_s']:g} s): {check['simulated_kg_s'] * 3.6e6:.4g} g/h, "
                  f"{check['ratio']:.3f}x the prediction ({'within' if check['within_15pct'] else 'NOT within'} 15%)")
    return 0
