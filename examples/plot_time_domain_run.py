"""
A 10 s run of the virtual meter on a shaking casing
===================================================

:func:`vmeter.run` runs the meter in the time domain, as ``vmeter run`` does: the discrete
plant driven by its drive loop at the actuation resonance, the sensors (noise, range), the
phase demodulation with its 5 Hz low-pass, Δφ (Eq 11) and the reading Φ = Δφ/S.  Here the
casing is shaken along a_y by a flat 10–500 Hz acceleration of 0.1492 m/s² RMS (the paper's
experiment 4) while 0.1 g/s of water flows.  The Eq 16 estimate of the same PSD from
:class:`vmeter.Model` is drawn beside the measured phase error.
"""

import matplotlib.pyplot as plt
import numpy as np

import vmeter

design = vmeter.load_design(fluid="water", mass_flow_kg_s=1e-4)
rms_m_s2 = 0.1492
f_hz = np.linspace(10.0, 500.0, 2000)
psd = np.full_like(f_hz, rms_m_s2 ** 2 / (f_hz[-1] - f_hz[0]))   # flat: (m/s²)²/Hz

result = vmeter.run(design, duration_s=10.0, psd=(f_hz, psd), axis="ay", seed=1)
s = result.summary
model = vmeter.Model(design)
sigma = model.sigma_dphi(f_hz, psd, axis="ay")
print(f"true flow {s.flow_true_kg_s:g} kg/s, mean reading {s.reading_mean_kg_s:.4g} kg/s")
print(f"RMS dphi after {s.settle_s:g} s: {s.dphi_rms_rad * 1e3:.3f} mrad measured, "
      f"{sigma * 1e3:.3f} mrad from Eq 16")

settled = result.t_s >= s.settle_s
fig, (ax_r, ax_d) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, layout="constrained")
ax_r.plot(result.t_s, result.reading_kg_s * 3.6e6, lw=0.8, label="reading")
ax_r.plot(result.t_s, result.flow_true_kg_s * 3.6e6, label="true flow")
ax_r.set(ylabel="mass flow [g/h]", title="the reading Φ = Δφ/S")
ax_r.legend()
dphi = result.dphi_rad - result.dphi_rad[settled].mean()
ax_d.plot(result.t_s[settled], dphi[settled] * 1e3, lw=0.8)
for sign in (1, -1):
    ax_d.axhline(sign * sigma * 1e3, color="tab:red", lw=0.8)
ax_d.set(xlabel="time [s]", ylabel="Δφ − mean [mrad]",
         title="Δφ after settling; red: ± σ_Δφ of Eq 16")
plt.show()
