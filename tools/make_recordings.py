#!/usr/bin/env python
"""Regenerate the shipped example recordings in ``recordings/``.

    .venv/bin/python tools/make_recordings.py [--out recordings] [--force] [--only sweep|table1]

What is made (see recordings/README.md for what each shows):

* ``sweep-35-100hz.mcap``: a shaker sweep (Eq 15, exponential, 35 → 100 Hz in 180 s on a_y,
  after the settling time of still casing for the drive to lock), zero flow.  Replayed
  (``vmeter replay``) or analysed (``vmeter analyze``) it gives Fig 8.
* ``table1-exp1.mcap`` … ``table1-exp5.mcap``: the five Table 1 experiments at the paper's
  disturbance RMS (0.0072 … 0.2977 m/s² on a_y, 10-500 Hz); ``vmeter analyze`` on them gives
  Table 1 (measured Δφ RMS beside Eq 16 from the recorded PSD).

Both come from :mod:`vmeter.experiments` (``run_sweep``, ``table1.run_one``: the same runs as
``vmeter experiment``) when it is importable, else from a direct fallback here (flat-PSD
noise, a fixed sweep amplitude).

Size.  A full-rate recording of the default 10 kHz meter is ~0.3 MB per second of shaken data
(float64 sensor noise barely compresses), so the paper's own sweep (10 → 200 Hz in 600 s) would
be ~180 MB.  These recordings use the default design with ``electronics.fs_hz = 2000`` (and only
the modes below 0.45·fs): still 23 samples per period of the 88 Hz drive, Nyquist 1 kHz above
the 500 Hz multisine band, the same sensor noise density, S within 0.02 % of the 10 kHz meter;
~80 kB/s.  The sweep covers 35–100 Hz (the 42 Hz Coriolis peak and the 83–93 Hz band of Fig 8)
at 0.24 Hz/s at 42 Hz and 0.5 Hz/s at 88 Hz, slow enough for 1 s analysis windows.  The Table 1
runs are the settling time plus one ≈20 s measurement period.  About 25 MB in all.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsp.generators import ExpSweep  # noqa: E402
from vmeter import __version__  # noqa: E402
from vmeter.frequency import transfer  # noqa: E402
from vmeter.instrument.meter import MeterConfig, VirtualMeter, settle_time_s  # noqa: E402
from vmeter.instrument.simulation import PsdCasing, run_meter  # noqa: E402
from vmeter.io import Recorder  # noqa: E402
from vmeter.model.design import default_design  # noqa: E402

#: Table 1 of the paper: disturbance RMS (m/s²) of the five experiments.
TABLE1_RMS_M_S2 = (0.0072, 0.0113, 0.0377, 0.1492, 0.2977)
SWEEP = dict(f1_hz=35.0, f2_hz=100.0, duration_s=180.0, amplitude_m_s2=0.005)
TABLE1_DURATION_S = 25.0


def shipped_design(fs_hz: float = 2000.0):
    """The default design at ``fs_hz`` keeping only the modes below 0.45·fs (see the notes)."""
    from vmeter.offline import meter_model

    d = default_design()
    d = dataclasses.replace(d, name=d.name + f" ({fs_hz / 1000:g} kHz electronics)",
                            electronics=dataclasses.replace(d.electronics, fs_hz=fs_hz))
    n = meter_model(d).n_modes
    return dataclasses.replace(d, model=dataclasses.replace(d.model, n_modes=n))


class _DelayedSweep:
    """Zeros for ``start_s``, then an exponential sweep on one axis."""

    def __init__(self, sweep: ExpSweep, start_n: int, col: int):
        self._sweep, self._left, self._col = sweep, start_n, col

    def next(self, n: int) -> np.ndarray:
        a0 = np.zeros((n, 6))
        z = min(n, self._left)
        self._left -= z
        a0[z:, self._col] = self._sweep.generate(n - z)
        return a0


def _config(design, meter, run: dict) -> dict:
    return {"design": design.to_dict(), "run": run,
            "meter": {"sensitivity_rad_s_kg": meter.sensitivity_rad_s_kg,
                      "drive_frequency_hz": meter.f_drive0_hz,
                      "drive": dataclasses.asdict(meter.config.drive)},
            "version": __version__}


def _record(path: Path, design, casing_of, run: dict, seed: int, force: bool, command: str):
    meter = VirtualMeter(design, MeterConfig(seed=seed))
    casing = casing_of(meter)
    t0 = time.perf_counter()
    with Recorder(path, config=_config(design, meter, run), design_toml=design.to_toml(),
                  seed=seed, command=command, force=force) as rec:
        res = run_meter(meter, run["duration_s"], flow_kg_s=run["flow_kg_s"], casing=casing,
                        sinks=(rec,))
    s = res.summary
    print(f"{path.name}: {run['duration_s']:g} s, {path.stat().st_size / 1e6:.2f} MB, "
          f"dphi RMS {s.dphi_rms_rad * 1e3:.4g} mrad, {time.perf_counter() - t0:.1f} s")


def make_sweep(out: Path, force: bool, command: str, seed: int = 1) -> Path:
    """The sweep, with :func:`vmeter.experiments.shaker_sweep.run_sweep` when it is there (the
    amplitude then keeps the sensors in range at the 42 Hz resonance), else directly."""
    design = shipped_design()
    path = out / "sweep-35-100hz.mcap"
    try:
        from vmeter.experiments.shaker_sweep import SweepConfig, run_sweep
    except ImportError:
        run_sweep = None
    if run_sweep is not None:
        if path.exists() and not force:
            raise SystemExit(f"{path} exists (use --force)")
        t0 = time.perf_counter()
        cfg = SweepConfig(f1_hz=SWEEP["f1_hz"], f2_hz=SWEEP["f2_hz"],
                          duration_s=SWEEP["duration_s"], seed=seed)
        r = run_sweep(design, cfg, record=path, command=command, force=force, progress=False)
        print(f"{path.name}: sweep {cfg.f1_hz:g}-{cfg.f2_hz:g} Hz in {cfg.duration_s:g} s at "
              f"{r.amplitude_m_s2:g} m/s2, {path.stat().st_size / 1e6:.2f} MB, "
              f"{r.saturated_samples} saturated samples, {time.perf_counter() - t0:.1f} s")
        return path
    start_s = settle_time_s(design)
    exc = {"kind": "sweep", **SWEEP, "start_s": start_s, "axis": "ay"}
    run = {"duration_s": start_s + SWEEP["duration_s"] + 1.0, "flow_kg_s": 0.0, "axis": "ay",
           "seed": seed, "realtime": False, "excitation": exc, "fluid_changes": []}

    def casing(meter):
        sw = ExpSweep(SWEEP["f1_hz"], SWEEP["f2_hz"], SWEEP["duration_s"],
                      SWEEP["amplitude_m_s2"], meter.fs_hz)
        return _DelayedSweep(sw, int(round(start_s * meter.fs_hz)), 1)

    _record(path, design, casing, run, seed, force, command)
    return path


def make_table1(out: Path, force: bool, command: str) -> list[Path]:
    """The five experiments, with :mod:`vmeter.experiments.table1` when it is there (its
    multisine disturbances, one ≈20 s measurement period each), else flat-PSD noise."""
    design = shipped_design()
    try:
        from vmeter.experiments.table1 import (
            run_one,
            table1_disturbances,
            table1_recording_name,
        )
    except ImportError:
        run_one = None
    if run_one is not None:
        from vmeter.offline import meter_model

        model = meter_model(design)
        paths = []
        for dist in table1_disturbances():
            path = out / table1_recording_name(dist.experiment)
            t0 = time.perf_counter()
            r = run_one(design, dist, model=model, periods=1, record=path, command=command,
                        force=force, progress=False, no_range=False)
            print(f"{path.name}: {r.disturbance_rms_m_s2:g} m/s2, measured "
                  f"{r.measured_rms_rad * 1e3:.4g} mrad, Eq 16 {r.model_rad * 1e3:.4g} mrad, "
                  f"{path.stat().st_size / 1e6:.2f} MB, {time.perf_counter() - t0:.1f} s")
            paths.append(path)
        return paths
    paths = []
    for i, rms in enumerate(TABLE1_RMS_M_S2, start=1):
        f, p = transfer.flat_psd(rms, 10.0, 500.0)
        exc = {"kind": "psd", "shape": "flat", "f_lo_hz": 10.0, "f_hi_hz": 500.0,
               "rms_m_s2": rms, "axis": "ay", "table1_experiment": i}
        run = {"duration_s": TABLE1_DURATION_S, "flow_kg_s": 0.0, "axis": "ay", "seed": i,
               "realtime": False, "psd_rms_m_s2": rms, "excitation": exc, "fluid_changes": []}

        def casing(meter, f=f, p=p, i=i):
            return PsdCasing(f, p, meter.fs_hz, axis="ay", seed=i)

        path = out / f"table1-exp{i}.mcap"
        _record(path, design, casing, run, i, force, command)
        paths.append(path)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "recordings")
    ap.add_argument("--force", action="store_true", help="overwrite existing recordings")
    ap.add_argument("--only", choices=["sweep", "table1"])
    args = ap.parse_args(argv)
    command = "tools/make_recordings.py" + (f" --only {args.only}" if args.only else "")
    args.out.mkdir(parents=True, exist_ok=True)
    if args.only in (None, "sweep"):
        make_sweep(args.out, args.force, command)
    if args.only in (None, "table1"):
        make_table1(args.out, args.force, command)
    total = sum(p.stat().st_size for p in args.out.glob("*.mcap"))
    print(f"recordings in {args.out}: {total / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
