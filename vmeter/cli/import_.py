"""``vmeter import SRC --record OUT.mcap``: a foreign file (CSV/TSV, WAV, TDMS, UFF 58, HDF5,
another tool's MCAP) into a vmeter recording; ``vmeter import SRC --list`` shows its channels."""

from __future__ import annotations

import sys
from pathlib import Path

from vmeter.files import dumps_json


def register(sub) -> None:
    """Add the ``import`` subcommand and its options to ``sub``."""
    p = sub.add_parser(
        "import", help="turn a foreign file (CSV, WAV, TDMS, UFF, HDF5, MCAP) into a recording",
        description="Convert a measurement file of another tool into a vmeter recording with the "
                    "same topics as a simulated run, so info, analyze, replay, view and site work "
                    "on it.  NAME is one of ax ay az rx ry rz (casing motion), s1 s2 (sensor "
                    "signals), drive, flow_true, reading.  Units: m/s2, g, mm/s2; rad/s2; m, mm, "
                    "um; N*m; kg/s, kg/h, g/h; anything else with --scale.  Streams: any length "
                    "converts in bounded memory.")
    p.add_argument("src", type=Path, help="the foreign file")
    p.add_argument("--record", metavar="OUT.mcap", type=Path, help="recording to write")
    p.add_argument("--list", action="store_true", help="print the channels the file holds")
    p.add_argument("--map", action="append", default=[], metavar="NAME=CHANNEL",
                   help="which channel is NAME (repeatable; CSV column, WAV channel number, "
                        "TDMS group/channel, UFF id1 or setN, HDF5 dataset path, MCAP "
                        "TOPIC:FIELD.PATH); default: channels named like a NAME")
    p.add_argument("--unit", action="append", default=[], metavar="NAME=UNIT",
                   help="unit of NAME's channel (default: the file's, else SI)")
    p.add_argument("--unit-override", action="store_true", dest="unit_override",
                   help="use --unit even where it contradicts the unit the file stores "
                        "(recorded, and warned about on every figure)")
    p.add_argument("--scale", action="append", default=[], metavar="NAME=FACTOR",
                   help="multiply NAME by FACTOR (after --unit), e.g. volts to metres")
    p.add_argument("--fs", type=float, metavar="HZ",
                   help="sample rate where the file gives none; rate to resample "
                        "non-uniform channels to")
    p.add_argument("--format", choices=("csv", "tsv", "wav", "tdms", "uff", "hdf5", "mcap"),
                   help="file format (default: from the extension)")
    p.add_argument("--time", metavar="COLUMN",
                   help="CSV time column (default: found by name); MCAP: the message field "
                        "that times each message, e.g. header.stamp (default: log time)")
    p.add_argument("--read-timeout", type=float, metavar="SECONDS", dest="read_timeout",
                   help="seconds each read of an HDF5 file may take before the file is refused "
                        "(default 10)")
    p.add_argument("--design", metavar="FILE",
                   help="design TOML recorded with the data (default: the default design)")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--json", action="store_true", help="print JSON on stdout")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from vmeter.cli._output import warning_lines

    with warning_lines("import"):  # a library's warnings: one vmeter line each
        return _convert(args)


def _convert(args) -> int:
    from vmeter.cli._flags import flagged
    from vmeter.errors import VmeterError
    from vmeter.io.importer import import_file, list_channels, parse_pairs

    if args.list:
        fmt, chans = list_channels(args.src, args.format, time_column=args.time,
                                   read_timeout_s=args.read_timeout)
        if args.json:
            print(dumps_json({"path": str(args.src), "format": fmt,
                              "channels": [c.as_dict() | {"note": flagged(c.note, "import")}
                                           for c in chans]}))
            return 0
        print(f"{args.src}: {fmt}, {len(chans)} channels")
        rows = [(c.name, "?" if c.samples is None else str(c.samples),
                 "-" if c.fs_hz is None else f"{c.fs_hz:.9g}", c.unit_str or "-",
                 flagged(c.note, "import"))
                for c in chans]
        widths = [max([len(h)] + [len(r[i]) for r in rows])
                  for i, h in enumerate(("channel", "samples", "rate_hz", "unit"))]
        print("  ".join(h.ljust(w) for h, w in zip(("channel", "samples", "rate_hz", "unit"),
                                                    widths)) + "  note")
        for r in rows:
            print("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[4])
        return 0
    if args.record is None:
        raise VmeterError("give --record OUT.mcap (or --list to see the channels)")
    res = import_file(
        args.src, args.record, mapping=parse_pairs(args.map, "map"),
        units=parse_pairs(args.unit, "unit"), scales=parse_pairs(args.scale, "scale", numbers=True),
        fs_hz=args.fs, fmt=args.format, time_column=args.time, design_path=args.design,
        force=args.force, command="vmeter " + " ".join(sys.argv[1:]),
        read_timeout_s=args.read_timeout, unit_override=args.unit_override,
        say=None if args.json else (lambda s: print(f"vmeter import: {flagged(s, 'import')}",
                                                     file=sys.stderr)))
    if args.json:
        d = res.as_dict()
        print(dumps_json(d | {"notes": [flagged(n, "import") for n in d["notes"]]}))
        return 0
    src = res.source
    print(f"{args.src} ({src['format']}, sha256 {src['sha256'][:12]}…) -> {res.out}: "
          f"{res.duration_s:.6g} s at {res.fs_hz:.9g} Hz ({res.samples} samples), streams "
          f"{', '.join(res.streams)}")
    return 0
