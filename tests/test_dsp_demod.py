import numpy as np
import pytest

from dsp import _kernels
from dsp.blocks import Nco
from dsp.demod import PhaseDemodulator, reference_chain

FS = 10_000.0


def _signals(n, seed=0, f_hz=88.0, phi=0.3):
    rng = np.random.default_rng(seed)
    theta = Nco(FS, 1.0).advance(f_hz, n)
    a = 70e-6 * np.cos(theta + phi) + 1e-7 * rng.standard_normal(n)
    b = 0.2e-6 * np.cos(theta + phi + 0.5 * np.pi) + 1e-7 * rng.standard_normal(n)
    return a, b, theta


def test_sincos_kernel_accuracy():
    rng = np.random.default_rng(3)
    for lo, hi, tol in ((0.0, 2 * np.pi, 3e-16), (-1e4, 1e4, 2e-15)):
        th = rng.uniform(lo, hi, 100_003)
        s, c = np.empty_like(th), np.empty_like(th)
        _kernels.sincos_array(th, s, c)
        assert np.max(np.abs(s - np.sin(th))) <= tol
        assert np.max(np.abs(c - np.cos(th))) <= tol
    th = np.array([0.0, np.pi / 4, np.pi / 2, np.pi, 1.5 * np.pi, -np.pi / 2])
    s, c = np.empty_like(th), np.empty_like(th)
    _kernels.sincos_array(th, s, c)
    np.testing.assert_allclose(s, np.sin(th), atol=1e-16)
    np.testing.assert_allclose(c, np.cos(th), atol=1e-16)


@pytest.mark.parametrize("decimation,order", [(100, 4), (1, 4), (37, 3), (250, 6)])
def test_matches_reference_chain(decimation, order):
    a, b, theta = _signals(60_000)
    d = PhaseDemodulator(FS, cutoff_hz=5.0, order=order, decimation=decimation)
    got = d.process(a, b, theta)
    ref = reference_chain(a, b, theta, FS, 5.0, order, decimation)
    assert len(got) == len(ref) == 60_000 // decimation
    scale = np.max(np.abs(ref.a))
    assert np.max(np.abs(got.a - ref.a)) <= 1e-9 * scale
    assert np.max(np.abs(got.b - ref.b)) <= 1e-9 * scale
    k = slice(len(ref) // 2, None)  # Δφ after settling (early A is ≈ 0)
    np.testing.assert_allclose(got.dphi[k], ref.dphi[k], rtol=1e-9, atol=1e-12)


def test_any_split_is_bit_identical():
    a, b, theta = _signals(30_011, seed=4)
    d = PhaseDemodulator(FS, decimation=100)
    whole = d.process(a, b, theta)
    rng = np.random.default_rng(5)
    for trial in range(6):
        d.reset()
        cuts = np.sort(rng.choice(np.arange(1, a.size), size=int(rng.integers(1, 40)),
                                  replace=False))
        if trial == 0:
            cuts = np.arange(1, a.size)[::97]  # many short chunks, most with no output
        outs = [d.process(a[i:j], b[i:j], theta[i:j])
                for i, j in zip(np.r_[0, cuts], np.r_[cuts, a.size])]
        for field in ("a", "b", "dphi"):
            assert np.array_equal(np.concatenate([getattr(o, field) for o in outs]),
                                  getattr(whole, field))
    assert d.n_in == a.size


def test_output_instants_count_across_chunks():
    d = PhaseDemodulator(FS, decimation=10)
    n_out = [len(d.process(np.ones(n), np.ones(n), np.zeros(n))) for n in (3, 6, 1, 25, 5)]
    # outputs after overall input samples 9, 19, 29, 39: chunk ends at 3, 9, 10, 35, 40
    assert n_out == [0, 0, 1, 2, 1]
    with pytest.raises(ValueError):
        d.process(np.ones(3), np.ones(4), np.zeros(3))


@pytest.mark.parametrize("phi", [0.0, 1.0, -2.5])
def test_phasors_and_eq11_on_synthetic_signals(phi):
    # a = A·cos(θ+φ) → A·e^{iφ};  b = ε·cos(θ+φ+π/2) = −ε·sin(θ+φ) → B/A = iε/A → Δφ = 2ε/A
    n = int(4 * FS)
    theta = Nco(FS).advance(88.0, n)
    A, eps = 70e-6, 0.35e-6
    a = A * np.cos(theta + phi)
    b = -eps * np.sin(theta + phi)
    r = PhaseDemodulator(FS, 5.0, 4, 100).process(a, b, theta)
    k = slice(int(1.5 * FS / 100), None)  # after the 5 Hz low-pass has settled
    np.testing.assert_allclose(r.a[k], A * np.exp(1j * phi), rtol=1e-5)
    np.testing.assert_allclose(r.b[k], 1j * eps * np.exp(1j * phi), rtol=1e-5)
    np.testing.assert_allclose(r.dphi[k], 2 * eps / A, rtol=1e-5)
    # and b = +ε·sin(θ) gives the opposite sign with this mixing convention
    r2 = PhaseDemodulator(FS).process(a, -b, theta)
    np.testing.assert_allclose(r2.dphi[k], -2 * eps / A, rtol=1e-5)


def test_disturbance_near_carrier_is_attenuated_by_the_lowpass():
    # a tone at f3 + 20 Hz in b maps to 20 Hz after mixing: |H(20 Hz)| of the 5 Hz 4th order LPF
    from dsp.filters import lowpass_response

    n = int(6 * FS)
    theta = Nco(FS).advance(88.0, n)
    t = np.arange(n) / FS
    a = np.cos(theta)
    b = 1e-3 * np.cos(2 * np.pi * 108.0 * t)
    r = PhaseDemodulator(FS, decimation=10).process(a, b, theta)
    k = slice(int(2 * FS / 10), None)
    amp = np.sqrt(2) * np.std(r.b[k].real)  # the phasor rotates at 20 Hz
    expected = 1e-3 * abs(lowpass_response(20.0, 5.0, 4, FS))
    assert abs(amp / expected - 1) < 0.02


def test_sos_state_space_is_the_cascade():
    """The state space of the SOS cascade (state = the sections' DF-II-transposed state)
    reproduces scipy.signal.sosfilt sample by sample, final state included."""
    import scipy.signal as ss

    from dsp.demod import sos_state_space
    from dsp.filters import lowpass_sos

    sos = lowpass_sos(50.0, 5, 1000.0)
    A, B, C, D = sos_state_space(sos)
    x = np.random.default_rng(1).standard_normal(500)
    y_ref, zf = ss.sosfilt(sos, x, zi=np.zeros((sos.shape[0], 2)))
    s = np.zeros(A.shape[0])
    y = np.empty_like(x)
    for k, v in enumerate(x):
        y[k] = C @ s + D * v
        s = A @ s + B * v
    np.testing.assert_allclose(y, y_ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(s, zf.ravel(), rtol=1e-10, atol=1e-14)
