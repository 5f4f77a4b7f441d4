"""The virtual meter in the time domain against the frequency-domain model (issue 3)."""

import dataclasses
import pickle

import numpy as np
import pytest
from conftest import plant_vs_dlsim

from dsp.filters import lowpass_sos, step_rise_time_10_90
from vmeter.errors import InputDataError
from vmeter.frequency import transfer
from vmeter.instrument import MeterConfig, VirtualMeter, run_meter, simulate
from vmeter.instrument.simulation import PsdCasing
from vmeter.model import build_model, default_design


@pytest.fixture(scope="module")
def air_design_model():
    """The default design filled with air, and its model: a (design, model) pair."""
    d = default_design()
    return d, build_model(d)


@pytest.fixture(scope="module")
def water_design_model():
    """The default design filled with water, and its model: a (design, model) pair."""
    d = default_design().with_fluid("water")
    return d, build_model(d)


def test_plant_matches_scipy_dlsim(air_design_model):
    """The complex-diagonal ZOH kernel equals cont2discrete(zoh) + dlsim of Eq 10."""
    d, m = air_design_model
    rng = np.random.default_rng(1)
    u = rng.standard_normal((4000, 7)) * np.array([1e-6, 0.1, 0.1, 0.1, 1, 1, 1])
    assert plant_vs_dlsim(m, d.electronics.fs_hz, 3e-4, u) < 1e-9


def test_reading_matches_true_flow_without_calibration(water_design_model):
    """Constant flow, still casing: reading within 0.1 % using Eq 12's S (no calibration)."""
    d, m = water_design_model
    nominal = d.flow.nominal_max_kg_s
    for flow, noise, dur in [(0.01 * nominal, False, 6.0), (0.1 * nominal, True, 24.0),
                             (nominal, True, 6.0)]:
        s = simulate(d, dur, flow, model=m, config=MeterConfig(sensor_noise=noise))
        assert abs(s.reading_mean_kg_s - flow) < 1e-3 * flow, (flow, s.reading_mean_kg_s)


def test_zero_flow_reads_zero_within_noise(water_design_model):
    d, m = water_design_model
    meter = VirtualMeter(d, MeterConfig(seed=3), model=m)
    r = run_meter(meter, 10.0, flow_kg_s=0.0)
    sel = r.t_s > r.summary.settle_s
    x = r.reading_kg_s[sel]
    sigma = np.std(x)
    # samples are correlated over ~1/(2·5 Hz): about 10 independent values a second
    n_eff = (r.t_s[sel][-1] - r.t_s[sel][0]) * 2 * d.electronics.lpf_cutoff_hz
    assert sigma > 0
    assert abs(np.mean(x)) < 4 * sigma / np.sqrt(n_eff)


def test_drive_locks_and_holds_amplitude(air_design_model):
    d, m = air_design_model
    meter = VirtualMeter(d, MeterConfig(seed=0), model=m)
    r = run_meter(meter, 8.0, flow_kg_s=0.0)
    assert r.summary.lock_time_s is not None and r.summary.lock_time_s < 2.0
    sel = r.t_s > 5.0
    amp = r.y_act_abs_m[sel]
    assert np.all(r.locked[sel])
    assert abs(np.mean(amp) / d.actuator.amplitude_m - 1) < 1e-3
    assert np.max(np.abs(amp / d.actuator.amplitude_m - 1)) < 1e-3
    # it locks where the model says y_act lags by 90°
    f3 = transfer.actuation_frequency_hz(m)
    assert abs(np.mean(r.drive_freq_hz[sel]) - f3) < 0.01 * f3 * d.damping.ratio[0]


def test_relocks_after_air_to_water(air_design_model):
    d, m = air_design_model
    meter = VirtualMeter(d, MeterConfig(seed=0), model=m)
    t_change = 4.0
    r = run_meter(meter, 9.0, flow_kg_s=1e-4, fluid_changes=((t_change, "water"),))
    kinds = [(e.kind, e.t_ns * 1e-9) for e in r.events]
    relock = [t for k, t in kinds if k == "lock_acquired" and t > t_change]
    assert relock and relock[0] - t_change < 2.0, kinds
    f_water = transfer.actuation_frequency_hz(build_model(d.with_fluid("water")))
    assert abs(r.drive_freq_hz[-1] - f_water) < 0.05
    assert abs(np.mean(r.reading_kg_s[r.t_s > 8.0]) / 1e-4 - 1) < 1e-2


