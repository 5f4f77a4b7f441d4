"""``vmeter view REC.mcap|REC.rrd``: show a recording in Rerun with the vmeter layout."""

from __future__ import annotations

import sys
from pathlib import Path

from vmeter.errors import VmeterError


def add_view_flags(p, *, default_live: bool = False) -> None:
    """The view destinations (shared with commands that stream a view)."""
    g = p.add_argument_group("view")
    g.add_argument("--live", action="store_true",
                   help="serve gRPC + the web viewer on --bind and print the URL"
                        + (" (default when no other destination is given)" if default_live else ""))
    g.add_argument("--connect", metavar="URL",
                   help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    g.add_argument("--spawn", action="store_true", help="start the native viewer (needs a display)")
    g.add_argument("--save", metavar="FILE.rrd", type=Path, help="write a Rerun .rrd file")
    g.add_argument("--force", action="store_true", help="overwrite an existing --save file")
    g.add_argument("--bind", default="127.0.0.1", help="address for --live (default 127.0.0.1)")


def register(subparsers) -> None:
    """Add ``vmeter view`` to the command parsers."""
    p = subparsers.add_parser(
        "view", help="show a recording (.mcap or .rrd) in Rerun",
        description="Show a vmeter recording (.mcap) or a Rerun file (.rrd) with the vmeter "
                    "layout, each sample at its own time. A simulated run: sensor signals, "
                    "drive, phase difference and flow reading, casing acceleration and the "
                    "moving tube. A floor log (casing acceleration only): the acceleration "
                    "about its mean, its PSD over the VC curves, the design's cumulative "
                    "phase-difference RMS with its 95 %% interval and the warnings (the figures "
                    "of vmeter site). A real meter's log: the panels it can fill (s1, s2, the "
                    "phase difference demodulated offline, the acceleration).")
    p.add_argument("recording", metavar="REC.mcap|REC.rrd", type=Path)
    add_view_flags(p, default_live=True)
    p.add_argument("--design", metavar="FILE",
                   help="an imported log's figures for this design TOML (default: the design "
                        "recorded with it)")
    p.add_argument("--serve-s", type=float, default=None, metavar="S",
                   help="with --live: serve for S seconds, then exit (default: until Ctrl-C)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from vmeter.app import recording_model_view
    from vmeter.cli._flags import warner
    from vmeter.view import open_view
    from vmeter.view.show_recording import open_for_view, show_recording

    src = Path(args.recording)
    if args.save is not None and src.exists() and args.save.exists() \
            and args.save.resolve() == src.resolve():
        raise VmeterError(f"--save {args.save}: is the recording being shown")
    if args.serve_s is not None and not args.serve_s >= 0:
        raise VmeterError(f"--serve-s {args.serve_s}: must be >= 0")
    # a bad file is refused, and the layout chosen from what it holds, before a viewer starts
    design = None
    if args.design is not None:
        from vmeter.model.design import load_design

        design = load_design(args.design)
    opened = open_for_view(src, model_view=lambda rec: recording_model_view(rec, design))
    live = args.live or not (args.connect or args.spawn or args.save)
    sink = open_view(live=live, connect=args.connect, spawn=args.spawn, save=args.save,
                     bind=args.bind, force=args.force, app_id="vmeter",
                     warn=warner("view"), blueprint=opened.blueprint)
    try:
        n = show_recording(opened, sink)
    except BaseException:
        sink.close(discard=True)
        raise
    print(f"vmeter view: {src}: {n} {'chunks' if src.suffix == '.rrd' else 'blocks'} sent",
          file=sys.stderr)
    try:
        sink.serve(args.serve_s)  # with --live: until Ctrl-C (or --serve-s)
    finally:  # (terminated while serving: the --save file is complete, it is kept)
        sink.close()
    if args.save is not None:
        print(f"vmeter view: wrote {args.save}", file=sys.stderr)
    return 0
