import subprocess
import sys

import numpy as np
import pytest
import scipy.signal as ss

from dsp.filters import (
    SosFilter,
    check_sos,
    lowpass_response,
    lowpass_sos,
    step_rise_time_10_90,
)


def _random_splits(rng, n, k):
    cuts = np.sort(rng.choice(np.arange(1, n), size=k, replace=False))
    return np.split(np.arange(n), cuts)


def test_dsp_imports_nothing_from_vmeter():
    code = ("import sys, dsp.filters, dsp.demod, dsp.blocks, dsp.generators, dsp.spectra, "
            "dsp.transmissibility; print(any(m.split('.')[0] == 'vmeter' for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_lowpass_sos_is_butterworth():
    # Closed form of the bilinear Butterworth, not the butter() call it wraps: poles
    # z = (1 + s/2fs)/(1 − s/2fs) of the prewarped analog poles s_k = Ω_c·e^{jπ(2k+N+1)/2N},
    # Ω_c = 2 fs tan(π fc/fs); all N zeros at z = −1; unit gain at DC.
    fc, order, fs = 5.0, 4, 1e4
    sos = lowpass_sos(fc, order, fs)
    assert sos.shape == (order // 2, 6)
    wc = 2 * fs * np.tan(np.pi * fc / fs)
    s_k = wc * np.exp(1j * np.pi * (2 * np.arange(order) + order + 1) / (2 * order))
    z_ref = (1 + s_k / (2 * fs)) / (1 - s_k / (2 * fs))
    poles = np.concatenate([np.roots(sec[3:]) for sec in sos])
    zeros = np.concatenate([np.roots(sec[:3]) for sec in sos])
    key = lambda z: (round(z.real, 9), round(z.imag, 9))  # noqa: E731
    np.testing.assert_allclose(sorted(poles, key=key), sorted(z_ref, key=key), rtol=0, atol=1e-9)
    np.testing.assert_allclose(zeros, -1.0, atol=1e-3)  # a 4-fold root: sqrt(eps)-accurate
    dc = np.prod([np.sum(sec[:3]) / np.sum(sec[3:]) for sec in sos])
    assert dc == pytest.approx(1.0, rel=1e-9)
    h = lowpass_response(np.array([5.0]), 5.0, 4, 1e4)
    assert abs(abs(h[0]) - 1 / np.sqrt(2)) < 1e-9  # −3 dB at the cut-off


def test_lowpass_response_matches_sosfreqz_and_is_hermitian():
    f = np.linspace(0, 50, 101)
    _, h_ref = ss.sosfreqz(ss.butter(3, 7.0, fs=2000.0, output="sos"), worN=f, fs=2000.0)
    h = lowpass_response(f, 7.0, 3, 2000.0)
    np.testing.assert_allclose(h, h_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lowpass_response(-f, 7.0, 3, 2000.0), np.conj(h_ref), atol=1e-15)
    # Butterworth magnitude, closed form of the bilinear design: 1/sqrt(1 + (tan(πf/fs)/tan(πfc/fs))^(2N))
    mag = 1 / np.sqrt(1 + (np.tan(np.pi * f / 2000.0) / np.tan(np.pi * 7.0 / 2000.0)) ** 6)
    np.testing.assert_allclose(np.abs(h), mag, rtol=1e-9)


@pytest.mark.parametrize("bad", [dict(cutoff_hz=0), dict(cutoff_hz=6000.0), dict(order=0),
                                 dict(fs_hz=-1.0)])
def test_lowpass_sos_rejects_bad_input(bad):
    kw = dict(cutoff_hz=5.0, order=4, fs_hz=1e4) | bad
    with pytest.raises(ValueError):
        lowpass_sos(**kw)


def test_sosfilter_matches_scipy_and_is_chunk_invariant():
    rng = np.random.default_rng(1)
    sos = ss.butter(6, [30.0, 300.0], btype="band", fs=5000.0, output="sos")
    x = rng.standard_normal((20_000, 3))
    ref = ss.sosfilt(sos, x, axis=0)
    f = SosFilter(sos, n_channels=3)
    y = f.process(x)
    assert np.max(np.abs(y - ref)) <= 1e-12 * np.max(np.abs(ref))
    for _trial in range(5):
        f.reset()
        parts = [f.process(x[idx]) for idx in _random_splits(rng, x.shape[0], 17)]
        assert np.array_equal(np.concatenate(parts), y)  # bit-identical
    f.reset()
    assert np.array_equal(np.concatenate([f.process(x[:1]), f.process(x[1:1]),
                                          f.process(x[1:])]), y)


def test_sosfilter_one_channel_and_a0_normalisation():
    b, a = ss.butter(2, 0.1)
    sos = np.hstack([2 * b, 2 * a])[None, :]  # a0 = 2
    x = np.random.default_rng(0).standard_normal(500)
    y = SosFilter(sos).process(x)
    np.testing.assert_allclose(y, ss.lfilter(b, a, x), rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError):
        SosFilter(sos, n_channels=2).process(x)
    with pytest.raises(ValueError):
        check_sos(np.ones((2, 5)))


def test_step_rise_time_first_order_closed_form():
    alpha = 0.01
    sos = np.array([[alpha, 0, 0, 1, -(1 - alpha), 0]])
    fs = 1000.0
    # y_k = 1 − (1−α)^(k+1): 10–90 % in ln(9)/(−ln(1−α)) samples
    expected = np.log(9) / (-np.log1p(-alpha)) / fs
    assert abs(step_rise_time_10_90(sos, fs) - expected) < 0.2 / fs


def test_step_rise_time_butterworth_scales_with_cutoff():
    # at fc << fs the digital design behaves like the analog one: rise time ∝ 1/fc, and equal to
    # the analog 4th-order Butterworth's (simulated independently with scipy.signal.step).
    t5 = step_rise_time_10_90(lowpass_sos(5.0, 4, 1e4), 1e4)
    t10 = step_rise_time_10_90(lowpass_sos(10.0, 4, 1e4), 1e4)
    assert abs(t5 / t10 - 2.0) < 1e-2
    b, a = ss.butter(4, 2 * np.pi * 5.0, analog=True)
    t = np.linspace(0, 1.0, 200_001)
    _, y = ss.step((b, a), T=t)
    analog = t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]
    assert abs(t5 - analog) < 1e-3 * analog + 2e-4


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6, 8])
@pytest.mark.parametrize("cutoff_hz,fs_hz", [(5.0, 1e4), (40.0, 1000.0), (0.3, 2000.0)])
def test_lowpass_sos_equals_scipy_butter(order, cutoff_hz, fs_hz):
    """dsp's own Butterworth design (numpy only) against scipy.signal.butter: the same
    sections, and the same response."""
    sos = lowpass_sos(cutoff_hz, order, fs_hz)
    ref = ss.butter(order, cutoff_hz, fs=fs_hz, output="sos")
    np.testing.assert_allclose(sos, ref, rtol=1e-12, atol=1e-300)
    f = np.linspace(0, fs_hz / 2, 257)
    _, h = ss.sosfreqz(sos, worN=f, fs=fs_hz)
    _, h_ref = ss.sosfreqz(ref, worN=f, fs=fs_hz)
    # (a narrow low-pass amplifies coefficient rounding near DC: 1e-13 → ~1e-10)
    np.testing.assert_allclose(h, h_ref, rtol=1e-8, atol=1e-13)


