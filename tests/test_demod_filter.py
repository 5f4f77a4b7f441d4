"""The demodulation filter's notches against scipy (scipy.signal.iirnotch's sections,
scipy.signal.sosfreqz's response, scipy.signal.sosfilt's filtering) and Eq 16 with a notch
against scipy.integrate on |T|²·PSD; the notch keys of a design file."""

import dataclasses

import numpy as np
import pytest
import scipy.integrate
import scipy.signal as ss
from hypothesis import given, settings
from hypothesis import strategies as st

from dsp.demod import PhaseDemodulator
from dsp.filters import chain_response, chain_sos, notch_sos
from dsp.scipy_subset import iirnotch_sos
from vmeter.errors import DesignError
from vmeter.frequency import transfer
from vmeter.frequency.demod_filter import demod_response, demod_sos, leak_offsets_hz
from vmeter.model import build_model, default_design
from vmeter.model.design import loads_design

FS = 10_000.0


def _scipy_chain(cutoff, order, fs, notches, q):
    parts = [ss.butter(order, cutoff, fs=fs, output="sos")]
    for f0 in notches:
        b, a = ss.iirnotch(f0, q, fs=fs)
        parts.append(ss.tf2sos(b, a))
    return np.vstack(parts)


def _with_notches(design, notches, q):
    return dataclasses.replace(design, electronics=dataclasses.replace(
        design.electronics, lpf_notches_hz=tuple(notches), lpf_notch_q=q))


