"""
Importing a lab's CSV log
=========================

:func:`vmeter.import_file` is the one edge where a foreign file enters: it turns a CSV (or
WAV, TDMS, UFF 58, HDF5, another tool's MCAP) into a recording with the same topics and
schemas a simulated run writes, so :func:`vmeter.open_recording`, :func:`vmeter.analyze` and
:func:`vmeter.site` read it unchanged.  This script writes a small CSV in a temporary folder:
20 s of a floor's vertical acceleration in g at 1 kHz (a 30 Hz machine tone in noise), with a
time column; imports it with its unit; and reads the recording back.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import vmeter

scratch = tempfile.TemporaryDirectory()
folder = Path(scratch.name)
fs_hz, duration_s = 1000.0, 20.0
t_s = np.arange(int(fs_hz * duration_s)) / fs_hz
rng = np.random.default_rng(7)
ay_g = 2e-4 * np.sin(2 * np.pi * 30.0 * t_s) + 5e-5 * rng.standard_normal(t_s.size)
csv = folder / "floor_log.csv"
np.savetxt(csv, np.column_stack([t_s, ay_g]), delimiter=",", header="time_s,acc_y",
           comments="", fmt="%.6g")

result = vmeter.import_file(csv, folder / "floor.mcap", mapping={"ay": "acc_y"},
                            units={"ay": "g"})
print(f"imported {result.samples} samples at {result.fs_hz:g} Hz "
      f"({result.duration_s:g} s), streams {result.streams}")
for note in result.notes:
    print("note:", note)

rec = vmeter.open_recording(result.out)
t_ns, a0, fs = rec.acceleration()
ay = a0[:, 1]
print(f"a_y RMS in the recording {ay.std():.4g} m/s² "
      f"= the CSV's {ay_g.std():.4g} g × 9.80665 = {ay_g.std() * 9.80665:.4g} m/s²")

fig, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
n = 200  # the first 0.2 s
ax.plot(t_s[:n], ay_g[:n] * 9.80665, lw=3, alpha=0.4, label="CSV, g × 9.80665")
ax.plot(t_ns[:n] * 1e-9, ay[:n], lw=0.8, label="recording, m/s²")
ax.set(xlabel="time [s]", ylabel="a_y [m/s²]", title="the first 0.2 s, in the CSV and imported")
ax.legend()
plt.show()
scratch.cleanup()
