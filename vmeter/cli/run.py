"""``vmeter run``: run the virtual meter in the time domain."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from vmeter.cli import _args
from vmeter.errors import VmeterError, check_duration_s
from vmeter.files import dumps_json


def add_model_flags(p) -> None:
    """--design / --fluid / --flow, shared by the commands that build a meter."""
    p.add_argument("--design", metavar="FILE", type=Path,
                   help="meter design TOML (default: the shipped paper-like design)")
    p.add_argument("--fluid", metavar="NAME|KG_M3",
                   help="fluid in the tube: air, water, none, or a density in kg/m3")
    p.add_argument("--flow", metavar="KG_S", type=float, default=None,
                   help="true mass flow in kg/s (default: the design's)")


def load_design_from_args(args):
    """The design of ``--design``, ``--fluid`` and ``--flow``."""
    from vmeter.model.design import load_design

    d = load_design(args.design)
    if getattr(args, "fluid", None):
        d = d.with_fluid(args.fluid)
    if getattr(args, "flow", None) is not None:
        d = d.with_flow(args.flow)
    return d


def add_record_flags(p) -> None:
    """Add ``--record`` / ``--no-record`` to a command parser."""
    g = p.add_argument_group("recording")
    g.add_argument("--record", metavar="PATH", type=Path,
                   help="write the full-rate MCAP recording here (default: a new file under "
                        "recordings/runs/)")
    g.add_argument("--no-record", action="store_true", help="do not record")


def record_target(args):
    """The MCAP target of the flags: a path, None (the default place) or False."""
    if args.no_record and args.record:
        raise VmeterError("--record and --no-record exclude each other")
    return False if args.no_record else args.record


def view_options(args) -> dict:
    """Keyword arguments of :func:`vmeter.view.open_view` from the view flags."""
    # hold: when the run ends its live viewer keeps serving it (vmeter.view.serve_held)
    from vmeter.cli._flags import warner

    return dict(live=args.live, connect=args.connect, spawn=args.spawn, save=args.save,
                bind=args.bind, force=args.force, hold=args.live, warn=warner("run"))


def register(subparsers) -> None:
    """Add ``vmeter run`` to the command parsers."""
    from vmeter.cli.view import add_view_flags

    p = subparsers.add_parser(
        "run", help="run the virtual meter in the time domain",
        description="Run the virtual meter: the discretised tube, the drive loop at the "
                    "actuation resonance, the two sensors and the phase-demodulation chain "
                    "that gives the flow reading. Optionally shake the casing with a random "
                    "acceleration of a given PSD. Records a full-rate MCAP by default.")
    add_model_flags(p)
    p.add_argument("--duration", metavar="S", type=float, default=10.0,
                   help="simulated time in seconds (default 10)")
    p.add_argument("--psd", metavar="FILE.csv", type=Path,
                   help="casing acceleration PSD, CSV with header frequency_hz,psd ((m/s2)2/Hz)")
    p.add_argument("--axis", default="ay", choices=["ax", "ay", "az", "rx", "ry", "rz"],
                   help="casing direction of the --psd excitation (default ay)")
    p.add_argument("--seed", type=_args.seed, default=0, help="random seed (noise, excitation)")
    p.add_argument("--seeds", metavar="N", type=int, default=None,
                   help="run an ensemble of N seeds (--seed, --seed+1, ...) on all cores and print "
                        "the distribution of the RMS error (nothing is recorded)")
    p.add_argument("--workers", metavar="N", type=int, default=None,
                   help="cores for --seeds (default: all this process may use; one for an "
                        f"ensemble of under {ONE_CORE_BELOW_S:g} simulated seconds in all, which "
                        "starting the workers would make slower)")
    p.add_argument("--realtime", action="store_true", help="pace the run to the wall clock")
    p.add_argument("--out", metavar="FILE.npz", type=Path,
                   help="write the output-rate series (reading, dphi, drive) to a .npz file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--compensate", choices=["off", "model", "adaptive"], default="off",
                   help="vibration compensation with the design's casing accelerometer: a fixed "
                        "filter from the model, or an adaptive one (default off)")
    p.add_argument("--youngs-error", type=float, default=0.0, metavar="REL",
                   help="with --compensate: build the filter's model with Young's modulus off by "
                        "REL (e.g. 0.01), as a real meter's model would be (default 0: exact)")
    add_record_flags(p)
    add_view_flags(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    check_duration_s(args.duration)
    if args.out is not None and args.out.exists() and not args.force:
        raise VmeterError(f"--out {args.out}: exists; refusing to overwrite it (use --force)")
    if args.seeds is not None:
        _check_ensemble_args(args)
        from vmeter.instrument.pool import default_workers, start_server

        if args.seeds > 1 and (args.workers or default_workers()) > 1:
            start_server()  # the workers' server loads while this process does
    elif args.workers is not None:
        raise VmeterError("--workers goes with --seeds")
    design = load_design_from_args(args)
    if args.duration * design.electronics.output_rate_hz < 1:
        raise VmeterError(f"--duration {args.duration:g}: shorter than one output sample "
                          f"({1 / design.electronics.output_rate_hz:g} s): no reading")
    _args.youngs_error(args.youngs_error, args.compensate, "--compensate model or adaptive")
    psd = None
    if args.psd is not None:
        from vmeter.psdfile import read_psd_csv

        psd = read_psd_csv(args.psd)
    if args.seeds is not None:
        return _run_ensemble(args, design, psd)
    from vmeter.app import RunRequest, execute_run

    live = bool(args.live or args.connect or args.spawn)
    req = RunRequest(
        design=design, duration_s=args.duration, flow_kg_s=design.flow.mass_flow_kg_s,
        psd=psd, axis=args.axis, seed=args.seed, realtime=args.realtime or live,
        record=record_target(args), force=args.force, view=view_options(args),
        command=shlex.join(["vmeter", *sys.argv[1:]]), chunk_s=0.05 if live else None,
        compensate=args.compensate, compensate_youngs_error=args.youngs_error,
    )
    from vmeter.cli._output import warning_lines

    with warning_lines("run", design_warnings=True):
        result, meter, written = execute_run(req)
    try:
        _report(args, design, result, meter, written)
    finally:
        # with --live: the finished run stays in the viewer until Ctrl-C (a run that opened no
        # view never imported vmeter.view, whose import of rerun is slow)
        view = sys.modules.get("vmeter.view")
        if view is not None:
            view.serve_held()
    return 0


def _report(args, design, result, meter, written) -> None:
    from vmeter.app import save_npz
    from vmeter.instrument.meter import settle_time_s

    if args.out is not None:
        save_npz(args.out, result, force=args.force)
        written["npz"] = args.out
    s = result.summary
    if args.json:
        d = s.as_dict()
        d["compensate"] = args.compensate
        if s.locked_fraction == 0:
            d["note"] = NOT_LOCKED
        d["files"] = {k: str(v) for k, v in written.items()}
        print(dumps_json(d), flush=True)
        return
    S = s.sensitivity_rad_s_kg
    print(f"virtual meter: {design.name}, {design.fluid.name}, {s.duration_s:g} s at "
          f"{meter.fs_hz:g} Hz, drive {meter.f_drive0_hz:.3f} Hz")
    print(f"  true flow        {s.flow_true_kg_s:.6g} kg/s")
    since = (f"after {s.settle_s:g} s settling" if s.settle_s > 0 else
             f"whole run, start-up included: shorter than the {settle_time_s(design):g} s "
             "settling")
    if s.locked_fraction == 0:
        print(f"  mean reading     {NOT_LOCKED}  ({since})")
    else:
        print(f"  mean reading     {s.reading_mean_kg_s:.6g} kg/s  ({since})")
        print(f"  RMS error        {s.reading_rms_error_kg_s:.3g} kg/s  ({s.reading_rms_error_kg_s * 3.6e6:.3g} g/h)")
        print(f"  RMS dphi         {s.dphi_rms_rad * 1e3:.4g} mrad   (S = {S:.4g} rad s/kg)")
    if 0 < s.locked_fraction < 1:
        print(f"  drive unlocked   for {100 * (1 - s.locked_fraction):.3g} % of the readings "
              "(flagged: no valid reading there)")
    rho = (NOT_LOCKED if s.locked_fraction == 0 else f"{s.density_reading_kg_m3:.6g} kg/m3")
    print(f"  density          {rho}  (drive frequency, air/water calibration; true "
          f"{design.fluid.density_kg_m3:g})")
    lock = "never" if s.lock_time_s is None else f"{s.lock_time_s:.2f} s"
    print(f"  drive locked at  {lock}")
    print(f"  saturated        {s.saturated_samples} samples")
    if args.compensate != "off":
        print(f"  compensation     {args.compensate} (casing accelerometer on "
              f"{', '.join(design.accelerometer.axes)})")
    print(f"  speed            {s.realtime_factor:.0f}x real time")
    for k, v in written.items():
        print(f"  wrote {k:5s}      {v}")
    sys.stdout.flush()


#: What the summary says instead of a reading when the drive never locked.
NOT_LOCKED = "drive not locked: no valid reading"


#: The most runs an ensemble may have (its summary holds a few numbers per seed).
MAX_SEEDS = 1_000_000
#: Seeds × duration (simulated seconds) under which ``--seeds`` without ``--workers`` runs on
#: one core: starting the workers' server costs the command more than two cores gain on less
#: (``tools/bench --only "ensemble command"`` times the command on 2 workers against 1).
ONE_CORE_BELOW_S = 1000.0


def _check_ensemble_args(args) -> None:
    if not 1 <= args.seeds <= MAX_SEEDS:
        raise VmeterError(f"--seeds {args.seeds}: must be 1..{MAX_SEEDS}")
    if args.workers is not None:
        args.workers = _args.local_workers(args.workers, "run")
    elif args.seeds * args.duration < ONE_CORE_BELOW_S:
        args.workers = 1
    clash = [flag for flag, on in (("--record", args.record), ("--out", args.out),
                                   ("--realtime", args.realtime), ("--live", args.live),
                                   ("--connect", args.connect), ("--spawn", args.spawn),
                                   ("--save", args.save)) if on]
    if clash:
        raise VmeterError(f"--seeds runs an ensemble without recording or views; drop {clash[0]}")


def _run_ensemble(args, design, psd) -> int:
    from vmeter.app import execute_ensemble

    e = execute_ensemble(design, args.duration, design.flow.mass_flow_kg_s, psd=psd,
                         axis=args.axis, first_seed=args.seed, n_seeds=args.seeds,
                         workers=args.workers)
    st = e.stats("rms_error_kg_s")
    unlocked = sum(1 for f in e.locked_fraction if f == 0)
    if args.json:
        d = e.as_dict()
        if unlocked:
            d["note"] = f"{NOT_LOCKED} in {unlocked} of {len(e.seeds)} runs"
        print(dumps_json(d))
        return 0
    n = len(e.seeds)
    print(f"virtual meter ensemble: {design.name}, {design.fluid.name}, {n} seeds "
          f"({e.seeds[0]}..{e.seeds[-1]}) x {e.duration_s:g} s on {e.workers} "
          f"{'core' if e.workers == 1 else 'cores'}")
    since = (f"statistics after {e.settle_s:g} s" if e.settle_s > 0 else
             "statistics over the whole runs, start-up included: shorter than the settling")
    print(f"  true flow        {e.flow_true_kg_s:.6g} kg/s  ({since})")
    if unlocked == n:
        print(f"  RMS error        {NOT_LOCKED} (in none of the runs)")
        print(f"  speed            {e.realtime_factor:.0f}x real time (all runs, wall clock)")
        return 0
    if unlocked:
        print(f"  {NOT_LOCKED} in {unlocked} of {n} runs: the figures below are of the others")
    print(f"  RMS error        mean {st['mean']:.4g} kg/s, std {st['std']:.3g} kg/s over seeds "
          f"({st['mean'] * 3.6e6:.4g} ± {st['std'] * 3.6e6:.3g} g/h)")
    print(f"                   median {st['median']:.4g}, min {st['min']:.4g}, max {st['max']:.4g} kg/s")
    dp = e.stats("dphi_rms_rad")
    print(f"  RMS dphi         mean {dp['mean'] * 1e3:.4g} mrad, std {dp['std'] * 1e3:.3g} mrad")
    print(f"  speed            {e.realtime_factor:.0f}x real time (all runs, wall clock)")
    return 0