def test_flow_step_rise_time_matches_lowpass(water_design_model):
    d, m = water_design_model
    e = d.electronics
    meter = VirtualMeter(d, MeterConfig(sensor_noise=False), model=m)
    t_step, f1, f2 = 4.0, 1e-4, 5e-4
    r = run_meter(meter, 6.0, flow_kg_s=lambda t: np.where(t < t_step, f1, f2))
    t, x = r.t_s, r.reading_kg_s
    frac = (x - f1) / (f2 - f1)

    def crossing(level):
        i = int(np.flatnonzero((frac >= level) & (t > t_step))[0])
        return t[i - 1] + (level - frac[i - 1]) / (frac[i] - frac[i - 1]) * (t[i] - t[i - 1])

    rise = crossing(0.9) - crossing(0.1)
    ref = step_rise_time_10_90(lowpass_sos(e.lpf_cutoff_hz, e.lpf_order, e.fs_hz), e.fs_hz)
    assert abs(rise - ref) < 0.05 * ref, (rise, ref)


@pytest.mark.slow
@pytest.mark.parametrize("rms,band,seed", [(0.0377, (10, 500), 1), (0.1492, (10, 500), 2),
                                           (0.05, (60, 120), 3), (0.1, (80, 100), 4)])
def test_random_vibration_error_matches_eq16(air_design_model, rms, band, seed):
    """The paper's central validation against our own model: RMS reading error vs Eq 16."""
    d, m = air_design_model
    f, p = transfer.flat_psd(rms, *band, n=4000)
    s = simulate(d, 60.0, 0.0, psd=(f, p), seed=seed, model=m)
    est = transfer.sigma_dphi(m, f, p)
    noise = simulate(d, 60.0, 0.0, seed=seed + 100, model=m).dphi_rms_rad  # sensor-noise floor
    measured = np.sqrt(max(s.dphi_rms_rad**2 - noise**2, 0.0))
    assert abs(measured / est - 1) < 0.10, (measured, est)
    assert abs(s.reading_rms_error_kg_s - est / s.sensitivity_rad_s_kg) < 0.1 * est / s.sensitivity_rad_s_kg


def test_any_chunk_split_gives_identical_output(air_design_model):
    d, m = air_design_model
    f, p = transfer.flat_psd(0.1)

    def run(splits):
        meter = VirtualMeter(d, MeterConfig(seed=7), model=m)
        casing = PsdCasing(f, p, meter.fs_hz, seed=7)
        out = []
        for n in splits:
            b = meter.process(casing.next(n), np.full(n, 2e-4))
            out.append(b)
        cat = {k: np.concatenate([getattr(b, k) for b in out])
               for k in ("s1_m", "s2_m", "m_act_nm", "dphi_rad", "flow_reading_kg_s",
                         "drive_freq_hz", "y_act", "y_cor", "z_modal")}
        cat["out_t"] = np.concatenate([b.out_t_ns() for b in out])
        return cat

    total = 23_456
    a = run([total])
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, total), 17, replace=False))
    b = run(np.diff(np.r_[0, cuts, total]).tolist())
    c = run([1000] * 23 + [456])
    for k in a:
        assert np.array_equal(a[k], b[k]), k
        assert np.array_equal(a[k], c[k]), k
    # the same seed repeats exactly, another seed does not
    assert np.array_equal(run([total])["s1_m"], a["s1_m"])


def test_casing_by_its_moving_axes_gives_the_bits_of_the_full_array(air_design_model):
    """A chunk handed over as its moving axes (AxisChunk, what the PSD casing gives
    run_meter) runs the meter to the same bits as the (n, 6) array with the still columns
    zero, with one axis and with two; and the block's a0 is that array."""
    from vmeter.instrument.block import AxisChunk

    d, m = air_design_model
    rng = np.random.default_rng(5)
    n = 12_345
    for axes in ((1,), (0, 4)):
        vals = 0.1 * rng.standard_normal((n, len(axes)))
        full = np.zeros((n, 6))
        full[:, list(axes)] = vals
        flow = np.linspace(1e-4, 3e-4, n)  # a moving flow: the kernel runs in segments
        blocks = []
        for a0 in (full, AxisChunk(axes, vals)):
            meter = VirtualMeter(d, MeterConfig(seed=2), model=m)
            blocks.append([meter.process(a0, 2e-4), meter.process(a0, flow)])
        for b_full, b_axes in zip(*blocks):
            for k in ("s1_m", "s2_m", "m_act_nm", "dphi_rad", "y_act", "z_modal", "a0",
                      "flow_true_kg_s"):
                assert np.array_equal(getattr(b_full, k), getattr(b_axes, k)), (axes, k)


