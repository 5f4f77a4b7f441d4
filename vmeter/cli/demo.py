"""``vmeter demo``: the main job of ``tools/demo``."""

from __future__ import annotations

from pathlib import Path

from vmeter.cli import _args


def register(subparsers) -> None:
    """Add ``vmeter demo`` to the command parsers."""
    p = subparsers.add_parser(
        "demo", help="the main job: model, Eq 16 estimates and a shaken virtual meter",
        description="Print the default meter's modes and sensitivity and the Eq 16 flow-error "
                    "estimates for the paper's shaker spectra (Table 1), then run the virtual "
                    "meter under the paper's experiment-4 disturbance (flat 10-500 Hz, "
                    "0.1492 m/s2 RMS along a_y), record it (MCAP) and write a Rerun file, and "
                    "print the measured error beside the estimate.")
    p.add_argument("--duration", metavar="S", type=float, default=60.0,
                   help="simulated seconds of the shaken run (default 60)")
    p.add_argument("--rms", metavar="M_S2", type=float, default=0.1492,
                   help="RMS of the flat 10-500 Hz casing acceleration (default 0.1492, Table 1 exp 4)")
    p.add_argument("--out", metavar="DIR", type=Path, default=None,
                   help="folder for the recording and the .rrd (default: a new out/demo-<time>/)")
    p.add_argument("--live", action="store_true",
                   help="also serve the run live (web viewer on 127.0.0.1; runs at wall-clock pace)")
    p.add_argument("--seed", type=_args.seed, default=0)
    p.set_defaults(func=_run)


def _run(args) -> int:
    from vmeter.app import run_demo
    from vmeter.view import serve_held

    try:
        run_demo(duration_s=args.duration, rms_m_s2=args.rms, out_dir=args.out, live=args.live,
                 seed=args.seed)
    finally:
        serve_held()  # with --live: the finished run stays in the viewer until Ctrl-C
    return 0
