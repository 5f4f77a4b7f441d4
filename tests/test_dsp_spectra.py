import numpy as np
import pytest

from dsp.spectra import (
    band_integral,
    cumulative_rms,
    interpolate_psd,
    rms_from_psd,
    welch_psd,
)


def test_welch_psd_of_a_sine_and_white_noise():
    fs = 1000.0
    t = np.arange(200_000) / fs
    x = 3.0 * np.sin(2 * np.pi * 50.0 * t)
    f, p = welch_psd(x, fs, nperseg=1000)
    assert abs(rms_from_psd(f, p) - 3.0 / np.sqrt(2)) < 1e-3  # Parseval
    assert f[np.argmax(p)] == 50.0
    w = np.random.default_rng(0).standard_normal(200_000)
    f, p = welch_psd(w, fs, nperseg=500)
    assert abs(np.median(p[5:-5]) * fs / 2 - 1) < 0.03  # one-sided: 2σ²/fs


def test_band_integral_closed_forms():
    f = np.linspace(0.0, 100.0, 11)  # coarse grid: edges fall inside segments
    psd = 2.0 + 0.5 * f  # linear → trapezoid is exact
    def exact(a, b):
        return 2.0 * (b - a) + 0.25 * (b**2 - a**2)
    assert band_integral(f, psd) == pytest.approx(exact(0, 100), rel=1e-14)
    assert band_integral(f, psd, 13.0, 47.5) == pytest.approx(exact(13.0, 47.5), rel=1e-14)
    assert rms_from_psd(f, psd, 13.0, 47.5) == pytest.approx(np.sqrt(exact(13.0, 47.5)))
    np.testing.assert_allclose(band_integral(f, np.vstack([psd, 2 * psd]), 5.0, 6.0),
                               [exact(5, 6), 2 * exact(5, 6)], rtol=1e-14)
    c = cumulative_rms(f, psd)
    np.testing.assert_allclose(c**2, exact(0.0, f), rtol=1e-13)
    with pytest.raises(ValueError):
        band_integral(f, psd, 50.0, 10.0)


def test_interpolate_psd_loglog_exact_for_power_laws():
    f_src = np.array([1.0, 10.0, 100.0, 1000.0])
    p_src = 1e-3 * f_src**-2.0
    f_dst = np.geomspace(1.0, 1000.0, 77)
    np.testing.assert_allclose(interpolate_psd(f_src, p_src, f_dst), 1e-3 * f_dst**-2.0,
                               rtol=1e-12)
    out = interpolate_psd(f_src, p_src, [0.5, 1.0, 1000.0, 1500.0])
    assert out[0] == 0 and out[-1] == 0 and out[1] == p_src[0] and out[2] == p_src[-1]
    # segments touching f = 0 or psd = 0 are linear
    np.testing.assert_allclose(interpolate_psd([0.0, 2.0, 4.0], [1.0, 3.0, 0.0],
                                               [1.0, 3.0]), [2.0, 1.5])


def test_welch_psd_and_cumulative_rms_are_scipys():
    """welch_psd equals scipy.signal.welch (1-D, 2-D along either axis, odd and even segment
    lengths, a window scipy makes); cumulative_rms is sqrt of scipy's cumulative_trapezoid bit
    for bit."""
    import scipy.integrate
    import scipy.signal as ss

    rng = np.random.default_rng(2)
    x = rng.standard_normal((3, 5000)) + 0.3
    for args, kw in (((x[0], 100.0), {"nperseg": 512}), ((x, 100.0), {"nperseg": 333}),
                     ((x.T, 100.0), {"nperseg": 256, "axis": 0}),
                     ((x[1], 50.0), {"nperseg": 300, "window": ("tukey", 0.25)})):
        f, p = welch_psd(*args, **kw)
        f_ref, p_ref = ss.welch(*args[:1], fs=args[1], **kw)
        np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(p, p_ref, rtol=1e-10, atol=0)
    f, p = welch_psd(x, 100.0, nperseg=512)
    ref = np.sqrt(np.maximum(scipy.integrate.cumulative_trapezoid(p, f, initial=0.0, axis=-1), 0))
    assert np.array_equal(cumulative_rms(f, p), ref)
