"""``vmeter study``: the designs of a study spec against floor spectra on Dask, resumable;
``vmeter study --tolerances SPEC``: the distribution of S and σ_Δφ over drawn manufacturing
tolerances."""

from __future__ import annotations

from pathlib import Path

from vmeter.cli import _studies
from vmeter.files import dumps_json


def register(sub) -> None:
    """Add ``vmeter study`` to the command parsers."""
    p = sub.add_parser("study", help="evaluate a grid or random sample of designs against floor spectra (Dask)",
                       description="Evaluate the designs of a study spec (TOML) against floor spectra on a "
                                   "Dask cluster; results are appended to DIR/results.csv as they arrive and "
                                   "an interrupted study resumes where it stopped.  With --tolerances: "
                                   "draw manufacturing tolerances for N samples of one design and give the "
                                   "distribution of S and sigma_dphi on a floor and the share that fails "
                                   "the spec's limits.")
    p.add_argument("spec", nargs="?", help="study spec TOML (see examples/studies/)")
    p.add_argument("--tolerances", metavar="SPEC",
                   help="a tolerance spec TOML instead (see examples/studies/tolerances.toml)")
    p.add_argument("--out", help="output directory (default: ./<spec name>-study)")
    _studies.cluster_flags(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    _studies.compensate_flags(p, default=None)
    p.set_defaults(func=_study)


def _study(args) -> int:
    from vmeter.errors import VmeterError

    if (args.spec is None) == (args.tolerances is None):
        raise VmeterError("give a study spec or --tolerances SPEC (one of them)")
    if args.tolerances is not None:
        return _tolerances(args)
    from vmeter.studies.runner import run_study
    from vmeter.studies.spec import load_spec

    _studies.check_workers(args, "study")
    spec = load_spec(args.spec)
    from vmeter.frequency.design_check import check_design

    check_design(spec.base)  # the check every command makes when it loads a design
    comp, err = _studies.compensation(args, spec.base)
    if comp is not None or err is not None:
        import dataclasses

        spec = dataclasses.replace(
            spec, compensate=comp if comp is not None else spec.compensate,
            compensate_youngs_error=err if err is not None else spec.compensate_youngs_error)
    out = Path(args.out) if args.out else Path(f"{Path(args.spec).stem}-study")
    res = run_study(spec, out, scheduler=args.scheduler, workers=args.workers,
                    progress=not args.json, plots=not args.no_plots,
                    scheduler_timeout_s=args.scheduler_timeout)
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



def _tolerances(args) -> int:
    import dataclasses

    from vmeter.cli import _verdicts
    from vmeter.frequency.design_check import check_design
    from vmeter.studies.tolerances import load_tolerance_spec, run_tolerance_study

    _studies.check_workers(args, "study")
    spec = load_tolerance_spec(args.tolerances)
    check_design(spec.base)
    comp, err = _studies.compensation(args, spec.base)
    if comp is not None:
        spec = dataclasses.replace(spec, compensate=comp, compensate_youngs_error=err or 0.0)
    out = Path(args.out) if args.out else Path(f"{Path(args.tolerances).stem}-study")
    res = run_tolerance_study(spec, out, scheduler=args.scheduler, workers=args.workers,
                              progress=not args.json, plots=not args.no_plots,
                              scheduler_timeout_s=args.scheduler_timeout)
    rep = res.report()
    if args.json:
        print(dumps_json(rep))
        return 0
    print(f"{spec.name}: {rep['n']} samples of {rep['design']} on {rep['floor']} "
          f"({res.n_done_before} points already done, {res.n_computed} computed), "
          f"{rep['valid']} valid -> {out}")
    nom = rep["nominal"]

    def line(label, d, scale, unit, nominal=None):
        if d["median"] is None:
            return f"  {label:<11s} no valid sample"
        n = f"nominal {nominal * scale:.4g}  " if nominal is not None else ""
        return (f"  {label:<11s} {n}median {d['median'] * scale:.4g}  P5 {d['p05'] * scale:.4g}  "
                f"P95 {d['p95'] * scale:.4g} {unit}")

    print(line("S", rep["sensitivity_rad_s_kg"], 1.0, "rad·s/kg", nom["sensitivity_rad_s_kg"]))
    print(line("|S-S0|/S0", rep["sensitivity_deviation_rel"], 100.0, "%"))
    print(line("sigma_dphi", rep["sigma_dphi_rad"], 1e6, "µrad", nom["sigma_dphi_rad"]))
    print(line("flow error", rep["flow_error_kg_s"], 3.6e6, "g/h", nom["flow_error_kg_s"]))
    f = rep["fail"]
    limits = ", ".join(f"{k} {v:g}" for k, v in rep["limits"].items()) or "no limits: invalid only"
    by = ", ".join(f"{v} {k}" for k, v in f["by_limit"].items() if v)
    print(f"  fail: {f['count']} of {rep['n']} = {100 * f['share']:.3g} % (95 %: "
          f"{100 * f['ci95'][0]:.3g}–{100 * f['ci95'][1]:.3g} %, {f['interval']})"
          f"{': ' + by if by else ''}  [{limits}]")
    _verdicts.print_findings(res.findings)
    return 0