def test_sos_response_and_dc_group_delay_match_scipy():
    """The numpy response of any sections (an elliptic band-pass, odd order) equals scipy's
    sosfreqz, conjugate at negative frequencies; the DC group delay of the meter's low-pass
    equals the Butterworth closed form."""
    from dsp.filters import sos_response
    from dsp.transmissibility import dc_group_delay_s

    sos = ss.ellip(5, 0.5, 60, [40.0, 90.0], btype="bandpass", fs=1000.0, output="sos")
    f = np.linspace(0, 500, 401)
    _, h_ref = ss.sosfreqz(sos, worN=f, fs=1000.0)
    np.testing.assert_allclose(sos_response(sos, f, 1000.0), h_ref, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(sos_response(sos, -f, 1000.0), np.conj(h_ref), rtol=1e-10,
                               atol=1e-13)
    for order, fc, fs in ((4, 5.0, 10_000.0), (3, 7.0, 2000.0)):
        sos = lowpass_sos(fc, order, fs)
        # closed form: the analog prototype's DC group delay Σ_k −Re p_k/|p_k|² with its
        # poles on the circle of the pre-warped cut-off (the bilinear map keeps it at DC)
        wc = 2 * fs * np.tan(np.pi * fc / fs)
        tau = np.sum(np.sin((2 * np.arange(1, order + 1) - 1) * np.pi / (2 * order))) / wc
        assert dc_group_delay_s(sos, fs) == pytest.approx(tau, rel=1e-5)
