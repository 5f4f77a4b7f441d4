import numpy as np
import pytest
import scipy.signal as ss

from dsp.generators import BandlimitedWhiteNoise, ExpSweep, Multisine, PsdNoise, crest_factor
from dsp.spectra import welch_psd

FS = 2000.0


def _split_equal(gen, n, seed=0):
    whole = gen.generate(n)
    gen.reset()
    rng = np.random.default_rng(seed)
    cuts = np.sort(rng.choice(np.arange(1, n), size=9, replace=False))
    parts = [gen.generate(j - i) for i, j in zip(np.r_[0, cuts], np.r_[cuts, n])]
    parts.append(gen.generate(0))
    return np.array_equal(np.concatenate(parts), whole), whole


def _smoothed_db(x, fs, target_fn, nperseg=1024, group=4):
    f, p = welch_psd(x, fs, nperseg=nperseg)
    m = (f.size // group) * group
    fg = f[:m].reshape(-1, group).mean(axis=1)
    pg = p[:m].reshape(-1, group).mean(axis=1)
    tg = target_fn(f[:m]).reshape(-1, group).mean(axis=1)
    return fg, 10 * np.log10(pg / tg)


@pytest.mark.parametrize("method", ["spectral", "fir"])
def test_bandlimited_white_noise_psd_rms_and_splits(method):
    g = BandlimitedWhiteNoise(20.0, 400.0, 0.149, FS, seed=7, method=method)
    same, x = _split_equal(g, 100_003)
    assert same
    level = 0.149**2 / 380.0
    x = np.concatenate([x, g.generate(500_000)])
    assert abs(np.std(x) / 0.149 - 1) < 0.02
    fg, db = _smoothed_db(x, FS, lambda f: np.full_like(f, level))
    inband = (fg > 30) & (fg < 390)
    assert np.max(np.abs(db[inband])) < 1.0
    outband = (fg < 10) | (fg > 420)
    assert np.max(db[outband]) < -20.0
    # same seed → same noise; other seed → other noise
    g2 = BandlimitedWhiteNoise(20.0, 400.0, 0.149, FS, seed=7, method=method)
    g3 = BandlimitedWhiteNoise(20.0, 400.0, 0.149, FS, seed=8, method=method)
    assert np.array_equal(g2.generate(1000), x[:1000])
    assert not np.allclose(g3.generate(1000), x[:1000])


@pytest.mark.parametrize("method", ["spectral", "fir"])
def test_psd_noise_follows_a_sloped_psd(method):
    # VC-like spectrum: flat 5–50 Hz, then −20 dB/decade to 500 Hz, given on a sparse log grid
    f_pts = np.array([5.0, 50.0, 500.0])
    p_pts = np.array([1e-4, 1e-4, 1e-6])
    g = PsdNoise(f_pts, p_pts, FS, seed=3, method=method)
    same, x = _split_equal(g, 50_000, seed=1)
    assert same
    x = np.concatenate([x, g.generate(650_000)])

    def target(f):
        out = np.where((f >= 5) & (f <= 50), 1e-4, 0.0)
        hi = (f > 50) & (f <= 500)
        return np.where(hi, 1e-4 * (np.maximum(f, 1.0) / 50.0) ** -2, out)

    fg, db = _smoothed_db(x, FS, lambda f: np.maximum(target(f), 1e-30), nperseg=2048, group=4)
    band = (fg > 8) & (fg < 480)
    assert np.max(np.abs(db[band])) < 1.0
    expected_rms = np.sqrt(1e-4 * 45 + 1e-4 * 50 * (1 - 50 / 500))
    assert abs(np.std(x) / expected_rms - 1) < 0.03
    assert abs(g.rms / expected_rms - 1) < 0.01


def test_spectral_noise_is_gaussian_with_the_right_variance_in_the_crossfades():
    """Every sample has the target variance (also inside the cross-fades) and is Gaussian:
    checked over many independent blocks at fixed positions of the block cycle."""
    g = PsdNoise(np.array([20.0, 400.0]), np.full(2, 1e-3), FS, seed=11, nfft=1024)
    hop = g.nfft - g.nfft // 8
    x = g.generate(hop * 4000).reshape(4000, hop)
    var = np.var(x, axis=0)  # per position in the block cycle, 4000 realisations each
    assert np.max(np.abs(var / g.rms**2 - 1)) < 5 * np.sqrt(2 / 4000) + 0.02
    z = x[:, :64].ravel() / g.rms  # the cross-fade region
    assert abs(np.mean(z**4) - 3) < 0.1  # Gaussian kurtosis


def test_interpolator_kernel_equals_scipy_upfirdn():
    """The polyphase kernel against scipy.signal.upfirdn of the same prototype FIR (zeros
    stuffed, then filtered: an independent implementation), for several factors."""
    import scipy.signal as ss

    from dsp import _kernels
    from dsp.generators import _interpolator_taps

    rng = np.random.default_rng(4)
    for r in (2, 4, 8, 16):
        taps = _interpolator_taps(r)
        t_len = taps.shape[1]
        h = taps[:, ::-1].T.reshape(-1)  # the prototype, in order
        assert abs(h.sum() - r) < 1e-12 and np.allclose(h, h[::-1])  # DC gain r, linear phase
        x = rng.standard_normal(300)
        m = x.size - t_len + 1
        out = np.empty(m * r)
        _kernels.interpolate_fill(x, taps, out)
        ref = ss.upfirdn(h, x, up=r)[r * (t_len - 1):r * (t_len - 1) + m * r]
        assert np.max(np.abs(out - ref)) < 1e-12, r


def test_band_limited_psd_is_drawn_at_a_lower_rate_and_interpolated():
    """A PSD that ends at 500 Hz is drawn at fs/8 and interpolated at 10 kHz: Welch (scipy)
    within ±1 dB of the target in the band, the interpolator's images > 90 dB down, the
    variance as predicted, any split the same bits; a PSD up to 2 kHz gives r = 2, one up to
    fs/2 or a given block length the full-rate blocks."""
    import scipy.signal as ss

    fs = 10_000.0
    level = 0.149**2 / 490.0
    g = PsdNoise(np.array([10.0, 500.0]), np.full(2, level), fs, seed=5)
    assert g.interpolation == 8
    same, x = _split_equal(g, 40_000, seed=2)
    assert same
    x = np.concatenate([x, g.generate(1_160_000)])  # 120 s
    f, p = ss.welch(x, fs, nperseg=4096)
    band = (f > 20) & (f < 480)
    err = 10 * np.log10(p[band] / level)
    assert np.max(np.abs(err)) < 1.0, np.max(np.abs(err))
    images = f > 760  # the first image of 10-500 Hz at fs/8 starts at 1250 - 500 Hz
    assert 10 * np.log10(np.max(p[images]) / level) < -90
    assert abs(np.std(x) / g.rms - 1) < 0.02
    assert abs(g.rms / 0.149 - 1) < 0.01
    assert PsdNoise(np.array([10.0, 2000.0]), np.ones(2), fs).interpolation == 2
    assert PsdNoise(np.array([10.0, 4900.0]), np.ones(2), fs).interpolation == 1
    assert PsdNoise(np.array([10.0, 500.0]), np.ones(2), fs, nfft=32768).interpolation == 1


def test_psd_noise_rejects_bad_input():
    with pytest.raises(ValueError):
        PsdNoise([1, 2], [1, -1], FS)
    with pytest.raises(ValueError):
        PsdNoise([1500, 2000], [1, 1], FS)  # nothing below fs/2
    with pytest.raises(ValueError):
        BandlimitedWhiteNoise(100, 50, 1.0, FS)


def test_multisine_rms_crest_flatness_and_splits():
    m = Multisine(10.0, 500.0, 0.149, FS, seed=2, df_hz=0.5)
    per = m.period
    assert per.size == 4000
    assert abs(np.sqrt(np.mean(per**2)) - 0.149) < 1e-12
    assert crest_factor(per) < 2.5
    spec = np.abs(np.fft.rfft(per)) * 2 / per.size
    k = np.round(m.freqs_hz / m.df_hz).astype(int)
    np.testing.assert_allclose(spec[k], spec[k].mean(), rtol=1e-9)  # flat tones
    others = np.setdiff1d(np.arange(spec.size), k)
    assert np.max(spec[others]) < 1e-12
    same, x = _split_equal(m, 10_001)
    assert same
    np.testing.assert_array_equal(x[4000:8000], per)  # periodic
    # random start without the crest-factor iterations is worse (Gaussian-like)
    assert crest_factor(Multisine(10, 500, 1.0, FS, seed=2, df_hz=0.5,
                                  crest_iterations=0).period) > 3.0


def test_multisine_shaped_by_psd():
    psd = (np.array([10.0, 100.0]), np.array([1.0, 0.01]))  # −20 dB/decade in power
    m = Multisine(10.0, 100.0, 1.0, FS, seed=0, df_hz=1.0, psd=psd)
    a = m.amplitudes
    np.testing.assert_allclose(a[-1] / a[0], 0.1, rtol=1e-9)  # amplitude ∝ sqrt(psd)
    assert abs(np.sqrt(np.mean(m.period**2)) - 1.0) < 1e-12


def test_exp_sweep_follows_eq15():
    f1, f2, T = 10.0, 200.0, 20.0
    s = ExpSweep(f1, f2, T, 2.0, FS)
    same, x = _split_equal(s, s.n_samples + 500)
    assert same
    assert np.all(x[s.n_samples:] == 0.0) and np.max(np.abs(x)) <= 2.0
    t = np.arange(s.n_samples) / FS
    # instantaneous frequency from the analytic signal
    z = ss.hilbert(x[: s.n_samples])
    f_inst = np.diff(np.unwrap(np.angle(z))) * FS / (2 * np.pi)
    tm = t[:-1] + 0.5 / FS
    keep = (tm > 1.0) & (tm < T - 1.0)
    expected = f1 * (f2 / f1) ** (tm / T)
    assert np.max(np.abs(f_inst[keep] / expected[keep] - 1)) < 0.01
    # and from upward zero crossings (independent of the Hilbert transform)
    up = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    tz = (up - x[up] / (x[up + 1] - x[up])) / FS
    fz = 1 / np.diff(tz)
    tc = 0.5 * (tz[1:] + tz[:-1])
    np.testing.assert_allclose(fz, s.instantaneous_frequency(tc), rtol=2e-3)
    np.testing.assert_allclose(s.time_of_frequency(s.instantaneous_frequency(7.3)), 7.3)
    # dφ/dt = 2π f
    h = 1e-6
    np.testing.assert_allclose((s.phase(5 + h) - s.phase(5 - h)) / (2 * h),
                               2 * np.pi * s.instantaneous_frequency(5.0), rtol=1e-6)
