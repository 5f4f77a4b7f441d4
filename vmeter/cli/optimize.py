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
    p.add_argument("--max-rise-s", type=float, metavar="S",
                   help="upper bound on the reading's 10-90 %% rise time to a flow step, s "
                        "(default: the base design's, when the filter varies)")
    p.add_argument("--fixed-filter", action="store_true",
                   help="keep the base design's demodulation filter (default: its cut-off, order "
                        "and notches are design variables); the Pareto front still spans the "
                        "filters the next four flags give")
    p.add_argument("--cutoff-range", metavar="LO,HI", default="1,20",
                   help="bounds of the low-pass cut-off, Hz (default 1,20)")
    p.add_argument("--order-range", metavar="LO,HI", default="1,8",
                   help="bounds of the low-pass order (default 1,8)")
    p.add_argument("--notches", type=int, default=2, metavar="N",
                   help="on/off notches at the N nearest leak offsets |f_i - f_act| (default 2; 0: none)")
    p.add_argument("--notch-q", type=float, default=5.0, metavar="Q",
                   help="quality factor of the notches (default 5)")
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
    from vmeter.assessment.findings import as_dicts
    from vmeter.cli._verdicts import print_findings
    from vmeter.frequency.reading_response import reading_rise_time_s
    from vmeter.frequency.transfer import sensitivity
    from vmeter.model import build_model
    from vmeter.model.design import load_design
    from vmeter.studies.floor_spectra import load_spectrum
    from vmeter.studies.optimize import (
        DEFAULT_BOUNDS,
        Problem,
        filter_front,
        findings,
        optimize_design,
        step_check,
        time_domain_check,
    )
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
    if args.max_rise_s is not None and not (math.isfinite(args.max_rise_s) and args.max_rise_s > 0):
        raise VmeterError(f"--max-rise-s: must be a time > 0 s, got {args.max_rise_s}")
    space = _filter_space(args)  # (with --fixed-filter: the front's filters only)
    base = load_design(args.base)
    from vmeter.frequency.design_check import check_design

    check_design(base)  # the check every command makes when it loads a design
    if space.cutoff_hz[1] >= base.electronics.output_rate_hz / 2:
        raise VmeterError(f"--cutoff-range: must stay below half the output rate "
                          f"({base.electronics.output_rate_hz / 2:g} Hz), got {space.cutoff_hz[1]:g}")
    comp, err = _studies.compensation(args, base)
    base_model = build_model(base)
    sp = load_spectrum(args.spectrum, "ay", (base_model,))
    s_min = args.min_sensitivity if args.min_sensitivity is not None else float(sensitivity(base_model))
    max_rise = args.max_rise_s
    if max_rise is None and not args.fixed_filter:
        max_rise = reading_rise_time_s(base_model)
    problem = Problem(base=base, keys=tuple(DEFAULT_BOUNDS), bounds=tuple(DEFAULT_BOUNDS.values()),
                      spectrum=(sp.name, sp.f_hz, sp.psd, sp.log), min_sensitivity=s_min,
                      min_separation_hz=args.min_separation, max_f_act_hz=args.max_f_act,
                      compensate=comp, compensate_youngs_error=err or 0.0,
                      filter=None if args.fixed_filter else space, max_rise_s=max_rise)
    problem.check_spectrum()  # a floor that cannot tell the base design's error: one line
    with dask_client(args.scheduler, args.workers, args.scheduler_timeout) as client:
        res = optimize_design(problem, client, maxiter=args.maxiter, popsize=args.popsize, seed=args.seed)
    col = f"flow_error_kg_s:{sp.name}"
    _, front = filter_front(problem, res.design, space=space)
    check = step = None
    if args.check_duration > 0 and res.row["valid"]:  # (the meter refuses an invalid one)
        check = time_domain_check(res.design, problem.spectrum, res.row[col], duration_s=args.check_duration,
                                  seed=args.seed, compensate=comp, youngs_error_rel=err or 0.0)
        step = step_check(res.design)
    found = findings(problem, res.design)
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
        "max_rise_s": max_rise,
        "filter_varies": not args.fixed_filter,
        "filter_space": {"cutoff_hz": list(space.cutoff_hz), "order": list(space.order),
                         "n_notches": space.n_notches, "notch_q": space.notch_q},
        "pareto_front": [_front_row(r, col) for r in front],
        "step_response": step,
        "warnings": as_dicts(found),
    }
    for key, row in (("base", res.base_row), ("best", res.row)):
        summary[key] |= {k: row[k] for k in ("rise_time_s", "overshoot", "lpf_cutoff_hz",
                                             "lpf_order", "lpf_notches_hz")}
        summary[key]["sigma_dphi_rad"] = row[f"sigma_dphi_rad:{sp.name}"]
    if args.json:
        print(dumps_json(summary))
    else:
        print(f"base: S {res.base_row['sensitivity_rad_s_kg']:.4g} rad·s/kg, error {res.base_row[col] * 3.6e6:.4g} g/h")
        print(f"best: S {res.row['sensitivity_rad_s_kg']:.4g} rad·s/kg, error {res.row[col] * 3.6e6:.4g} g/h "
              f"({res.improvement:.2f}x lower), {res.n_evaluations} evaluations -> {out}")
        print("  " + ", ".join(f"{k}={v:.4g}" for k, v in res.overrides.items()))
        for key, row in (("base", res.base_row), ("best", res.row)):
            print(f"{key} filter: {_filter_text(row)}")
        if max_rise is not None:
            print(f"  rise time <= {max_rise * 1e3:.4g} ms")
        _print_front(front, col, res.row)
        if check is not None:
            print(f"time domain ({check['duration_s']:g} s): {check['simulated_kg_s'] * 3.6e6:.4g} g/h, "
                  f"{check['ratio']:.3f}x the prediction ({'within' if check['within_15pct'] else 'NOT within'} 15%)")
        if args.check_duration > 0 and not res.row["valid"]:
            print(f"time domain: not run (the best design is not valid: {res.row['reason']})")
        if step is not None:
            print(f"flow step (time domain, 4 steps): rise {step['simulated_rise_s'] * 1e3:.4g} ms, "
                  f"{step['ratio']:.4f}x the prediction ({'within' if step['within_2pct'] else 'NOT within'} 2%)")
        print_findings(found)
    return 0


