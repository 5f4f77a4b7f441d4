"""``vmeter study``, ``vmeter site``, ``vmeter optimize``: design and site studies on Dask."""

from __future__ import annotations

import math
from pathlib import Path

from vmeter.cli import _args
from vmeter.errors import VmeterError, check_duration_s
from vmeter.files import dumps_json


def register(sub) -> None:
    """Add ``vmeter study``, ``site`` and ``optimize`` to the command parsers."""
    p = sub.add_parser("study", help="evaluate a grid or random sample of designs against floor spectra (Dask)",
                       description="Evaluate the designs of a study spec (TOML) against floor spectra on a "
                                   "Dask cluster; results are appended to DIR/results.csv as they arrive and "
                                   "an interrupted study resumes where it stopped.")
    p.add_argument("spec", help="study spec TOML (see examples/studies/)")
    p.add_argument("--out", help="output directory (default: ./<spec name>-study)")
    _cluster_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    _compensate_args(p, default=None)
    p.set_defaults(func=_study)

    p = sub.add_parser("site", help="predicted flow error of designs on a measured floor",
                       description="VC class of a floor (recording or PSD CSV) and, per design, the "
                                   "predicted flow error and the frequencies that dominate it.")
    p.add_argument("floor", help="floor recording (.mcap), PSD CSV (frequency_hz,psd) or a curve name")
    p.add_argument("--design", action="append", default=[], metavar="FILE",
                   help="design TOML (repeatable; default: the default design)")
    p.add_argument("--axis", default="ay", help="casing axis of the floor acceleration (default ay)")
    p.add_argument("--json", action="store_true", help="print JSON on stdout")
    _compensate_args(p)
    p.set_defaults(func=_site)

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
    _cluster_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    _compensate_args(p)
    p.set_defaults(func=_optimize)


def _compensate_args(p, default="off") -> None:
    p.add_argument("--compensate", choices=["off", "model"], default=default,
                   help="rank with vibration compensation: what the model filter leaves with each "
                        "design's casing accelerometer" + (" (default: the spec's, else off)"
                                                          if default is None else " (default off)"))
    p.add_argument("--youngs-error", type=float, default=None, metavar="REL",
                   help="with --compensate model: the filter's model has Young's modulus off by REL "
                        "(a stated mismatch; default 0)")


def _compensation(args, base=None) -> tuple[str | None, float | None]:
    e = _args.youngs_error(args.youngs_error, args.compensate)
    if args.compensate == "model" and base is not None and base.accelerometer is None:
        raise VmeterError(f"--compensate: design {base.name!r} has no [accelerometer]")
    return args.compensate, e


def _cluster_args(p) -> None:
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="use this Dask scheduler")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")


def _check_workers(args, command: str) -> None:
    args.workers = _args.local_workers(args.workers, command, args.scheduler)


def _study(args) -> int:
    from vmeter.studies.runner import run_study
    from vmeter.studies.spec import load_spec

    _check_workers(args, "study")
    spec = load_spec(args.spec)
    comp, err = _compensation(args, spec.base)
    if comp is not None or err is not None:
        import dataclasses

        spec = dataclasses.replace(
            spec, compensate=comp if comp is not None else spec.compensate,
            compensate_youngs_error=err if err is not None else spec.compensate_youngs_error)
    out = Path(args.out) if args.out else Path(f"{Path(args.spec).stem}-study")
    res = run_study(spec, out, scheduler=args.scheduler, workers=args.workers,
                    progress=not args.json, plots=not args.no_plots)
    summary = res.summary()
    if args.json:
        print(dumps_json(summary))
        return 0
    print(f"{spec.name}: {res.n_points} points ({res.n_done_before} already done, "
          f"{res.n_computed} computed), {summary['valid']} valid -> {res.results_path}")
    col = f"flow_error_kg_s:{res.primary}"
    print(f"Pareto front ({res.primary}): {len(res.pareto)} designs")
    for r in res.pareto:
        params = ", ".join(f"{k}={r[k]:.4g}" for k in (p.key for p in spec.parameters))
        print(f"  S={r['sensitivity_rad_s_kg']:.4g} rad·s/kg  error={r[col] * 3.6e6:.4g} g/h  {params}")
    return 0