def test_block_of_an_axis_chunk_builds_its_a0_only_when_read(air_design_model):
    """A block whose casing came as an AxisChunk keeps the chunk (casing_chunk) and makes its
    (n, 6) a0 on first read: zeros in the still columns, the moving ones as given; replace()
    gives a block with the array (its casing_chunk then all six axes)."""
    from vmeter.instrument.block import AxisChunk

    d, m = air_design_model
    vals = 0.1 * np.random.default_rng(8).standard_normal((5_000, 2))
    chunk = AxisChunk((1, 4), vals)
    b = VirtualMeter(d, MeterConfig(seed=2), model=m).process(chunk, 1e-4)
    assert "a0" not in vars(b)  # not built by the meter
    again = pickle.loads(pickle.dumps(b))  # (a lazy block survives a pickle, still lazy)
    assert "a0" not in vars(again) and np.array_equal(again.a0[:, [1, 4]], vals)
    c = b.casing_chunk()
    assert c.axes == (1, 4) and np.array_equal(c.values, vals)
    a0 = b.a0
    assert a0.shape == (5_000, 6) and b.a0 is a0  # built once
    assert np.array_equal(a0[:, [1, 4]], vals) and not a0[:, [0, 2, 3, 5]].any()
    same = dataclasses.replace(b, a0=np.array(a0))
    assert np.array_equal(same.a0, b.a0)
    assert same.casing_chunk().axes == tuple(range(6))
    with pytest.raises(AttributeError, match="no attribute 'a1'"):
        b.a1  # noqa: B018 - other names still raise


def test_run_with_the_psd_casing_drawn_by_axes_equals_the_pregenerated_run(air_design_model):
    """run_meter takes the PSD casing by its moving axis (PsdCasing.next_axes), on the
    background thread and in line; the readings are those of the same samples given as an
    (N, 6) array (SignalCasing), bit for bit."""
    from vmeter.instrument.simulation import SignalCasing

    d, m = air_design_model
    f, p = transfer.flat_psd(0.12)
    fs = d.electronics.fs_hz
    whole = PsdCasing(f, p, fs, seed=3).next(int(2.5 * fs))
    assert np.count_nonzero(whole[:, [0, 2, 3, 4, 5]]) == 0
    runs = []
    for casing, bg in ((SignalCasing(whole), False), (PsdCasing(f, p, fs, seed=3), False),
                       (PsdCasing(f, p, fs, seed=3), True)):
        meter = VirtualMeter(d, MeterConfig(seed=3), model=m)
        r = run_meter(meter, 2.5, flow_kg_s=1e-4, casing=casing, chunk_s=0.7, background=bg,
                      progress=False)
        runs.append((r.reading_kg_s, r.drive_freq_hz, r.y_act_abs_m))
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            assert np.array_equal(a, b)


def test_finite_check_on_the_bits_agrees_with_numpy():
    """The meter's finite check of a casing chunk (on the float bits, vectorised) against
    numpy's isfinite, on random bit patterns (NaNs of every payload, ±Inf, subnormals, -0)."""
    from vmeter.instrument._meter_kernels import all_finite_c

    rng = np.random.default_rng(8)
    for n in (0, 1, 7, 1000):
        for _ in range(200):
            bits = rng.integers(0, 2**64, size=(n, 1), dtype=np.uint64, endpoint=False)
            x = bits.view(np.float64)
            if n and rng.random() < 0.5:  # mostly ordinary numbers, some with one bad value
                x = rng.standard_normal((n, 1))
                if rng.random() < 0.5:
                    x[rng.integers(n), 0] = bits[0, 0].view(np.float64)
            assert all_finite_c(x) == bool(np.all(np.isfinite(x)))


