r"""
The flow error a floor causes (Eq 16)
=====================================

A floor's vibration is given as a vibration-criterion curve (VC-A … VC-E, one-third-octave
band velocities) or a measured PSD.  Eq 16 turns an acceleration PSD :math:`\Phi_a` into the RMS
phase error

.. math:: \sigma_{\Delta\varphi} = \sqrt{\int |T_{\Delta\varphi,a}(\nu)|^2\,\Phi_a(\nu)\,d\nu}

with T of Eq 14 after the phase demodulation and its low-pass: only the band around the
actuation frequency f3 reaches the reading.  Divided by S it is a flow error.  The figure shows
the magnitude of T (Fig 6) and the running σ_Δφ over frequency for the VC-C curve: the error
builds up near f3 and at the modes that leak through the low-pass.
"""

import matplotlib.pyplot as plt
import numpy as np

import vmeter
from vmeter.floor import floor_curve

model = vmeter.Model()
f_hz, psd = floor_curve("VC-C")
sigma = model.sigma_dphi(f_hz, psd, axis="ay")
s = model.sensitivity()
print(f"VC-C along ay: sigma_dphi = {sigma * 1e3:.4g} mrad (Eq 16), "
      f"flow error {sigma / s * 3.6e6:.3g} g/h RMS")

# The running integral of Eq 16 on a fine grid, as the integral itself is evaluated.
grid = np.linspace(f_hz[0], f_hz[-1], 20000)
weight = np.abs(model.transmissibility(grid, axis="ay")) ** 2 * np.interp(grid, f_hz, psd)
running = np.sqrt(np.concatenate([[0.0], np.cumsum(np.diff(grid) * (weight[1:] + weight[:-1])
                                                   / 2)]))
print(f"running integral at its end: {running[-1] * 1e3:.4g} mrad")

fig, (ax_t, ax_c) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, layout="constrained")
ax_t.loglog(grid, np.abs(model.transmissibility(grid, axis="ay", demod=False)),
            label="without demodulation")
ax_t.loglog(grid, np.abs(model.transmissibility(grid, axis="ay")), label="with demodulation")
ax_t.set(ylabel="|T_Δφ,ay| [rad/(m/s²)]", title="Eq 14 (Fig 6)")
ax_t.legend()
ax_c.semilogx(grid, running * 1e3)
ax_c.axvline(model.actuation_frequency_hz(), color="tab:red", lw=0.8, label="f3")
ax_c.set(xlabel="frequency [Hz]", ylabel="running σ_Δφ [mrad]",
         title=f"Eq 16 for VC-C: {sigma * 1e3:.3g} mrad")
ax_c.legend()
plt.show()
