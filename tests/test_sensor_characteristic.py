"""The sensors' characteristic s = x + k2·x² + k3·x³ before the range clip (issue 13 item 3).

Independent references: the polynomial of the plant's own displacement at the sensor (from the
modal state the meter reports), and Eq 16 for Table 1 with the chosen characteristic.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vmeter.errors import DesignError
from vmeter.experiments.characteristic import CHOSEN, table1_with_characteristic, ycor_spectra
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.model import build_model, default_design, loads_design
from vmeter.model.design import validate


def _with(design, **kw):
    return dataclasses.replace(design, sensors=dataclasses.replace(design.sensors, **kw))


def test_design_fields_load_and_validate():
    d = default_design()
    assert d.sensors.quadratic_per_m == 0.0 and d.sensors.cubic_per_m2 == 0.0
    text = d.to_toml()
    assert "quadratic_per_m = 0.0" in text and "cubic_per_m2 = 0.0" in text
    text = text.replace("quadratic_per_m = 0.0", "quadratic_per_m = -300.0").replace(
        "cubic_per_m2 = 0.0", "cubic_per_m2 = 1e6")
    d2 = loads_design(text)
    assert (d2.sensors.quadratic_per_m, d2.sensors.cubic_per_m2) == (-300.0, 1e6)
    assert d2.sensors.characteristic_deviation(70e-6) == pytest.approx(-300 * 70e-6 + 1e6 * 70e-6**2)
    assert loads_design(d2.to_toml()) == d2
    # a characteristic that turns back within the range is refused, naming the keys
    with pytest.raises(DesignError, match="sensors.quadratic_per_m.*not monotonic"):
        validate(_with(d, quadratic_per_m=1.0 / (2 * 80e-6)))
    with pytest.raises(DesignError, match="not monotonic"):
        validate(_with(d, cubic_per_m2=-1.0 / (3 * 60e-6**2)))
    with pytest.raises(DesignError, match="must be a number"):
        loads_design(text.replace("quadratic_per_m = -300.0", 'quadratic_per_m = "x"'))


@pytest.mark.parametrize("range_m", [1e-3, 75e-6])
def test_kernel_applies_polynomial_to_the_displacement_before_the_clip(range_m):
    k2, k3 = -400.0, 2e6
    d = _with(default_design().with_fluid("water"), quadratic_per_m=k2, cubic_per_m2=k3,
              range_m=range_m)
    if range_m < d.actuator.amplitude_m:  # a range below the drive: only to see the clip act
        d = dataclasses.replace(d, actuator=dataclasses.replace(d.actuator, amplitude_m=60e-6))
    meter = VirtualMeter(d, MeterConfig(sensor_noise=False))
    rng = np.random.default_rng(1)
    a0 = np.zeros((20000, 6))
    a0[:, 1] = 0.5 * rng.standard_normal(20000)
    meter.process(a0[:10000], 1e-4)
    b = meter.process(a0[10000:], 1e-4)
    # the modal state at output j is the one after sample k_j: the sensors see it at k_j + 1
    k = ((b.out_t_ns() - b.t0_ns) // b.dt_ns).astype(int) + 1
    ok = k < b.n_samples
    x = np.asarray(b.z_modal)[ok] @ meter.model.C_s.T  # true displacements (n_out, 2)
    want = np.clip(x + k2 * x**2 + k3 * x**3, -range_m, range_m)
    got = np.column_stack([b.s1_m[k[ok]], b.s2_m[k[ok]]])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)
    clipped = np.abs(want) >= range_m
    assert clipped.any() == (range_m < 1e-3)
    assert np.max(np.abs(want - x)) > 1e-7  # the polynomial did something


@pytest.mark.slow
def test_table1_with_the_chosen_characteristic_vs_eq16():
    """Exp 5 ends 5–20 % above Eq 16, exps 2–4 stay within 5 % (issue 13 Done-when)."""
    d = default_design()
    assert abs(CHOSEN.deviation(70e-6)) <= 0.03 and abs(CHOSEN.deviation(-70e-6)) <= 0.03
    rows = {r.experiment: r for r in table1_with_characteristic(d, CHOSEN, model=build_model(d))}
    for e in (2, 3, 4):
        assert rows[e].ratio == pytest.approx(1.0, abs=0.05), (e, rows[e].ratio)
    assert 1.05 <= rows[5].ratio <= 1.20, rows[5].ratio
    # the shipped linear sensors with the shipped range fall below Eq 16 in exp 5
    lin = table1_with_characteristic(d, dataclasses.replace(CHOSEN, quadratic_per_m=0.0,
                                                            range_m=d.sensors.range_m), (5,))
    assert lin[0].ratio < 1.0


@pytest.mark.slow
def test_ycor_spectrum_shows_the_fold_at_twice_f1():
    d = default_design()
    s = ycor_spectra(d, CHOSEN, 5, seconds=8.0)
    two_f1 = 2 * s.f_coriolis_hz
    assert abs(two_f1 - s.f_drive_hz) < s.lpf_cutoff_hz  # 2·f₁ falls in the reading's band
    # the characteristic's products of the linear run sit at 2·f₁, not elsewhere near it
    assert s.band_rms_m("predicted", two_f1) > 5 * s.band_rms_m("predicted", 60.0)
    # the runs really differ there, by the predicted order of magnitude
    ratio = s.band_rms_m("difference", two_f1) / s.band_rms_m("predicted", two_f1)
    assert 0.3 < ratio < 3.0
    assert s.band_rms_m("characteristic") > s.band_rms_m("linear")
