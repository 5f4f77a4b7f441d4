"""Streaming accumulators against the one-shot scipy/numpy functions on the concatenated signal."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from dsp.accumulate import RunningMoments, StreamingWelch
from dsp.generators import ExpSweep
from dsp.spectra import cumulative_rms
from dsp.transmissibility import AnalyticSampler, WindowMoments, hilbert_fir, sweep_transmissibility


def _splits(n, rng, k=12):
    cuts = np.sort(rng.choice(np.arange(1, n), size=k, replace=False))
    return np.split(np.arange(n), cuts)


@pytest.mark.parametrize("nperseg", [256, 1000, 1023])
def test_streaming_welch_equals_scipy_welch(nperseg):
    rng = np.random.default_rng(nperseg)
    x = rng.standard_normal((3, 20_011)) + np.array([[0.5], [-2.0], [0.0]])
    w = StreamingWelch(2000.0, nperseg, n_channels=3)
    for idx in _splits(x.shape[1], rng):
        w.update(x[:, idx])
    f, p = w.psd()
    f_ref, p_ref = ss.welch(x, fs=2000.0, nperseg=nperseg, axis=-1)
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p, p_ref, rtol=1e-10, atol=0)
    fc, c = w.cumulative_rms()
    np.testing.assert_allclose(c, cumulative_rms(f_ref, p_ref), rtol=1e-10)
    # Parseval: the cumulative RMS ends near the (detrended) RMS of each channel
    np.testing.assert_allclose(c[:, -1], np.std(x, axis=1), rtol=0.05)


def test_streaming_welch_one_dimensional_and_short():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(5000)
    w = StreamingWelch(100.0, 512)
    for idx in _splits(x.size, rng, 40):  # blocks shorter than a segment
        w.update(x[idx])
    f, p = w.psd()
    assert p.ndim == 1
    np.testing.assert_allclose(p, ss.welch(x, fs=100.0, nperseg=512)[1], rtol=1e-10)
    short = StreamingWelch(100.0, 512)  # shorter than nperseg: scipy's nperseg = len(x)
    short.update(x[:100])
    short.update(x[100:300])
    with pytest.warns(UserWarning):
        ref = ss.welch(x[:300], fs=100.0, nperseg=512)[1]
    np.testing.assert_allclose(short.psd()[1], ref, rtol=1e-10)


def test_streaming_csd_two_sided_complex_equals_scipy():
    rng = np.random.default_rng(2)
    u = rng.standard_normal(8000) + 1j * rng.standard_normal(8000)
    z = 0.3 * np.roll(u, 3) + 0.1 * (rng.standard_normal(8000) + 1j * rng.standard_normal(8000))
    w = StreamingWelch(100.0, 256, n_channels=2, cross=[(0, 1)], onesided=False)
    both = np.stack([u, z])
    for idx in _splits(8000, rng):
        w.update(both[:, idx])
    kw = dict(fs=100.0, nperseg=256, return_onesided=False)
    f, p = w.psd()
    np.testing.assert_allclose(p[0], ss.welch(u, **kw)[1].real, rtol=1e-10)
    np.testing.assert_allclose(w.csd(0, 1)[1], ss.csd(u, z, **kw)[1], rtol=1e-10)
    with pytest.raises(ValueError, match="complex"):
        StreamingWelch(100.0, 256).update(u)


def test_running_moments_equal_numpy():
    rng = np.random.default_rng(3)
    x = 1e6 + rng.standard_normal((50_000, 2))  # a large mean: naive Σx² would lose digits
    m = RunningMoments(2)
    for idx in _splits(x.shape[0], rng):
        m.update(x[idx])
    np.testing.assert_allclose(m.mean, x.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(m.std, x.std(axis=0), rtol=1e-9)
    np.testing.assert_allclose(m.rms, np.sqrt(np.mean(x**2, axis=0)), rtol=1e-12)
    one = RunningMoments()
    one.update(x[:10, 0])
    assert one.std == pytest.approx(np.std(x[:10, 0]), rel=1e-9)


def test_analytic_sampler_equals_scipy_hilbert_at_the_instants():
    """The streaming FIR Hilbert, evaluated at every 20th sample (a decimated output), against
    scipy.signal.hilbert of the whole sweep, away from the record's ends."""
    fs = 2000.0
    x = ExpSweep(30.0, 300.0, 40.0, 1.0, fs).generate(int(40 * fs))
    ref = ss.hilbert(x)
    smp = AnalyticSampler(fs, 20.0, first=-37, step=20)
    rng = np.random.default_rng(4)
    parts = [smp.update(x[idx]) for idx in _splits(x.size, rng, 30)]
    n_out = (x.size + 37) // 20
    u = np.concatenate(parts + [smp.finish(n_out)])
    assert u.size == n_out
    k = -37 + 20 * np.arange(n_out)
    mid = (k > 3000) & (k < x.size - 3000)
    assert np.max(np.abs(u[mid] - ref[k[mid]])) < 2e-3
    np.testing.assert_array_equal(u[mid].real, x[k[mid]])
    h = hilbert_fir(fs, 20.0)
    _, resp = ss.freqz(h, worN=[20.0, 100.0, 980.0], fs=fs)
    np.testing.assert_allclose(np.abs(resp), 1.0, atol=2e-3)


def test_window_moments_ratio_equals_sweep_transmissibility():
    fs, D = 2000.0, 20
    sw = ExpSweep(10.0, 200.0, 60.0, 1.0, fs)
    x = sw.generate(sw.n_samples)
    sos = ss.butter(2, [40.0, 60.0], btype="band", fs=fs, output="sos")
    y = ss.sosfilt(sos, x)[D - 1::D]
    wm = WindowMoments(fs, 0.5, (D - 1) / fs)  # windows start with the output (t0_y > 0)
    rng = np.random.default_rng(5)
    for idx in _splits(x.size, rng):
        wm.update(x[idx])
    got = wm.ratio(y, fs / D, (D - 1) / fs, sw.instantaneous_frequency)
    ref = sweep_transmissibility(x, fs, y, fs / D, sw.instantaneous_frequency,
                                 t0_y_s=(D - 1) / fs, window_s=0.5)
    np.testing.assert_allclose(got.t_s, ref.t_s, rtol=1e-12)
    np.testing.assert_allclose(got.rms_in, ref.rms_in, rtol=1e-9)
    np.testing.assert_allclose(got.magnitude, ref.magnitude, rtol=1e-9)


@pytest.mark.parametrize("up,down", [(5, 1), (1, 5), (3, 2), (160, 147)])
def test_streaming_resampler_equals_resample_poly(up, down):
    from dsp.resample import StreamingResampler

    rng = np.random.default_rng(up * 1000 + down)
    x = rng.standard_normal((7001, 2))
    r = StreamingResampler(up, down, n_channels=2)
    parts = [r.update(x[idx]) for idx in _splits(x.shape[0], rng, 25)]
    y = np.concatenate(parts + [r.finish()])
    ref = ss.resample_poly(x, up, down, axis=0)
    assert y.shape == ref.shape
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12)
