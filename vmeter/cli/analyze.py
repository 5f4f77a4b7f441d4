"""``vmeter analyze REC.mcap [REC2.mcap ...] [--json] [--out DIR]``: offline analysis of
recordings (nothing is simulated again); several recordings run on a Dask cluster."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from vmeter.cli import _args, _verdicts


def register(subparsers) -> None:
    """Add the ``analyze`` subcommand and its options to ``subparsers``."""
    p = subparsers.add_parser(
        "analyze", help="analyse recordings offline: PSD and VC class, reading error, Eq 16, "
                        "sweep transmissibility",
        description="Analyse MCAP recordings without simulating again: the channels and their "
                    "rates; the casing-acceleration PSD (Welch) and its VC class; the RMS "
                    "reading error and its cumulative RMS; the transmissibility when the "
                    "recording is a sweep (Fig 8); and the Eq 16 estimate from the recorded "
                    "PSD, with the model rebuilt from the recorded design, beside the measured "
                    "error.  A real meter's log (s1, s2 but no demodulated stream) is "
                    "demodulated here like the virtual meter does, with the drive frequency "
                    "found from y_act = (s1 - s2)/2.  Several recordings are analysed on a "
                    "Dask cluster (--scheduler / --workers, as `vmeter study`) and give one "
                    "Table-1-like summary.")
    p.add_argument("recordings", metavar="REC.mcap", nargs="+", type=Path,
                   help="recordings to analyse")
    p.add_argument("--json", action="store_true",
                   help="print JSON (an object for one recording, a list for several)")
    p.add_argument("--out", metavar="DIR", type=Path,
                   help="write PNG figures and <name>-analysis.json into this folder (needs "
                        "the plots extra)")
    p.add_argument("--window", metavar="S", type=float, default=1.0,
                   help="window of the sweep transmissibility estimates (default 1 s)")
    p.add_argument("--design", metavar="FILE", type=Path,
                   help="the meter's design (default: the design recorded in the file)")
    p.add_argument("--sensitivity", metavar="RAD_S_KG", type=float,
                   help="sensitivity S for the reading = dphi / S (default: Eq 12 from the "
                        "design)")
    p.add_argument("--force", action="store_true", help="overwrite files in --out")
    _args.scheduler_flags(p, "analyse several recordings on this Dask scheduler")
    p.add_argument("--workers", type=int, default=2,
                   help="local Dask worker processes for several recordings (default 2)")
    _verdicts.strict_flag(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    import math

    from vmeter import offline
    from vmeter.app import print_table
    from vmeter.cli._flags import flagged
    from vmeter.cli._output import warning_lines
    from vmeter.errors import VmeterError, check_duration_s
    from vmeter.files import write_text_atomic

    check_duration_s(args.window, "--window")
    if args.sensitivity is not None and not (math.isfinite(args.sensitivity)
                                             and args.sensitivity != 0):
        raise VmeterError(f"--sensitivity {args.sensitivity}: must be a finite, non-zero "
                          "number (rad s/kg)")
    args.workers = _args.local_workers(args.workers, "analyze", args.scheduler)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise VmeterError(f"--out {args.out}: exists and is not a folder")
    if args.out is not None:  # its figures' extra, before anything is analysed or written
        from vmeter.files import pyplot

        pyplot("analyze --out")
    design = None
    if args.design is not None:
        from vmeter.model.design import load_design

        design = load_design(args.design)
        from vmeter.frequency.design_check import check_design

        check_design(design)  # the check every command makes when it loads a design
    kw = dict(window_s=args.window, design=design, sensitivity_rad_s_kg=args.sensitivity)
    if len(args.recordings) > 1 or args.scheduler:
        for path in args.recordings:  # one clear line before any worker starts
            if not path.is_file():
                raise VmeterError(f"{path}: no such file")
        from vmeter.studies.runner import dask_client

        with warning_lines("analyze"), dask_client(args.scheduler, args.workers,
                                                      args.scheduler_timeout) as client:
            results = offline.analyze_many(args.recordings, client, **kw)
    else:
        results = []
        for path in args.recordings:
            with warning_lines("analyze"):
                results.append(offline.analyze(path, **kw))
    for r in results:  # the notes name parameters: shown as flags
        r["notes"] = [flagged(n, "analyze") for n in r["notes"]]
    written = []
    if args.out is not None:
        for r in results:  # check every target first: nothing is half-written
            stem = Path(r["path"]).stem
            target = args.out / f"{stem}-analysis.json"
            if target.exists() and not args.force:
                raise VmeterError(f"{target} exists; refusing to overwrite it (use --force)")
        for r in results:
            stem = Path(r["path"]).stem
            written += offline.write_figures(r, args.out, stem, force=args.force)
            target = args.out / f"{stem}-analysis.json"
            write_text_atomic(target, json.dumps(offline.to_json(r), indent=2) + "\n")
            written.append(target)
    if args.json:
        docs = [offline.to_json(r) for r in results]
        json.dump(docs[0] if len(docs) == 1 else docs, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return _verdicts.exit_code(args, [w for r in results for w in r.get("warnings") or []])
    for r in results:
        _print_one(r)
    if len(results) > 1:
        rows, headers = offline.table_rows(results)
        print("Table 1: measured Δφ RMS vs Eq 16 from the recorded PSD")
        print_table(rows, headers)
    for p in written:
        print(f"wrote {p}")
    return _verdicts.exit_code(args, [w for r in results for w in r.get("warnings") or []])


def _print_one(r: dict) -> None:
    state = "complete" if r["complete"] else "INCOMPLETE (recovered)"
    print(f"{r['path']}: {state}, {r['duration_s']:.6g} s, design {r['design']!r}, "
          f"S = {r['sensitivity_rad_s_kg']:.5g} rad s/kg")
    dm = r.get("demodulation") or {}
    if r.get("drive_frequency_hz") is not None:
        how = (f"demodulated here from s1, s2 (reference {dm['f_ref_hz']:.4f} Hz from the "
               "y_act spectrum, drive frequency from the slope of arg Y_act)"
               if "f_ref_hz" in dm else "recorded")
        print(f"  drive frequency {r['drive_frequency_hz']:.4f} Hz; Δφ {how}")
    print(f"  {'topic':<22}{'samples':>10}{'rate':>12}")
    for topic, c in r["channels"].items():
        rate = "-" if c["rate_hz"] is None else f"{c['rate_hz']:g} Hz"
        print(f"  {topic:<22}{c['samples']:>10}{rate:>12}")
    acc = r["accel"]
    if acc and acc["dominant_axis"]:
        dom = acc["dominant_axis"]
        margin = "" if acc["vc_margin"] is None else f" (margin {acc['vc_margin']:.3g})"
        vc = "cannot be told" if acc["vc_class"] is None else acc["vc_class"]
        rms = _verdicts.with_ci(acc["rms"][dom], acc["rms_ci95"][dom], unit="m/s2", digits=4)
        print(f"  casing acceleration: {dom} RMS {rms} about its mean "
              f"{acc['mean'][dom]:.4g} m/s2, class {vc}{margin}; excited axes "
              f"{', '.join(acc['axes_excited'])} (recorded: {', '.join(acc['axes_recorded'])})")
    elif acc:
        print("  casing acceleration: none (still casing)")
    er = r["error"]
    if er:
        g_h = _verdicts.with_ci(er["rms_error_g_h"], er.get("rms_error_g_h_ci95"), unit="g/h",
                                digits=4)
        dphi = _verdicts.with_ci(er["dphi_rms_rad"], er.get("dphi_rms_ci95_rad"), 1e3, "mrad", 4)
        print(f"  reading error after {r['settle_s']:g} s: RMS {er['rms_error_kg_s']:.4g} kg/s "
              f"({g_h}), Δφ RMS {dphi}, mean Δφ {er['dphi_mean_rad'] * 1e3:.4g} mrad (reading "
              f"{er['mean_reading_kg_s']:.4g} kg/s)")
        cum = er.get("cumulative_rms_rad_at_hz")
        if cum:
            print("  cumulative RMS Δφ up to " + ", ".join(
                f"{k} Hz: {v * 1e3:.3g}" for k, v in cum.items()) + " mrad")
    est = r["estimate"]
    if est:
        if est["sigma_dphi_rad"] is None:
            why = _verdicts.reason_for(est["warnings"])
            print(f"  Eq 16 from the recorded PSD: cannot be told from this log: {why}")
        else:
            ratio = est.get("measured_over_estimate")
            tail = ""
            if ratio is not None:
                ci = est.get("measured_over_estimate_ci95")
                tail = f"; measured / estimate = {_verdicts.with_ci(ratio, ci)}"
                if est.get("agree") is not None:
                    tail += (", agree within their intervals" if est["agree"] else
                             ", do NOT agree within their intervals")
            sig = _verdicts.with_ci(est["sigma_dphi_rad"], est["sigma_dphi_ci95_rad"], 1e3,
                                    "mrad", 4)
            print(f"  Eq 16 from the recorded PSD: σ_Δφ = {sig} "
                  f"({est['sigma_flow_kg_s']:.4g} kg/s){tail}")
    _verdicts.print_findings(r.get("warnings") or [])
    sw = r["sweep"]
    if sw:
        dev = sw["max_deviation_db_83_93_hz"]
        print(f"  sweep ({sw['frequency_source']} law, {len(sw['freq_hz'])} lock-in points, "
              f"f_drive {sw['f_drive_hz']:.3f} Hz): largest deviation from the model over "
              f"83-93 Hz: {_db(dev['lockin'])} (lock-in), {_db(dev['h1'])} (H1), "
              f"{_db(dev['rms'])} (RMS Δφ in {r['window_s']:g} s windows; "
              f"{_db(dev['rms_beyond_1hz_of_f_drive'])} beyond ±1 Hz of f_drive)")
    for n in r["notes"]:
        print(f"  note: {n}")


def _db(x) -> str:
    return "-" if x is None or x != x else f"{x:.2f} dB"
