"""
A site's floor, assessed from a recording
=========================================

:func:`vmeter.site` reads a floor's casing acceleration (here the shipped recording of the
paper's experiment 3, from ``recordings/``), estimates its PSD, gives the floor's vibration
class and, for each design, the flow error Eq 16 predicts with its 95 % interval (or, when the
log cannot tell, the reason), and the band that carries that error.  The figure shows the
recorded PSD over the VC curves, as Fig 9 does, with the design's error band shaded.
"""

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from scipy.signal import welch

import vmeter
from vmeter.floor import floor_curve

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
recording = HERE.parent / "recordings" / "table1-exp3.mcap"

report = vmeter.site(recording)
print(f"{recording.name}: class {report['vc_class']}, "
      f"RMS {report['rms_m_s2']:.4g} m/s² along {report['axis']}")
for d in report["designs"]:
    if d["flow_error_g_h"] is None:
        print(f"  design {d['design']}: cannot tell ({d['warnings']})")
        continue
    lo, hi = d["flow_error_g_h_ci95"]
    print(f"  design {d['design']}: flow error {d['flow_error_g_h']:.3g} g/h RMS "
          f"(95 % interval {lo:.3g} … {hi:.3g}), from {d['error_band_hz'][0]:.1f} to "
          f"{d['error_band_hz'][1]:.1f} Hz")
for w in report["warnings"]:
    print("  warning:", w)

# The same acceleration, read back for the picture.
rec = vmeter.open_recording(recording)
t_ns, a0, fs_hz = rec.acceleration()
f_hz, psd = welch(a0[:, 1] - a0[:, 1].mean(), fs=fs_hz, nperseg=8192)

fig, ax = plt.subplots(figsize=(8, 4.2), layout="constrained")
for name in ("VC-A", "VC-B", "VC-C", "VC-D", "VC-E"):
    fc, pc = floor_curve(name)
    keep = pc > 0
    ax.loglog(fc[keep], pc[keep], lw=0.8, color="gray")
    ax.annotate(name, (1.5, np.interp(1.5, fc[keep], pc[keep])), fontsize=7, color="gray",
                va="bottom")
ax.loglog(f_hz[1:], psd[1:], lw=0.8, label=f"{recording.name}, a_y (Welch)")
band = report["designs"][0]["error_band_hz"]
ax.axvspan(*band, color="tab:red", alpha=0.15, label="the default design's error band")
ax.set(xlim=(1, 1000), ylim=(1e-11, 1e-3), xlabel="frequency [Hz]", ylabel="PSD [(m/s²)²/Hz]",
       title=f"{recording.name}: class {report['vc_class']}")
ax.legend(loc="lower left")
plt.show()
