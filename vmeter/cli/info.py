"""``vmeter info REC.mcap [--json]``: what a recording holds."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from vmeter.files import stale_note, stale_temps


def register(subparsers) -> None:
    """Add ``vmeter info`` to the command parsers."""
    p = subparsers.add_parser(
        "info", help="describe a recording: topics, schemas, counts, rates, time range",
        description="Describe an MCAP recording: topics, schemas, message and sample counts, "
                    "rates, time range, and whether the file is complete or was recovered "
                    "from a killed writer.")
    p.add_argument("recording", metavar="REC.mcap", help="the recording to describe")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object (keys: duration_s, complete, topics{messages, "
                        "samples, rate_hz, t0_ns, t1_ns, ...}, streams, missing_streams, config, ...)")
    p.set_defaults(func=_run)


def _printable(text) -> str:
    """Text read from a file, with control characters shown as '?' (one line, no escapes)."""
    return "".join(c if c.isprintable() else "?" for c in str(text))


def _fmt_rate(hz) -> str:
    return "-" if hz is None else f"{hz:g} Hz"


def _run(args) -> int:
    from vmeter.cli._output import warning_lines
    from vmeter.io import info

    with warning_lines("info"):
        d = info(args.recording)
    stale = stale_temps(Path(args.recording).parent)
    if stale:  # (a killed writer's: the next writer to the folder removes them)
        print(f"vmeter info: note: {stale_note(stale, removed=False)}", file=sys.stderr)
    if args.json:
        json.dump(d, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    state = "complete" if d["complete"] else "INCOMPLETE (recovered up to the last chunk)"
    seed = "-" if d["seed"] is None else d["seed"]
    print(f"{d['path']}: {state}, {d['size_bytes'] / 1e6:.2f} MB, {d['chunks']} chunks")
    print(f"  vmeter {_printable(d['version'])}, seed {seed}, "
          f"created {_printable(d['created_utc'])}")
    if d["command"]:
        print(f"  command: {_printable(d['command'])}")
    if d["t0_ns"] is not None:
        print(f"  time {d['t0_ns'] / 1e9:.6f} .. {d['t1_ns'] / 1e9:.6f} s "
              f"({d['duration_s']:.6g} s of data)")
    print(f"  {'topic':<22}{'schema':<22}{'messages':>10}{'samples':>12}{'rate':>12}")
    for topic, t in d["topics"].items():
        print(f"  {topic:<22}{t['schema']:<22}{t['messages']:>10}{t['samples']:>12}"
              f"{_fmt_rate(t['rate_hz']):>12}")
    if d["missing_streams"]:
        print(f"  missing (no topic or no samples): {', '.join(d['missing_streams'])}")
    return 0
