"""Table 1 with a sensor characteristic, and the spectrum of y_cor that shows why.

    python tools/sensor_characteristic.py [--k2 PER_M] [--k3 PER_M2] [--range M] [--periods N]
                                          [--png FILE] [--scan] [--json]

Prints measured σ_Δφ / Eq 16 for Table 1 experiments 2–5 with the linear sensors of the default
design and with the characteristic (default: ``vmeter.experiments.characteristic.CHOSEN``), and
draws the spectra of y_cor before demodulation for experiment 5 (``--png``).  ``--scan`` prints
the grid over range and k2 (deviations ±1, 2, 3 % at 70 µm) behind the choice.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vmeter.experiments.characteristic import (
    CHOSEN,
    Characteristic,
    plot_ycor_spectra,
    table1_with_characteristic,
    ycor_spectra,
)
from vmeter.model import build_model, default_design

A_M = 70e-6


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--k2", type=float, default=CHOSEN.quadratic_per_m, help="1/m")
    p.add_argument("--k3", type=float, default=CHOSEN.cubic_per_m2, help="1/m²")
    p.add_argument("--range", type=float, default=CHOSEN.range_m, dest="range_m", help="m")
    p.add_argument("--periods", type=int, default=1)
    p.add_argument("--png", type=Path)
    p.add_argument("--scan", action="store_true")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    d = default_design()
    model = build_model(d)
    ch = Characteristic(a.k2, a.k3, a.range_m)
    out = {"characteristic": {"quadratic_per_m": ch.quadratic_per_m, "cubic_per_m2": ch.cubic_per_m2,
                              "range_m": ch.range_m, "deviation_at_+70um": ch.deviation(A_M),
                              "deviation_at_-70um": ch.deviation(-A_M)}}
    rows = {}
    for name, c in (("linear, shipped range", Characteristic(range_m=d.sensors.range_m)),
                    ("linear, same range", Characteristic(range_m=ch.range_m)),
                    ("characteristic", ch)):
        rows[name] = {r.experiment: r.ratio for r in
                      table1_with_characteristic(d, c, periods=a.periods, model=model)}
    out["ratio_measured_over_eq16"] = rows
    if a.scan:
        scan = []
        for r_m in (85e-6, 90e-6, 95e-6, 100e-6, 110e-6, 120e-6, 150e-6):
            for dev in (-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03):
                res = table1_with_characteristic(d, Characteristic(dev / A_M, 0.0, r_m), (4, 5),
                                                 model=model)
                scan.append({"range_m": r_m, "deviation_at_+70um": dev,
                             "exp4": res[0].ratio, "exp5": res[1].ratio})
        out["scan"] = scan
    if a.png is not None:
        s = ycor_spectra(d, ch, 5, model=model)
        plot_ycor_spectra(a.png, s, ch)
        f3, f2 = s.f_drive_hz, 2 * s.f_coriolis_hz
        out["ycor_spectra"] = {"f_drive_hz": f3, "f_coriolis_hz": s.f_coriolis_hz, "png": str(a.png)}
        for which in ("linear", "characteristic", "difference", "predicted"):
            out["ycor_spectra"][f"rms_f3_band_{which}_m"] = s.band_rms_m(which)
            out["ycor_spectra"][f"rms_2f1_band_{which}_m"] = s.band_rms_m(which, f2)
    if a.json:
        json.dump(out, sys.stdout, indent=2)
        print()
        return 0
    c = out["characteristic"]
    print(f"characteristic s = x + {ch.quadratic_per_m:.6g}·x² + {ch.cubic_per_m2:.6g}·x³, "
          f"range ±{ch.range_m * 1e6:g} µm: {c['deviation_at_+70um']:+.2%} at +70 µm, "
          f"{c['deviation_at_-70um']:+.2%} at −70 µm")
    print(f"{'measured / Eq 16':<24}" + "".join(f"   exp {e}" for e in (2, 3, 4, 5)))
    for name, r in rows.items():
        print(f"{name:<24}" + "".join(f"  {r[e]:6.4f}" for e in (2, 3, 4, 5)))
    for row in out.get("scan", []):
        print(f"scan: range {row['range_m'] * 1e6:5.0f} µm  {row['deviation_at_+70um']:+.0%} at +70 µm"
              f"  exp4 {row['exp4']:.4f}  exp5 {row['exp5']:.4f}")
    if "ycor_spectra" in out:
        s = out["ycor_spectra"]
        for band, c in (("f3", s["f_drive_hz"]), ("2f1", 2 * s["f_coriolis_hz"])):
            print(f"y_cor RMS in {c:.1f} ± 5 Hz [nm]: " + ", ".join(
                f"{w} {s[f'rms_{band}_band_{w}_m'] * 1e9:.4g}"
                for w in ("linear", "characteristic", "difference", "predicted")))
        print(f"wrote {s['png']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
