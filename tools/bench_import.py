"""`vmeter import` throughput and memory (a module of tools/bench; also runs alone).

    .venv/bin/python tools/bench_import.py [--seconds 60] [--repeats 3] [--hour] [--json]

* ``import_short_samples_per_s_<fmt>``: median import throughput of a four-channel 10 kHz log
  of ``--seconds`` in each format (TDMS, HDF5, CSV, WAV), channel-samples per second, imports of
  all formats interleaved ``--repeats`` times in this process (min-max beside the median);
* with ``--hour``: a one-hour four-channel 10 kHz TDMS file (made by tools/make_long_log.py, not
  shipped) imported in a fresh process: its peak RSS (``import_hour_peak_rss_mb``, target
  < 500 MB) and throughput (``import_hour_samples_per_s``); then ``vmeter analyze`` of that
  one-hour recording in a fresh process (a real meter's log: s1, s2 demodulated here): its peak
  RSS (``analyze_hour_peak_rss_mb``) and throughput (``analyze_samples_per_s``, channel-samples
  of the log per second, as the import's: 4 channels × 3.6e7 samples over the wall time),
  three times, each after an import of the same hour as a CSV file (3.4 GB), each in a fresh
  process (``import_samples_per_s_csv``, values per second, the time column not counted).

``tools/bench`` runs both (the hour unless ``--quick``).

Nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

CHANNELS = 4
_MAPS = {
    "tdms": ["s1=meter/s1", "s2=meter/s2", "ay=casing/ay", "az=casing/az"],
    "h5": ["s1=/meter/s1", "s2=/meter/s2", "ay=/casing/ay", "az=/casing/az"],
    "csv": ["s1=s1", "s2=s2", "ay=ay", "az=az"],
    "wav": ["s1=1", "s2=2", "ay=3", "az=4"],
}


def _mapping(ext: str) -> dict:
    return dict(m.split("=", 1) for m in _MAPS[ext])


def bench_import(seconds: float = 60.0, repeats: int = 3, fs_hz: float = 10000.0) -> dict:
    """Import throughput per format, interleaved (in-process, the file cache warm)."""
    from make_long_log import write

    from vmeter.io.importer import import_file

    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        srcs = {ext: write(Path(d) / f"log.{ext}", seconds, fs_hz) for ext in _MAPS}
        times: dict[str, list] = {ext: [] for ext in srcs}
        for r in range(repeats + 1):  # the first round warms caches and imports
            for ext, src in srcs.items():
                t = time.perf_counter()
                import_file(src, Path(d) / f"out-{ext}.mcap", mapping=_mapping(ext), force=True,
                            units={"ay": "m/s2"} if ext == "wav" else None)
                if r:
                    times[ext].append(time.perf_counter() - t)
        n = seconds * fs_hz * CHANNELS
        for ext, ts in times.items():
            fmt = {"h5": "hdf5"}.get(ext, ext)
            v = [n / t for t in ts]
            out[f"import_short_samples_per_s_{fmt}"] = statistics.median(v)
            out[f"import_short_samples_per_s_{fmt}_min"] = min(v)
            out[f"import_short_samples_per_s_{fmt}_max"] = max(v)
    out["import_bench_seconds"] = seconds
    return out


def bench_import_hour(fs_hz: float = 10000.0, keep: Path | None = None,
                      repeats: int = 3) -> dict:
    """Peak RSS and throughput of importing a one-hour four-channel TDMS log; then, in turn
    ``repeats`` times, an import of the same hour as CSV and ``analyze`` of the TDMS import's
    recording (each a fresh process, as users run them)."""
    from make_long_log import write

    with tempfile.TemporaryDirectory() as d:
        src = keep if keep is not None and keep.exists() else write(
            (keep or Path(d) / "hour.tdms"), 3600.0, fs_hz)
        rec = Path(d) / "hour.mcap"
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        args = ["import", str(src), "--record", str(rec), "--json"] + [
            f"--map={m}" for m in _MAPS["tdms"]]
        # The child reports its own VmHWM (peak RSS since exec): ru_maxrss of a child on Linux
        # also counts the pages of this (bigger) parent it was forked from.
        code = ("import sys; from vmeter.cli import main; rc = main(sys.argv[1:]); "
                "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]; "
                "print(int(hwm.split()[1]), file=sys.stderr); sys.exit(rc)")
        def fresh(argv):  # (wall s, peak RSS MB) of one vmeter command in its own process
            t = time.perf_counter()
            p = subprocess.run([sys.executable, "-c", code, *argv], check=True, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            return time.perf_counter() - t, int(p.stderr.strip().splitlines()[-1]) / 1024

        wall, peak = fresh(args)
        csv = write(Path(d) / "hour.csv", 3600.0, fs_hz)
        csv_rec = Path(d) / "hour-csv.mcap"
        csv_args = ["import", str(csv), "--record", str(csv_rec), "--json"] + [
            f"--map={m}" for m in _MAPS["csv"]]
        fresh(csv_args + ["--force"])  # (its pages into the cache, as the TDMS file's are)
        n = 3600.0 * fs_hz * CHANNELS
        v, a = [], []
        for _ in range(repeats):  # the CSV import and the analysis, in turn
            csv_rec.unlink()  # (a new file, as a first import writes: no file replaced)
            v.append(n / fresh(csv_args)[0])
            a_wall, a_peak = fresh(["analyze", str(rec), "--json"])
            a.append(n / a_wall)
        csv_mb = csv.stat().st_size / 1e6
        csv.unlink()
        return {"import_samples_per_s_csv": statistics.median(v),
                "import_samples_per_s_csv_min": min(v), "import_samples_per_s_csv_max": max(v),
                "import_hour_csv_file_mb": csv_mb,
                "import_hour_peak_rss_mb": peak,
                "import_hour_samples_per_s": 3600.0 * fs_hz * CHANNELS / wall,
                "import_hour_wall_s": wall,
                "import_hour_file_mb": src.stat().st_size / 1e6,
                "import_hour_recording_mb": rec.stat().st_size / 1e6,
                "analyze_hour_peak_rss_mb": a_peak,
                "analyze_samples_per_s": statistics.median(a),
                "analyze_samples_per_s_min": min(a), "analyze_samples_per_s_max": max(a)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--hour", action="store_true", help="also the one-hour TDMS import")
    ap.add_argument("--keep", type=Path, help="make/keep the hour file here (reused if present)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = bench_import(a.seconds, a.repeats)
    if a.hour:
        res.update(bench_import_hour(keep=a.keep))
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        for k, v in res.items():
            if k.endswith(("_min", "_max")):
                continue
            lo, hi = res.get(f"{k}_min"), res.get(f"{k}_max")
            extra = f"  (min-max {lo:.3g}-{hi:.3g})" if lo is not None else ""
            print(f"{k:40s} {v:.4g}{extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