def _site(args) -> int:
    from vmeter.model.design import load_design
    from vmeter.model.modal import AXES
    from vmeter.studies.floor_spectra import load_spectrum
    from vmeter.studies.site import assess_site

    if args.axis not in AXES:
        raise VmeterError(f"--axis: unknown casing axis {args.axis!r} (use one of {', '.join(AXES)})")
    spectrum = load_spectrum(args.floor, args.axis)
    designs = [(d, load_design(d)) for d in args.design] or [("default", load_design(None))]
    for _, d in designs:
        comp, err = _compensation(args, d)
    rep = assess_site(spectrum, designs, args.axis, comp, err or 0.0)
    if args.json:
        print(dumps_json(rep))
        return 0
    print(f"floor {rep['spectrum']}: {rep['rms_m_s2']:.3g} m/s² RMS, class {rep['vc_class']} "
          f"(margin {rep['vc_margin']:.3g}x)")
    if comp == "model":
        print(f"  with model vibration compensation (filter's Young's modulus off by {err or 0:g})")
    for d in rep["designs"]:
        bands = ", ".join(f"{b['centre_hz']:g} Hz {100 * b['share']:.0f}%" for b in d["bands"])
        print(f"  {d['design']}: error {d['flow_error_g_h']:.4g} g/h RMS "
              f"({100 * d['full_scale_fraction']:.3g}% of full scale), σΔφ {d['sigma_dphi_rad'] * 1e3:.4g} mrad, "
              f"S {d['sensitivity_rad_s_kg']:.4g} rad·s/kg")
        print(f"    90% of it between {d['f05_hz']:.1f} and {d['f95_hz']:.1f} Hz (median {d['f50_hz']:.1f} Hz, "
              f"peak {d['peak_hz']:.1f} Hz); bands: {bands}")
    return 0


def _optimize(args) -> int:
    from vmeter.frequency.transfer import sensitivity
    from vmeter.model import build_model
    from vmeter.model.design import load_design
    from vmeter.studies.floor_spectra import load_spectrum
    from vmeter.studies.optimize import DEFAULT_BOUNDS, Problem, optimize_design, time_domain_check
    from vmeter.studies.runner import dask_client

    _check_workers(args, "optimize")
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
    comp, err = _compensation(args, base)
    sp = load_spectrum(args.spectrum)
    s_min = args.min_sensitivity if args.min_sensitivity is not None else float(sensitivity(build_model(base)))
    problem = Problem(base=base, keys=tuple(DEFAULT_BOUNDS), bounds=tuple(DEFAULT_BOUNDS.values()),
                      spectrum=(sp.name, sp.f_hz, sp.psd), min_sensitivity=s_min,
                      min_separation_hz=args.min_separation, max_f_act_hz=args.max_f_act,
                      compensate=comp, compensate_youngs_error=err or 0.0)
    with dask_client(args.scheduler, args.workers) as client:
        res = optimize_design(problem, client, maxiter=args.maxiter, popsize=args.popsize, seed=args.seed)
    col = f"flow_error_kg_s:{sp.name}"
    check = None
    if args.check_duration > 0:
        check = time_domain_check(res.design, problem.spectrum, res.row[col], duration_s=args.check_duration,
                                  seed=args.seed, compensate=comp, youngs_error_rel=err or 0.0)
    tmp = out.with_suffix(".toml.tmp")
    tmp.write_text(f"# vmeter optimize: {sp.name}, S >= {s_min:.4g} rad·s/kg\n" + res.design.to_toml() + "\n")
    tmp.replace(out)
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