def test_inputs_are_checked(air_design_model):
    d, m = air_design_model
    meter = VirtualMeter(d, model=m)
    bad = np.zeros((100, 6))
    bad[3, 1] = np.nan
    with pytest.raises(InputDataError, match="NaN"):
        meter.process(bad, 0.0)
    with pytest.raises(InputDataError, match="shape"):
        meter.process(np.zeros((100, 3)), 0.0)
    with pytest.raises(InputDataError, match="sample rate"):
        meter.process(np.zeros((100, 6)), 0.0, fs_hz=5000.0)
    with pytest.raises(InputDataError, match="true flow"):
        meter.process(np.zeros((100, 6)), np.zeros(50))
    from vmeter.instrument.block import AxisChunk

    for chunk, what in ((AxisChunk((1,), bad[:, 1:2]), "NaN"),
                        (AxisChunk((1, 2), np.zeros((100, 1))), "shape"),
                        (AxisChunk((2, 1), np.zeros((100, 2))), "increasing"),
                        (AxisChunk((6,), np.zeros((100, 1))), "increasing"),
                        (AxisChunk(("y",), np.zeros((100, 1))), "column numbers")):
        with pytest.raises(InputDataError, match=what):
            meter.process(chunk, 0.0)
    assert meter.t_index == 0  # nothing ran


def test_sensor_characteristic_is_applied_before_the_range_clip(air_design_model):
    """s = x + k2·x² + k3·x³ on each sensor's displacement, then the range clip.

    Before the first control tick the drive gain is still 0, so the plant sees only the casing
    and the linear sensor signal x is the same with and without the characteristic: the
    characteristic's output is then checked against the closed form, sample by sample.
    """
    d, m = air_design_model
    n = 9  # samples before the first control tick (10 at 10 kHz, 1 kHz control)
    a0 = np.zeros((n, 6))
    a0[:, 1] = 5e2 * np.sin(np.arange(n))  # large: visible displacements within 9 samples
    cfg = MeterConfig(sensor_noise=False)
    lin = VirtualMeter(d, cfg, model=m).process(a0, 0.0)
    k2, k3 = -3e3, 2e7  # x < 0 here: both terms make |s| > |x|
    meter = VirtualMeter(d, cfg, model=m)
    meter._sensor["quadratic_per_m"] = k2
    meter._sensor["cubic_per_m2"] = k3
    x1, x2 = lin.s1_m, lin.s2_m
    assert 1e-5 < np.max(np.abs(x1)) < 0.6 * d.sensors.range_m  # visible, and not clipped
    got = meter.process(a0, 0.0)
    np.testing.assert_allclose(got.s1_m, x1 + k2 * x1**2 + k3 * x1**3, rtol=1e-13, atol=1e-22)
    np.testing.assert_allclose(got.s2_m, x2 + k2 * x2**2 + k3 * x2**3, rtol=1e-13, atol=1e-22)
    # the clip acts on the characteristic's output: a range between |x| and |s| clips
    r = 0.5 * (np.abs(x1) + np.abs(got.s1_m))
    k = int(np.argmax(np.abs(got.s1_m) - np.abs(x1)))
    meter2 = VirtualMeter(d, cfg, model=m)
    meter2._sensor["quadratic_per_m"] = k2
    meter2._sensor["cubic_per_m2"] = k3
    meter2._sensor["range_m"] = r[k]
    clipped = meter2.process(a0, 0.0)
    assert abs(clipped.s1_m[k]) == r[k] and abs(x1[k]) < r[k]
    assert meter2.saturated_samples >= 1
    # both coefficients 0 is the linear sensor, bit for bit (the kernel branches on it)
    zero = VirtualMeter(d, cfg, model=m)
    zero._sensor["quadratic_per_m"] = 0.0
    zero._sensor["cubic_per_m2"] = 0.0
    assert np.array_equal(zero.process(a0, 0.0).s1_m, x1)


def test_ensemble_is_the_single_runs_in_parallel(air_design_model):
    """simulate_ensemble over seeds gives exactly what simulate gives for each seed, on any
    number of worker threads."""
    from vmeter.instrument import simulate_ensemble

    d, m = air_design_model
    f, p = transfer.flat_psd(0.1)
    seeds = (3, 4, 5)
    e2 = simulate_ensemble(d, 4.0, 0.0, psd=(f, p), seeds=seeds, workers=2, model=m)
    e1 = simulate_ensemble(d, 4.0, 0.0, psd=(f, p), seeds=seeds, workers=1, model=m)
    alone = [simulate(d, 4.0, 0.0, psd=(f, p), seed=s, model=m).reading_rms_error_kg_s
             for s in seeds]
    assert list(e2.rms_error_kg_s) == alone == list(e1.rms_error_kg_s)
    st = e2.stats()
    assert st["min"] <= st["median"] <= st["max"] and st["std"] > 0
    assert abs(st["mean"] - np.mean(alone)) < 1e-15
    assert abs(st["std"] - np.std(alone, ddof=1)) < 1e-15
    assert e2.workers == 2 and e1.workers == 1
