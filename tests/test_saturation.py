"""Why the demo's experiment-4 run hits the sensor range: a closed-form count against the meter.

a_y (a uniform casing translation) excites only the symmetric modes, almost all of it the 42 Hz
Coriolis (swing) mode: y_cor is narrow-band Gaussian with σ from Eq 10's frequency response.
s1,2 = ±A·sin φ + y_cor with the drive amplitude A, so a sensor is at its range R when
A·|sin φ| + |y_cor| > R; averaged over the drive phase that is the expected fraction of samples.
"""

import numpy as np
import pytest
from scipy.stats import norm

from vmeter.frequency import transfer
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import PsdCasing, run_meter
from vmeter.model import default_design


def expected_saturated_fraction(model, rms_m_s2: float) -> tuple[float, float]:
    f = np.linspace(10.0, 500.0, 200_001)
    h = transfer.frequency_response(model, f, 0.0, output="y_cor", input="ay")
    sigma = float(np.sqrt(np.trapezoid(np.abs(h) ** 2 * rms_m_s2**2 / 490.0, f)))
    a, r = model.design.actuator.amplitude_m, model.design.sensors.range_m
    phi = np.linspace(0.0, np.pi, 100_001)
    return float(np.mean(2.0 * norm.sf((r - a * np.sin(phi)) / sigma))), sigma


@pytest.mark.slow
def test_experiment_4_saturation_count_follows_the_42_hz_response(air):
    frac, sigma = expected_saturated_fraction(air, 0.1492)
    assert 9e-6 < sigma < 12e-6  # ≈ 10.7 µm of y_cor against 15 µm of headroom
    d = default_design()
    f, p = transfer.flat_psd(0.1492)
    counts = []
    for seed in (0, 1, 2):
        meter = VirtualMeter(d, MeterConfig(seed=seed))
        res = run_meter(meter, 60.0, casing=PsdCasing(f, p, meter.fs_hz, axis="ay", seed=seed),
                        progress=False)
        counts.append(res.summary.saturated_samples)
    n = 60.0 * meter.fs_hz
    # a narrow-band response (0.4 Hz wide) gives few independent envelopes in 60 s: each run
    # scatters by ±35 %, their mean by less
    assert all(0.5 < c / (frac * n) < 1.6 for c in counts), (counts, frac * n)
    assert abs(np.mean(counts) / (frac * n) - 1) < 0.2, (counts, frac * n)
