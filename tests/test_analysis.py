"""Frequency-domain analysis (Eq 11–16) against direct solves, scipy, and the paper (Fig 6, Table 1)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from dsp.filters import lowpass_response
from vmeter.frequency import transfer as an
from vmeter.paper import TABLE1 as PAPER_TABLE1

#: Table 1 of the paper: disturbance RMS (m/s²) and the model's σ_Δφ (mrad) of the flat
#: experiments 3–5 (1–2 were not flat; see vmeter.experiments.disturbances).
TABLE1 = [(r.disturbance_rms_m_s2, r.model_rad * 1e3) for r in PAPER_TABLE1[2:]]




def _direct(ss, f_hz):
    """C (jωI − A)⁻¹ B by a dense solve per frequency: slow, obviously right."""
    eye = np.eye(ss.A.shape[0])
    return np.array([ss.C @ np.linalg.solve(2j * np.pi * f * eye - ss.A, ss.B) for f in f_hz])


def test_frequency_response_matches_direct_solve(water):
    phi = 2e-4
    f = np.array([5.0, 30.0, 41.9, 82.8, 88.0, 150.0, 197.0, 400.0, 900.0])
    h = an.frequency_response(water, f, phi)
    ref = _direct(water.state_space(phi), f)
    assert h.shape == (f.size, 4, 7)
    # per output × input pair, relative to its own size (pairs that vanish by symmetry are
    # round-off on both sides and are compared against the output's scale instead)
    scale = np.abs(ref).max(axis=0, keepdims=True)
    floor = 1e-6 * np.abs(ref).max(axis=(0, 2), keepdims=True)
    err = np.abs(h - ref) / np.maximum(scale, floor)
    assert err.max() < 1e-9
    single = an.frequency_response(water, f, phi, output="y_cor", input="ay")
    np.testing.assert_allclose(single, h[:, 1, 2], rtol=1e-12)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_frequency_response_matches_scipy_signal(water):
    """scipy.signal.freqresp of the same SISO state space on the Coriolis path M_act → y_cor.

    freqresp goes through a transfer function, itself good to ~1e-9 only below ~150 Hz here
    (pole–zero near-cancellations make higher frequencies and other paths worse).
    """
    phi = 1e-4
    ss = water.state_space(phi)
    w = 2 * np.pi * np.array([10.0, 30.0, 42.0, 60.0, 82.8, 120.0])
    sys = scipy.signal.StateSpace(ss.A, ss.B[:, :1], ss.C[1:2], ss.D[1:2, :1])
    _, ref = scipy.signal.freqresp(sys, w=w)
    h = an.frequency_response(water, w / (2 * np.pi), phi, output="y_cor", input="M_act")
    np.testing.assert_allclose(h, ref, rtol=1e-7)


def test_coriolis_response_in_quadrature_at_resonance(water):
    """§3.1: the flow-induced mode is 90° out of phase with the actuation mode."""
    phi = 1e-5
    f3 = an.actuation_frequency_hz(water, phi)
    h = an.frequency_response(water, f3, phi)[0]
    assert np.degrees(np.angle(h[0, 0])) == pytest.approx(-90.0, abs=1e-6)  # drive-loop lock
    dphase = np.degrees(np.angle(h[1, 0] / h[0, 0]))
    assert abs(abs(dphase) - 90.0) < 1.0  # measured 0.40°
    assert f3 == pytest.approx(water.f_act_hz, rel=1e-3)


def test_sensitivity_constant_over_the_flow_range(water):
    """S (Eq 12) is one number from 1e-6 to 1e-3 kg/s (0.1 %); zero flow gives zero Δφ."""
    flows = np.geomspace(1e-6, 1e-3, 7)
    s = np.array([an.sensitivity(water, q) for q in flows])
    assert np.ptp(s) / s.mean() < 1e-3
    assert s.mean() > 0
    assert an.sensitivity(water) == pytest.approx(s.mean(), rel=1e-3)
    assert an.dphi_at(water, an.actuation_frequency_hz(water), 0.0) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError):
        an.sensitivity(water, 0.0)
    # Δφ changes sign with the flow direction
    assert an.sensitivity(water, -1e-5) == pytest.approx(s[1], rel=1e-3)


def _peaks(f, mag):
    i, _ = scipy.signal.find_peaks(mag)
    order = np.argsort(mag[i])[::-1]
    return f[i][order], mag[i][order]


def test_fig6_transmissibility_peaks_and_demodulation(air):
    f = np.geomspace(10.0, 500.0, 6000)
    t = np.abs(an.transmissibility(air, f, "ay", demod=False))
    fp, _ = _peaks(f, t)
    # resonances at the Coriolis modes (42, 210 Hz) dominate; none at the actuation mode
    np.testing.assert_allclose(np.sort(fp[:2]), [42.0, 210.0], rtol=0.01)
    assert not np.any(np.abs(fp - 88.0) < 3.0)
    # with the demodulator only 88 ± 5 Hz passes: its maximum sits there, 210 Hz is gone ...
    tdm = np.abs(an.transmissibility(air, f, "ay", demod=True))
    f3 = an.actuation_frequency_hz(air)
    assert abs(f[np.argmax(tdm)] - f3) < 5.0
    td = lambda x: np.abs(an.transmissibility(air, [x], "ay", demod=True))[0]  # noqa: E731
    assert 20 * np.log10(td(210.0) / td(f3)) < -40.0
    # ... and the 42 Hz resonance survives only as a small peak (the measured sweep of Fig 8
    # shows it too): 50 dB of resonance against the low-pass's 4th-order roll-off at 46 Hz
    fp_d, _ = _peaks(f, tdm)
    assert np.any(np.abs(fp_d - 42.0) < 0.5)
    assert 20 * np.log10(td(42.0) / td(f3)) < -20.0
    lpf = lowpass_response([42.0 - f3], 5.0, 4, 10_000.0)[0]
    assert td(42.0) == pytest.approx(abs(lpf) * np.abs(an.transmissibility(air, [42.0], demod=False))[0], rel=1e-9)
    # inside the pass band the demodulator hardly changes it (4th-order Butterworth, 5 Hz)
    assert td(f3 + 1.0) == pytest.approx(np.abs(an.transmissibility(air, [f3 + 1.0], demod=False))[0], rel=1e-3)
    assert td(f3 + 5.0) == pytest.approx(
        np.abs(an.transmissibility(air, [f3 + 5.0], demod=False))[0] / np.sqrt(2), rel=0.02
    )


def test_lowpass_response_is_a_digital_butterworth():
    """|H|² = 1/(1 + (tan(πf/fs)/tan(πf_c/fs))^2N) for the bilinear Butterworth; H(−f) = H(f)*."""
    fs, fc, order = 10_000.0, 5.0, 4
    f = np.array([-7.0, -1.0, 0.0, 2.0, 5.0, 20.0, 46.0])
    h = lowpass_response(f, fc, order, fs)
    ref = 1 / np.sqrt(1 + (np.tan(np.pi * np.abs(f) / fs) / np.tan(np.pi * fc / fs)) ** (2 * order))
    np.testing.assert_allclose(np.abs(h), ref, rtol=1e-9)
    np.testing.assert_allclose(h[[0, 1]], np.conj(lowpass_response([7.0, 1.0], fc, order, fs)), rtol=1e-12)


@pytest.mark.parametrize("rms, paper_mrad", TABLE1)
def test_table1_sigma_dphi_within_30_percent(air, rms, paper_mrad):
    f, psd = an.flat_psd(rms)
    sigma_mrad = 1e3 * an.sigma_dphi(air, f, psd)
    assert sigma_mrad == pytest.approx(paper_mrad, rel=0.30)


def test_sigma_dphi_by_independent_quadrature(air):
    """Eq 16 by adaptive quadrature of |T|²·PSD, split at the drive frequency."""
    rms = 0.1492
    f, psd = an.flat_psd(rms)
    level = psd[0]
    f3 = an.actuation_frequency_hz(air)

    def integrand(x):
        return np.abs(an.transmissibility(air, [x], demod=True, f_drive_hz=f3))[0] ** 2 * level

    pts = [10.0, f3 - 20, f3 - 5, f3, f3 + 5, f3 + 20, 500.0]
    total = sum(scipy.integrate.quad(integrand, a, b, limit=200, epsabs=0, epsrel=1e-10)[0]
                for a, b in zip(pts[:-1], pts[1:]))
    assert an.sigma_dphi(air, f, psd) == pytest.approx(np.sqrt(total), rel=1e-4)
    # σ scales with the disturbance RMS for a fixed spectral shape
    f2, psd2 = an.flat_psd(2 * rms)
    assert an.sigma_dphi(air, f2, psd2) == pytest.approx(2 * an.sigma_dphi(air, f, psd), rel=1e-12)


def test_cumulative_rms_and_flat_psd(air):
    f, psd = an.flat_psd(0.0377)
    assert np.sqrt(np.trapezoid(psd, f)) == pytest.approx(0.0377, rel=1e-12)
    c = an.cumulative_sigma_dphi(air, f, psd)
    assert c[0] == 0.0 and np.all(np.diff(c) >= 0)
    assert c[-1] == an.sigma_dphi(air, f, psd)
    # almost all of it comes from the 88 ± 10 Hz band
    f3 = an.actuation_frequency_hz(air)
    lo, hi = np.interp([f3 - 10, f3 + 10], f, c)
    assert (hi**2 - lo**2) / c[-1] ** 2 > 0.95
    for bad in ((f[::-1], psd), (f, -psd), (f[:1], psd[:1]), (f, psd * np.nan)):
        with pytest.raises(ValueError):
            an.sigma_dphi(air, *bad)
    with pytest.raises(ValueError, match="axis"):
        an.transmissibility(air, f, axis="aw")


def test_coarse_psd_grid_does_not_miss_the_peaks(air):
    """A flat PSD given by 2–3 points is the same spectrum as a 4000-point one (Eq 16 is
    integrated on a refined grid, the PSD linear between its points)."""
    f, psd = an.flat_psd(0.1492)
    dense = an.sigma_dphi(air, f, psd)
    assert an.sigma_dphi(air, [10.0, 255.0, 500.0], psd[:3]) == pytest.approx(dense, rel=1e-3)
    dense_nd = an.sigma_dphi(air, f, psd, demod=False)
    assert an.sigma_dphi(air, [10.0, 500.0], psd[:2], demod=False) == pytest.approx(dense_nd, rel=1e-3)
    g = an.integration_grid(air, [10.0, 500.0])
    assert g[0] == 10.0 and g[-1] == 500.0 and np.all(np.diff(g) > 0)
    # at the PSD's own points the running value is reported
    c = an.cumulative_sigma_dphi(air, [10.0, 255.0, 500.0], psd[:3])
    assert c.shape == (3,) and c[-1] == pytest.approx(dense, rel=1e-3)
