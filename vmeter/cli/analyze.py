"""``vmeter analyze REC.mcap [REC2.mcap ...] [--json] [--out DIR]``: offline analysis of
recordings (nothing is simulated again)."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "analyze", help="analyse recordings offline: PSD and VC class, reading error, Eq 16, "
                        "sweep transmissibility",
        description="Analyse MCAP recordings without simulating again: the channels and their "
                    "rates; the casing-acceleration PSD (Welch) and its VC class; the RMS "
                    "reading error and its cumulative RMS; the transmissibility when the "
                    "recording is a sweep (Fig 8); and the Eq 16 estimate from the recorded "
                    "PSD, with the model rebuilt from the recorded design, beside the measured "
                    "error.  Several recordings give one Table-1-like summary.")
    p.add_argument("recordings", metavar="REC.mcap", nargs="+", type=Path,
                   help="recordings to analyse")
    p.add_argument("--json", action="store_true",
                   help="print JSON (an object for one recording, a list for several)")
    p.add_argument("--out", metavar="DIR", type=Path,
                   help="write PNG figures and <name>-analysis.json into this folder")
    p.add_argument("--window", metavar="S", type=float, default=1.0,
                   help="window of the sweep transmissibility estimates (default 1 s)")
    p.add_argument("--force", action="store_true", help="overwrite files in --out")
    p.set_defaults(func=_run)


def recovered_warnings(command: str):
    """Context manager printing RecoveredRecordingWarning as one stderr line each."""
    import contextlib  # noqa: PLC0415

    from vmeter.io import RecoveredRecordingWarning  # noqa: PLC0415

    @contextlib.contextmanager
    def cm():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RecoveredRecordingWarning)
            warnings.filterwarnings("ignore", category=UserWarning,
                                    message="dropping modes above")
            try:
                yield
            finally:
                for w in caught:
                    if issubclass(w.category, RecoveredRecordingWarning):
                        print(f"vmeter {command}: warning: {w.message}", file=sys.stderr)
    return cm()


def _run(args) -> int:
    from vmeter import offline  # noqa: PLC0415
    from vmeter.app import print_table  # noqa: PLC0415
    from vmeter.errors import VmeterError  # noqa: PLC0415

    if not (args.window > 0):
        raise VmeterError(f"--window {args.window}: must be a positive number of seconds")
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise VmeterError(f"--out {args.out}: exists and is not a folder")
    results = []
    for path in args.recordings:
        with recovered_warnings("analyze"):
            results.append(offline.analyze(path, window_s=args.window))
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
            tmp = target.with_name(target.name + ".tmp")
            tmp.write_text(json.dumps(offline.to_json(r), indent=2) + "\n")
            tmp.replace(target)
            written.append(target)
    if args.json:
        docs = [offline.to_json(r) for r in results]
        json.dump(docs[0] if len(docs) == 1 else docs, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    for r in results:
        _print_one(r)
    if len(results) > 1:
        rows, headers = offline.table_rows(results)
        print("Table 1: measured Δφ RMS vs Eq 16 from the recorded PSD")
        print_table(rows, headers)
    for p in written:
        print(f"wrote {p}")
    return 0


def _print_one(r: dict) -> None:
    state = "complete" if r["complete"] else "INCOMPLETE (recovered)"
    print(f"{r['path']}: {state}, {r['duration_s']:.6g} s, design {r['design']!r}, "
          f"S = {r['sensitivity_rad_s_kg']:.5g} rad s/kg")
    print(f"  {'topic':<22}{'samples':>10}{'rate':>12}")
    for topic, c in r["channels"].items():
        rate = "-" if c["rate_hz"] is None else f"{c['rate_hz']:g} Hz"
        print(f"  {topic:<22}{c['samples']:>10}{rate:>12}")
    acc = r["accel"]
    if acc and acc["dominant_axis"]:
        margin = "" if acc["vc_margin"] is None else f" (margin {acc['vc_margin']:.3g})"
        print(f"  casing acceleration: {acc['dominant_axis']} RMS {acc['psd_rms_m_s2']:.4g} "
              f"m/s2 (PSD), class {acc['vc_class']}{margin}; excited axes "
              f"{', '.join(acc['axes_excited'])}")
    elif acc:
        print("  casing acceleration: none (still casing)")
    er = r["error"]
    if er:
        print(f"  reading error after {r['settle_s']:g} s: RMS {er['rms_error_kg_s']:.4g} kg/s "
              f"({er['rms_error_g_h']:.4g} g/h), Δφ RMS {er['dphi_rms_rad'] * 1e3:.4g} mrad")
        cum = er.get("cumulative_rms_rad_at_hz")
        if cum:
            print("  cumulative RMS Δφ up to " + ", ".join(
                f"{k} Hz: {v * 1e3:.3g}" for k, v in cum.items()) + " mrad")
    est = r["estimate"]
    if est:
        ratio = est.get("measured_over_estimate")
        tail = "" if ratio is None else f"; measured / estimate = {ratio:.3g}"
        print(f"  Eq 16 from the recorded PSD: σ_Δφ = {est['sigma_dphi_rad'] * 1e3:.4g} mrad "
              f"({est['sigma_flow_kg_s']:.4g} kg/s){tail}")
    sw = r["sweep"]
    if sw:
        dev = sw["max_deviation_db_83_93_hz"]
        print(f"  sweep ({sw['frequency_source']} law, {len(sw['freq_hz'])} windows of "
              f"{sw['window_s']:g} s, f_drive {sw['f_drive_hz']:.3f} Hz): largest deviation "
              f"from the model over 83-93 Hz: {_db(dev['phasor'])} (phasor), "
              f"{_db(dev['rms'])} (RMS Δφ; {_db(dev['rms_beyond_1hz_of_f_drive'])} beyond "
              "±1 Hz of f_drive)")
    for n in r["notes"]:
        print(f"  note: {n}")


def _db(x) -> str:
    return "-" if x is None or x != x else f"{x:.2f} dB"
