"""``vmeter experiment NAME``: the paper's experiments on the virtual meter (Fig 6, 8, 9, Table 1)."""

from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path

from vmeter.cli import _args
from vmeter.errors import VmeterError, check_duration_s
from vmeter.files import dumps_json

NAMES = ("sweep", "table1", "fig6", "fig9", "designs", "all")


def register(subparsers) -> None:
    """Add ``vmeter experiment`` to the command parsers."""
    from vmeter.cli.run import add_model_flags

    p = subparsers.add_parser(
        "experiment", help="the paper's shaker experiments on the virtual meter (Fig 6, 8, 9, Table 1)",
        description="Reproduce the paper's experiments on the virtual meter. sweep: Eq 15 sweep "
                    "on a_y -> Fig 8 (sweep and H1 estimates over the model, noise floor marked); "
                    "table1: the five multisine disturbances -> measured RMS of the reading vs "
                    "Eq 16; fig6: the transmissibility with and without demodulation; fig9: the "
                    "disturbance PSDs over the VC curves; designs: single tube, symmetric pair, "
                    "mismatched pair and pair on an isolator under the five disturbances, Eq 16 "
                    "and time domain -> designs.md (--design is not used: the step brings its "
                    "designs); all: everything plus report.md. Files go "
                    "to --out (default report/); runs are recorded as full-rate MCAPs in "
                    "OUT/recordings/ unless --no-record.")
    p.add_argument("name", choices=NAMES, metavar="NAME", help="one of: " + ", ".join(NAMES))
    add_model_flags(p)
    p.add_argument("--out", metavar="DIR", type=Path, default=Path("report"),
                   help="folder for figures, CSV, JSON, recordings (default report/)")
    p.add_argument("--duration", metavar="S", type=float,
                   help="sweep duration T of Eq 15 (default 600 s for sweep, 120 s in all); for "
                        "designs: each run's measuring window (default one multisine period, ~20 s)")
    p.add_argument("--f1", metavar="HZ", type=float, default=10.0, help="sweep start (default 10 Hz)")
    p.add_argument("--f2", metavar="HZ", type=float, default=200.0, help="sweep end (default 200 Hz)")
    p.add_argument("--amplitude", metavar="M_S2", type=float,
                   help="sweep amplitude of a_y (default: the largest that keeps the sensors in range)")
    p.add_argument("--periods", metavar="N", type=int,
                   help="measurement periods (~20 s each) per Table 1 run (default 1; --full: 6)")
    p.add_argument("--full", action="store_true",
                   help="the paper's lengths: 600 s sweep, 6 periods per Table 1 run")
    p.add_argument("--seed", type=_args.seed, default=1, help="seed of the sweep run's sensor noise")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--no-record", action="store_true", help="do not record MCAP files")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_run)


def _check(args) -> None:
    if args.duration is not None:
        check_duration_s(args.duration)
    for flag, v in (("--f1", args.f1), ("--f2", args.f2)):
        if not (v > 0 and math.isfinite(v)):
            raise VmeterError(f"{flag} {v:g}: must be a positive frequency in Hz")
    if args.f2 <= args.f1:
        raise VmeterError(f"--f2 {args.f2:g} must be above --f1 {args.f1:g}")
    if args.amplitude is not None and not (args.amplitude > 0 and math.isfinite(args.amplitude)):
        raise VmeterError(f"--amplitude {args.amplitude:g}: must be > 0 m/s2")
    if args.periods is not None and args.periods < 1:
        raise VmeterError(f"--periods {args.periods}: must be >= 1")
    if args.out.exists() and not args.out.is_dir():
        raise VmeterError(f"--out {args.out}: exists and is not a folder")


