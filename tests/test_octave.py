"""One-third-octave bands and conversions against closed forms."""

import numpy as np
import pytest

from dsp import octave as oc


def test_nominal_and_exact_centres_follow_iec_61260():
    b = oc.third_octave_bands(1.0, 80.0)
    assert len(b) == 20
    np.testing.assert_allclose(
        b.nominal_hz,
        [1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8, 10, 12.5, 16, 20, 25, 31.5, 40, 50, 63, 80],
    )
    # exact centres are 10**(x/10) · 1 kHz; nominal values round them to 2-3 digits
    np.testing.assert_allclose(b.centre_hz, b.nominal_hz, rtol=0.02)
    np.testing.assert_allclose(b.lower_hz * b.upper_hz, b.centre_hz**2, rtol=1e-12)
    np.testing.assert_allclose(b.upper_hz[:-1], b.lower_hz[1:], rtol=1e-12)
    assert b.centre_hz[5] == pytest.approx(np.sqrt(10.0), rel=1e-12)  # 3.15 Hz band
    assert oc.RELATIVE_BANDWIDTH == pytest.approx(0.2308, abs=1e-4)
    # a frequency just above an upper edge starts the next band
    assert len(oc.third_octave_bands(1.0, 1000 * 10 ** (-10.5 / 10) * 1.001)) == 21


def test_bands_10_to_500_hz_nominal_and_contiguous():
    b = oc.third_octave_bands(10.0, 500.0)
    nominal = [10, 12.5, 16, 20, 25, 31.5, 40, 50, 63, 80, 100, 125, 160, 200, 250, 315, 400,
               500]
    np.testing.assert_array_equal(b.nominal_hz, nominal)
    np.testing.assert_allclose(oc.bands_from_index([0]).centre_hz, 1000.0)
    np.testing.assert_allclose(b.upper_hz / b.lower_hz, 10 ** 0.1)
    np.testing.assert_allclose(b.upper_hz[:-1], b.lower_hz[1:], rtol=1e-15)
    assert len(oc.third_octave_bands(0.9, 1.1)) == 1


def test_band_rms_of_flat_psd_is_closed_form():
    f = np.linspace(0.0, 2000.0, 20001)
    s0 = 3e-4
    b = oc.third_octave_bands(10, 1000)
    rms = oc.psd_to_band_rms(f, np.full_like(f, s0), b)
    np.testing.assert_allclose(rms, np.sqrt(s0 * b.bandwidth_hz), rtol=1e-12)
    # a linear PSD integrates exactly too (piecewise-linear convention)
    lin = oc.psd_to_band_rms(f, 2e-6 * f, b)
    np.testing.assert_allclose(lin**2, 1e-6 * (b.upper_hz**2 - b.lower_hz**2), rtol=1e-10)


def test_band_rms_and_psd_are_mutual_inverses_on_band_flat_psds():
    b = oc.third_octave_bands(1, 500)
    rng = np.random.default_rng(1)
    rms = rng.uniform(0.1, 10.0, len(b))
    f = oc.band_grid_hz(b, points_per_band=8)
    assert np.all(np.diff(f) > 0)
    psd = oc.band_rms_to_psd(b, rms, f)
    # exact up to the 1e-9-wide edge cells (times the level ratio of neighbouring bands)
    np.testing.assert_allclose(oc.psd_to_band_rms(f, psd, b), rms, rtol=1e-5)
    # and the other way: band-flat in, same PSD back
    psd2 = oc.band_rms_to_psd(b, oc.psd_to_band_rms(f, psd, b), f)
    np.testing.assert_allclose(psd2, psd, rtol=1e-6)
    # on a coarse uniform grid the edges smear: still close
    fu = np.linspace(0.5, 600.0, 60000)
    pu = oc.band_rms_to_psd(b, rms, fu)
    np.testing.assert_allclose(oc.psd_to_band_rms(fu, pu, b)[10:], rms[10:], rtol=0.05)


def test_centre_conversion_is_exact_for_band_flat_acceleration_psd():
    b = oc.third_octave_bands(2, 200)
    a_rms = np.linspace(1e-3, 5e-3, len(b))
    f = oc.band_grid_hz(b, points_per_band=40)
    sa = oc.band_rms_to_psd(b, a_rms, f)
    v_exact = np.sqrt(oc.band_mean_square(f, sa, b, weight_power=-2))
    # the sample-by-sample route with trapezoids agrees to discretisation error
    v_trap = oc.psd_to_band_rms(f, oc.psd_acceleration_to_velocity(f, sa), b)
    np.testing.assert_allclose(v_trap, v_exact, rtol=1e-4)
    # closed form: v² = S (1/f_lo − 1/f_hi) / (2π)²  ⇒ v = a / (2π f_m)
    np.testing.assert_allclose(v_exact, oc.acceleration_to_velocity_band_rms(b, a_rms), rtol=1e-7)
    np.testing.assert_allclose(oc.velocity_to_acceleration_band_rms(
        b, oc.acceleration_to_velocity_band_rms(b, a_rms)), a_rms, rtol=1e-14)
    # for a band-flat *velocity* PSD the centre rule is off by the documented factor
    sv = oc.band_rms_to_psd(b, v_exact, f)
    a_int = np.sqrt(oc.band_mean_square(f, sv, b, weight_power=2))
    h = oc.HALF_BAND
    factor = (h**2 + 1 + h**-2) / 3
    np.testing.assert_allclose((a_int / a_rms) ** 2, factor, rtol=1e-7)


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        oc.psd_to_band_rms([1, 1, 2], [1, 1, 1], [1.0])
    with pytest.raises(ValueError):
        oc.third_octave_bands(10, 1)
    with pytest.raises(ValueError):
        oc.band_rms_to_psd([10, 12.5], [1.0], [10.0])
