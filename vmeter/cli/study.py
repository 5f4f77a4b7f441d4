"""``vmeter study``: the designs of a study spec against floor spectra on Dask, resumable."""

from __future__ import annotations

from pathlib import Path

from vmeter.cli import _studies
from vmeter.files import dumps_json


def register(sub) -> None:
    """Add ``vmeter study`` to the command parsers."""
    p = sub.add_parser("study", help="evaluate a grid or random sample of designs against floor spectra (Dask)",
                       description="Evaluate the designs of a study spec (TOML) against floor spectra on a "
                                   "Dask cluster; results are appended to DIR/results.csv as they arrive and "
                                   "an interrupted study resumes where it stopped.")
    p.add_argument("spec", help="study spec TOML (see examples/studies/)")
    p.add_argument("--out", help="output directory (default: ./<spec name>-study)")
    _studies.cluster_flags(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    _studies.compensate_flags(p, default=None)
    p.set_defaults(func=_study)


def _study(args) -> int:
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