def _run(args) -> int:
    _check(args)
    from vmeter.cli.run import load_design_from_args
    from vmeter.experiments.report_steps import (
        ALL_SWEEP_S,
        Options,
        run_experiment_named,
        table1_json_rows,
    )
    from vmeter.experiments.shaker_sweep import SweepConfig
    from vmeter.experiments.table1 import DEFAULT_PERIODS, FULL_PERIODS
    from vmeter.paper import SWEEP_DURATION_S

    design = load_design_from_args(args)
    from vmeter.frequency.design_check import check_design

    check_design(design)  # the check every command makes when it loads a design
    if args.f2 >= 0.5 * design.electronics.fs_hz:
        raise VmeterError(f"--f2 {args.f2:g}: must be below half the sampling rate "
                          f"({design.electronics.fs_hz:g} Hz)")
    if args.duration is not None:
        duration = args.duration
    elif args.full or args.name == "sweep":
        duration = SWEEP_DURATION_S
    else:
        duration = ALL_SWEEP_S
    periods = args.periods or (FULL_PERIODS if args.full else DEFAULT_PERIODS)
    opt = Options(out=args.out, record=not args.no_record, force=args.force,
                  progress=False if args.no_progress else None,
                  command=shlex.join(["vmeter", *sys.argv[1:]]),
                  sweep=SweepConfig(f1_hz=args.f1, f2_hz=args.f2, duration_s=duration,
                                    amplitude_m_s2=args.amplitude, seed=args.seed),
                  periods=periods)
    if args.name == "designs" and args.duration is not None:
        opt.designs_measure_s = args.duration
        opt.sweep = SweepConfig(f1_hz=args.f1, f2_hz=args.f2, amplitude_m_s2=args.amplitude,
                                seed=args.seed)
    opt.sweep.validate()
    from vmeter.model.cache import cached_model

    model = cached_model(design)  # (bit for bit a fresh build)
    from vmeter.cli._output import warning_lines

    with warning_lines("experiment", design_warnings=True):  # (dropped modes: one line)
        res = run_experiment_named(args.name, design, model, opt)
    if args.name == "table1":
        rows = table1_json_rows(res["rows"])
        if args.json:
            print(dumps_json(rows))
        else:
            _print_table1(res["rows"])
            _print_files(res["files"])
        return 0
    if args.name == "designs":
        if args.json:
            print(dumps_json(res["summary"]))
        else:
            _print_designs(res)
            _print_files(res["files"])
        return 0
    if args.name == "sweep":
        if args.json:
            print(dumps_json(res))
        else:
            _print_sweep(res)
            _print_files(res["files"])
        return 0
    if args.name == "all":
        if args.json:
            out = {"table1": table1_json_rows(res["table1"]["rows"]), "sweep": res["sweep"],
                   "fig6": res["fig6"], "fig9": res["fig9"],
                   "designs": res["designs"]["summary"], "times_s": res["times_s"],
                   "report": res["files"]["report"]}
            print(dumps_json(out))
        else:
            _print_table1(res["table1"]["rows"])
            _print_sweep(res["sweep"])
            _print_designs(res["designs"])
            t = res["times_s"]
            print("times: " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items())
                  + f", total {sum(t.values()):.1f} s")
            print(f"report: {res['files']['report']}")
        return 0
    if args.json:
        print(dumps_json(res))
    else:
        _print_files(res["files"])
    return 0


def _print_table1(rows) -> None:
    from vmeter.app import print_table

    print("Table 1 on the virtual meter (mrad):")
    def ci(r):
        c = r.measured_ci95_rad
        return "-" if c is None else f"{c[0] * 1e3:.4f}-{c[1] * 1e3:.4f}"

    print_table([(r.experiment, f"{r.disturbance_rms_m_s2:g}", f"{r.measured_rms_rad * 1e3:.4f}",
                  ci(r), f"{r.model_rad * 1e3:.4f}", f"{r.ratio:.3f}",
                  "-" if r.agree is None else ("yes" if r.agree else "no"),
                  f"{r.measured_no_range_rad * 1e3:.4f}", f"{100 * r.saturated_fraction:.1f} %",
                  f"{r.paper_measured_rad * 1e3:.3f}", f"{r.paper_model_rad * 1e3:.3f}")
                 for r in rows],
                ["exp", "RMS m/s2", "measured", "95 %", "Eq 16", "ratio", "agree", "no range",
                 "at range",
                 "paper meas.", "paper Eq 16"])
    print("(rows 1-2: the disturbance shapes are fitted to the paper's Eq 16 column, so 'Eq 16' "
          "matches 'paper Eq 16' there by construction; rows 3-5 are flat and compare independently)")


def _print_designs(res: dict) -> None:
    from vmeter.experiments.design_comparison import terminal_lines

    print("four designs under Table 1's disturbances (Eq 16 / time domain less the sensor noise, "
          "ok: Eq 16 within its 95 % interval):")
    for line in terminal_lines(res["rows"]):
        print("  " + line)
    for w in res["summary"]["warnings"]:
        print(f"  warning [{w['code']}]: {w['message']}")


def _print_sweep(s: dict) -> None:
    print(f"sweep {s['f1_hz']:g} -> {s['f2_hz']:g} Hz in {s['duration_s']:g} s, "
          f"{s['amplitude_m_s2']:g} m/s2 on a_y (drive {s['drive_frequency_hz']:.3f} Hz)")
    print(f"  83-93 Hz: sweep estimate within {s['sweep_max_abs_error_db']:.2f} dB of the model "
          f"(RMS {s['sweep_rms_error_db']:.2f} dB), H1 within {s['h1_max_abs_error_db']:.2f} dB")
    print(f"  Coriolis peak at {s['coriolis_peak_hz']:.2f} Hz, x{s['coriolis_peak_prominence']:.1f} "
          f"over its flanks; {100 * s['fraction_below_floor']:.0f} % of the sweep below the noise floor")


def _print_files(files: dict) -> None:
    for k, v in files.items():
        print(f"  wrote {k:6s} {v}")