def _pair(text: str, flag: str, kind=float):
    try:
        lo, hi = (kind(v) for v in text.split(","))
    except ValueError:
        raise VmeterError(f"{flag}: must be LO,HI, got {text!r}") from None
    return lo, hi


def _filter_space(args):
    from vmeter.studies.optimize import FilterSpace

    cut = _pair(args.cutoff_range, "--cutoff-range")
    order = _pair(args.order_range, "--order-range", int)
    try:
        return FilterSpace(cutoff_hz=cut, order=order, n_notches=args.notches, notch_q=args.notch_q)
    except VmeterError as exc:
        flag = {"cut-off range": "--cutoff-range", "order range": "--order-range",
                "notches": "--notches", "notch Q": "--notch-q"}[str(exc).split(":")[0]]
        raise VmeterError(f"{flag}:{str(exc).split(':', 1)[1]}") from None


def _filter_text(row) -> str:
    notches = row["lpf_notches_hz"]
    n = ", notches at " + ", ".join(f"{f:.4g}" for f in notches) + " Hz" if notches else ", no notches"
    return (f"{row['lpf_cutoff_hz']:.4g} Hz, order {row['lpf_order']}{n}; rise time "
            f"{row['rise_time_s'] * 1e3:.4g} ms, overshoot {row['overshoot'] * 100:.3g} %")


def _front_row(row, col) -> dict:
    name = col.split(":", 1)[1]
    return {k: row.get(k) for k in ("lpf_cutoff_hz", "lpf_order", "lpf_notches_hz", "rise_time_s",
                                    "overshoot", "within_max_rise", "sensitivity_rad_s_kg")} | {
        "sigma_dphi_rad": row[f"sigma_dphi_rad:{name}"], "flow_error_kg_s": row[col]}


def _print_front(front, col, best) -> None:
    """The Pareto front as a table: each point at least 2 % below the last one shown."""
    shown, last = [], math.inf
    for r in front:
        if r[col] <= 0.98 * last or r is front[-1]:
            shown.append(r)
            last = r[col]
    name = col.split(":", 1)[1]
    print(f"Pareto front, sigma_dphi vs rise time (the best geometry; {len(shown)} of "
          f"{len(front)} points, --json has all):")
    print("   rise ms  overshoot  sigma_dphi mrad  error g/h  filter")
    for r in shown:
        mark = "*" if r.get("within_max_rise", True) else " "
        notches = ",".join(f"{f:.4g}" for f in r["lpf_notches_hz"]) or "-"
        print(f"  {mark}{r['rise_time_s'] * 1e3:7.4g}  {r['overshoot'] * 100:7.3g} %  "
              f"{r[f'sigma_dphi_rad:{name}'] * 1e3:15.4g}  {r[col] * 3.6e6:9.4g}  "
              f"{r['lpf_cutoff_hz']:.3g} Hz order {r['lpf_order']}, notches {notches}")
    print("  (* within the rise-time bound)")
