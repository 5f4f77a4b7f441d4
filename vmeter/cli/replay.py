"""``vmeter replay REC.mcap [--design FILE] [--realtime] [--record PATH|--no-record]``: feed a
recording's casing acceleration into a new virtual meter and compare the readings."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

from vmeter.cli import _verdicts


def register(subparsers) -> None:
    """Add the ``replay`` subcommand and its options to ``subparsers``."""
    from vmeter.cli.run import add_record_flags

    p = subparsers.add_parser(
        "replay", help="replay a recording's casing acceleration through a virtual meter",
        description="Feed the recorded casing acceleration into a new virtual meter (the "
                    "recorded design, or --design: how would design B have done on this "
                    "floor?), resampled when the rates differ, with the recorded true flow. "
                    "Writes a new recording and prints the comparison with the original "
                    "reading; a recorded sweep also gives the Fig 8 transmissibility.")
    p.add_argument("recording", metavar="REC.mcap", type=Path, help="the recording to replay")
    p.add_argument("--design", metavar="FILE", type=Path,
                   help="replay through this design instead of the recorded one")
    p.add_argument("--realtime", action="store_true", help="pace the replay to the wall clock")
    add_record_flags(p)
    p.add_argument("--force", action="store_true", help="overwrite --record / --out files")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    _verdicts.strict_flag(p)
    p.add_argument("--out", metavar="DIR", type=Path,
                   help="also write <name>-transmissibility.png (for a sweep) and "
                        "<name>-replay.json here (needs the plots extra)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from vmeter import offline
    from vmeter.cli._output import warning_lines
    from vmeter.cli.run import record_target
    from vmeter.errors import VmeterError

    record = record_target(args)
    if args.out is not None:  # a sweep's figure: its extra, before anything is written
        from vmeter.files import pyplot

        pyplot("replay --out")
    design = None
    if args.design is not None:
        from vmeter.model.design import load_design

        design = load_design(args.design)
        from vmeter.frequency.design_check import check_design

        check_design(design)  # the check every command makes when it loads a design
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise VmeterError(f"--out {args.out}: exists and is not a folder")
    stem = args.recording.stem
    targets = []
    if args.out is not None:
        targets = [args.out / f"{stem}-replay.json", args.out / f"{stem}-transmissibility.png"]
        for t in targets:
            if t.exists() and not args.force:
                raise VmeterError(f"{t} exists; refusing to overwrite it (use --force)")
    with warning_lines("replay"):
        res = offline.replay(args.recording, design=design,
                             design_source=None if args.design is None else str(args.design),
                             realtime=args.realtime, record=record, force=args.force,
                             command=shlex.join(["vmeter", *sys.argv[1:]]))
    doc = res.as_dict()
    written = [] if res.written is None else [res.written]
    if args.out is not None:
        from vmeter.files import make_dirs, write_text_atomic

        make_dirs(args.out, "--out")
        if res.sweep is not None:
            written.append(offline.sweep_figure(res.sweep, res.design, targets[1],
                                                title=f"replay of {args.recording.name}"))
        write_text_atomic(targets[0], json.dumps(doc, indent=2) + "\n")
        written.append(targets[0])
    if args.json:
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return _verdicts.exit_code(args, res.warnings)
    rs = "resampled" if res.resampled else "no resampling"
    print(f"replay of {res.source}: design {res.design_name!r} ({res.design_source}), "
          f"{res.fs_hz:g} Hz (recording {res.fs_source_hz:g} Hz, {rs}), {res.duration_s:g} s, "
          f"{res.realtime_factor:.0f}x real time")
    o, r, d = res.original, res.replay, res.difference
    if res.warnings:
        print("  replayed error: cannot be told from this recording: "
              f"{res.warnings[0].message}")
        _verdicts.print_findings(res.warnings)
        for p in written:
            print(f"  wrote {p}")
        return _verdicts.exit_code(args, res.warnings)
    print(f"  after {res.settle_s:g} s          {'original':>14}{'replay':>14}")
    if o:
        print(f"  RMS error [kg/s]   {o['rms_error_kg_s']:>14.4g}{r['rms_error_kg_s']:>14.4g}")
        print(f"  RMS error [g/h]    {o['rms_error_g_h']:>14.4g}{r['rms_error_g_h']:>14.4g}")
        print(f"  Δφ RMS [mrad]      {o['dphi_rms_rad'] * 1e3:>14.4g}"
              f"{r['dphi_rms_rad'] * 1e3:>14.4g}")
        if d.get("samples"):
            other = d.get("recorded_kernel_target") != d.get("kernel_target")
            same = (" (bit-identical)" if d["identical"] else
                    " (original interpolated to the replay's output instants)"
                    if d["interpolated"] else
                    " (recorded by another numba or kind of CPU: last bits differ)" if other
                    else "")
            print(f"  difference replay - original: RMS {d['rms_kg_s']:.4g} kg/s "
                  f"({d['rms_g_h']:.4g} g/h, Δφ {d['dphi_rms_rad'] * 1e3:.4g} mrad) over "
                  f"{d['samples']} output samples{same}")
        else:
            print("  difference: no common output instants")
    else:
        print(f"  RMS error [kg/s]   {'-':>14}{r['rms_error_kg_s']:>14.4g}  (the recording "
              "has no reading)")
        print(f"  Δφ RMS [mrad]      {'-':>14}{r['dphi_rms_rad'] * 1e3:>14.4g}")
    sw = doc["sweep"]
    if sw:
        dev = sw["max_deviation_db_83_93_hz"]
        print(f"  sweep: transmissibility vs model over 83-93 Hz, largest deviation "
              f"{_db(dev['lockin'])} (lock-in), {_db(dev['h1'])} (H1), {_db(dev['rms'])} (RMS Δφ; "
              f"{_db(dev['rms_beyond_1hz_of_f_drive'])} beyond ±1 Hz of f_drive)")
    for p in written:
        print(f"  wrote {p}")
    return _verdicts.exit_code(args, res.warnings)


def _db(x) -> str:
    return "-" if x is None else f"{x:.2f} dB"