@settings(max_examples=200, deadline=None)
@given(ratio=st.floats(1e-4, 0.49), q=st.floats(0.5, 200.0), fs=st.floats(100.0, 1e6))
def test_notch_sections_are_scipys_iirnotch(ratio, q, fs):
    f0 = ratio * fs
    b, a = ss.iirnotch(f0, q, fs=fs)
    ref = np.concatenate([b / a[0], a / a[0]])[None, :]
    for sos in (iirnotch_sos(f0, q, fs), notch_sos(f0, q, fs)):
        np.testing.assert_allclose(sos, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("cutoff,order,notches,q", [
    (5.0, 4, (), 10.0), (5.0, 4, (43.4, 46.0), 5.0), (12.0, 2, (120.0,), 30.0),
    (2.0, 7, (3.0, 200.0, 4000.0), 1.0)])
def test_chain_response_is_scipys_sosfreqz(cutoff, order, notches, q):
    """Low-pass and notches as scipy designs and evaluates them, at positive and negative
    baseband frequencies (a negative one: the conjugate)."""
    sos_ref = _scipy_chain(cutoff, order, FS, notches, q)
    f = np.concatenate([np.linspace(-600, 600, 2401), np.array(notches), -np.array(notches)])
    _, h = ss.sosfreqz(sos_ref, worN=np.abs(f), fs=FS)
    h = np.where(f < 0, np.conj(h), h)
    got = chain_response(f, cutoff, order, FS, notches, q)
    np.testing.assert_allclose(got, h, rtol=1e-7, atol=1e-10)
    # the sections themselves filter as scipy's do
    x = np.random.default_rng(0).standard_normal(20_000)
    np.testing.assert_allclose(ss.sosfilt(chain_sos(cutoff, order, FS, notches, q), x),
                               ss.sosfilt(sos_ref, x), rtol=1e-7, atol=1e-9)
    if notches:
        assert np.max(np.abs(got[-2 * len(notches):])) < 1e-9  # nulls at ±f0


def test_demodulator_with_notches_is_scipys_chain():
    """PhaseDemodulator's phasors with notches equal mixing by numpy and filtering by
    scipy.signal.sosfilt with scipy's butter + iirnotch sections, sampled every D-th sample."""
    n, dec, notches, q = 40_000, 50, (43.4, 120.0), 5.0
    rng = np.random.default_rng(1)
    t = np.arange(n) / FS
    theta = 2 * np.pi * 88.0 * t
    a = 70e-6 * np.cos(theta + 0.2) + 1e-6 * np.cos(2 * np.pi * 44.6 * t) + 1e-7 * rng.standard_normal(n)
    b = 2e-7 * np.cos(theta + 1.7) + 1e-6 * np.cos(2 * np.pi * 208.0 * t) + 1e-7 * rng.standard_normal(n)
    got = PhaseDemodulator(FS, 5.0, 4, dec, notches_hz=notches, notch_q=q).process(a, b, theta)
    sos = _scipy_chain(5.0, 4, FS, notches, q)
    mix = np.exp(-1j * theta)
    ref_a = ss.sosfilt(sos, 2 * a * mix)[dec - 1::dec]
    ref_b = ss.sosfilt(sos, 2 * b * mix)[dec - 1::dec]
    scale = np.max(np.abs(ref_a))
    assert np.max(np.abs(got.a - ref_a)) <= 1e-9 * scale
    assert np.max(np.abs(got.b - ref_b)) <= 1e-9 * scale
    k = slice(len(ref_a) // 2, None)
    np.testing.assert_allclose(got.dphi[k], (2 * np.imag(ref_b / ref_a))[k], rtol=1e-8, atol=1e-12)


@pytest.fixture(scope="module")
def air_model():
    return build_model(default_design())


def test_leak_offsets_are_the_other_modes_distances_from_f3(air_model):
    m = air_model
    offs = leak_offsets_hz(m)
    f3 = m.f_act_hz
    others = [mo.frequency_hz for mo in m.modes if mo.role != "actuation"]
    np.testing.assert_allclose(offs, sorted(abs(f - f3) for f in others))
    assert leak_offsets_hz(m, 100.0) == tuple(o for o in offs if o < 100.0)


def test_a_notch_at_a_leak_offset_lowers_eq16_as_scipy_integrates_it(air_model):
    """A floor that excites modes 1 and 2 (flat 30–55 Hz along ay): notches at their leak
    offsets lower σΔφ, and σΔφ with them is √∫|T|²·|H|²·PSD by scipy.integrate.quad, with H from
    scipy's own sections and sosfreqz and T the undemodulated transmissibility."""
    m = air_model
    f, psd = transfer.flat_psd(0.01, 30.0, 55.0, 500)
    offs = leak_offsets_hz(m)[:2]
    assert {round(abs(mo.frequency_hz - m.f_act_hz), 6) for mo in m.modes[:2]} == \
        {round(o, 6) for o in offs}
    q = 5.0
    m_n = dataclasses.replace(m, design=_with_notches(m.design, offs, q))
    plain = transfer.sigma_dphi(m, f, psd, "ay")
    notched = transfer.sigma_dphi(m_n, f, psd, "ay")

    e = m.design.electronics
    f3 = transfer.actuation_frequency_hz(m)
    sos = _scipy_chain(e.lpf_cutoff_hz, e.lpf_order, e.fs_hz, offs, q)
    level = psd[0]

    def integrand(x):
        t = transfer.transmissibility(m, x, "ay", demod=False)[0]
        _, h = ss.sosfreqz(sos, worN=[abs(x - f3)], fs=e.fs_hz)
        return abs(t) ** 2 * abs(h[0]) ** 2 * level

    pts = [mo.frequency_hz for mo in m.modes if 30 < mo.frequency_hz < 55]
    pts += [f3 - o for o in offs]
    ref, _ = scipy.integrate.quad(integrand, 30.0, 55.0, points=sorted(pts), limit=2000,
                                  epsabs=0, epsrel=1e-10)
    assert abs(notched / np.sqrt(ref) - 1) < 2e-3, (notched, np.sqrt(ref))
    assert notched < 0.25 * plain, (notched, plain)


def test_demod_filter_of_a_design_is_its_chain():
    d = _with_notches(default_design(), (43.4,), 7.0)
    e = d.electronics
    np.testing.assert_allclose(demod_sos(e), _scipy_chain(5.0, 4, e.fs_hz, (43.4,), 7.0),
                               rtol=1e-9, atol=1e-14)
    _, h = ss.sosfreqz(_scipy_chain(5.0, 4, e.fs_hz, (43.4,), 7.0), worN=[3.0, 43.4], fs=e.fs_hz)
    np.testing.assert_allclose(demod_response(e, [3.0, 43.4]), h, rtol=1e-7, atol=1e-10)


def test_notch_keys_round_trip_and_bad_ones_name_the_key():
    d = _with_notches(default_design(), (43.44, 121.99), 12.5)
    back = loads_design(d.to_toml())
    assert back == d and back.electronics.lpf_notches_hz == (43.44, 121.99)
    plain = default_design()
    assert "lpf_notch" not in plain.to_toml()  # no notches: no notch keys
    assert loads_design(plain.to_toml()) == plain
    text = plain.to_toml()
    for bad, word in (("lpf_notches_hz = [6000.0]", "fs_hz/2"), ("lpf_notches_hz = [-1.0]", "fs_hz/2"),
                      ("lpf_notches_hz = 43.0", "list"), ("lpf_notches_hz = [40.0]\nlpf_notch_q = 0.0",
                                                          "lpf_notch_q"),
                      ("lpf_notch_width_hz = 3.0", "lpf_notch_width_hz")):
        with pytest.raises(DesignError, match="electronics") as exc:
            loads_design(text.replace("[electronics]\n", "[electronics]\n" + bad + "\n"))
        assert word in str(exc.value)


def test_the_meters_settling_time_waits_for_a_slow_notch_to_ring_down():
    """The extra settling a notch adds covers the time scipy's iirnotch takes to ring down
    below 1 % of its impulse response's ringing."""
    from vmeter.instrument.meter import settle_time_s

    plain = default_design()
    fs = plain.electronics.fs_hz
    for f0, q in ((5.0, 50.0), (43.4, 5.0), (2.0, 200.0)):
        b, a = ss.iirnotch(f0, q, fs=fs)
        n = int(20 * q / f0 * fs)
        x = np.zeros(n)
        x[0] = 1.0
        ring = np.abs(ss.lfilter(b, a, x)[1:])
        t_1pct = (np.flatnonzero(ring > 0.01 * ring.max())[-1] + 1) / fs
        extra = settle_time_s(_with_notches(plain, (f0,), q)) - settle_time_s(plain)
        assert t_1pct <= extra <= 1.2 * t_1pct, (f0, q, t_1pct, extra)
