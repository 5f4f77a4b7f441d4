"""
A design's modes and its sensitivity S
======================================

The default design is the paper's low-flow meter: a tube-window whose first modes are the
swing (≈ 42 Hz, a Coriolis mode), an in-plane mode, the twist (≈ 88 Hz, the actuation mode)
and a second Coriolis mode (≈ 210 Hz).  :class:`vmeter.Model` builds its FE model, reduces it
to its first modes (Eq 5–6) and gives the sensitivity S of Eq 12: the phase difference Δφ
between the two sensors per unit mass flow at the actuation resonance.  The figure shows the
modes with water in the tube, and S as the fluid changes.
"""

import matplotlib.pyplot as plt

import vmeter

water = vmeter.Model(vmeter.load_design(fluid="water", mass_flow_kg_s=1e-4))
for mode in water.modes[:4]:
    print(f"mode {mode.index}: {mode.frequency_hz:7.2f} Hz  {mode.plane:12s}  {mode.role}")
print(f"actuation at {water.actuation_frequency_hz():.2f} Hz, "
      f"S = {water.sensitivity():.2f} rad·s/kg (Eq 12)")

# S with a lighter and a heavier fluid: a heavier fluid lowers f3, and with it S.
densities = [1.2, 250.0, 500.0, 750.0, 998.0, 1250.0, 1500.0]
models = [vmeter.Model(vmeter.load_design(fluid=rho, mass_flow_kg_s=1e-4)) for rho in densities]

fig, (ax_modes, ax_s) = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
roles = [m.role for m in water.modes]
colors = ["tab:red" if r == "actuation" else "tab:blue" if r == "coriolis" else "tab:gray"
          for r in roles]
ax_modes.bar([m.index for m in water.modes], [m.frequency_hz for m in water.modes],
             color=colors)
ax_modes.set(xlabel="mode", ylabel="frequency [Hz]", yscale="log",
             title="modes, water-filled (red: actuation, blue: Coriolis)")
ax_s.plot(densities, [m.sensitivity() for m in models], "o-")
ax_s.set(xlabel="fluid density [kg/m³]", ylabel="S [rad·s/kg]", title="sensitivity S (Eq 12)")
plt.show()
