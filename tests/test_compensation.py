"""Vibration compensation with a casing accelerometer (issue 13, item 1).

Every check compares with something computed independently: scipy's ZOH discretisation and
``dlsim`` for the filter, direct linear solves of (jω − A)x = B for the frequency-domain residual,
the uncompensated run measured in the same test for the reductions, mcap's own reader and
protobuf classes built from the file's schemas for the recorded topics.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.signal

from vmeter.cli import main
from vmeter.errors import DesignError, VmeterError
from vmeter.experiments.compensation_trial import (
    exp4_estimate,
    run_exp4,
    unlimited_range,
    with_accelerometer_noise,
)
from vmeter.frequency import transfer
from vmeter.frequency.compensated import (
    compensated_sigma_dphi,
    noise_sigma_dphi,
    residual_transmissibility,
    sigma_dphi_with,
)
from vmeter.instrument.block import AXES
from vmeter.instrument.compensation import (
    CasingAccelerometer,
    CompensationConfig,
    CompensationFilter,
    mismatched_design,
)
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import PsdCasing, run_meter
from vmeter.model import build_model, default_design
from vmeter.model.design import CASING_AXES, Accelerometer, loads_design

FS = 10_000.0


@pytest.fixture(scope="module")
def wrong(air):
    """The default meter's model built with Young's modulus 1 % too high."""
    return build_model(mismatched_design(air.design, 0.01))


# --- design -------------------------------------------------------------------------------------

def test_default_design_has_an_ideal_accelerometer_and_round_trips():
    d = default_design()
    assert d.accelerometer == Accelerometer(axes=("ax", "ay", "az"))
    assert d.accelerometer.noise_density_m_s2_rthz == 0 and d.accelerometer.bandwidth_hz is None
    assert loads_design(d.to_toml()) == d
    assert CASING_AXES == AXES


@pytest.mark.parametrize("table,needle", [
    ('axes = ["ay", "qq"]', "accelerometer.axes"),
    ('axes = []', "accelerometer.axes"),
    ('axes = ["ay", "ay"]', "twice"),
    ("noise_density_m_s2_rthz = -1.0", "noise_density"),
    ("bandwidth_hz = 6000.0", "bandwidth_hz"),
    ("gain_error = 0.7", "gain_error"),
    ("colour = 1", "accelerometer.colour"),
])
def test_bad_accelerometer_is_one_clear_line(table, needle):
    with pytest.raises(DesignError, match=needle) as exc:
        loads_design(f"[accelerometer]\n{table}\n")
    assert "\n" not in str(exc.value)


# --- the filter against scipy -------------------------------------------------------------------

def _zoh_prediction(model, a, axes, flow=0.0):
    """y_act, y_cor of the casing inputs alone: scipy's ZOH discretisation and dlsim."""
    ss = model.state_space(flow)
    cols = [1 + AXES.index(x) for x in axes]
    sysd = scipy.signal.cont2discrete((ss.A, ss.B[:, cols], ss.C[:2], np.zeros((2, len(cols)))),
                                      1 / FS, "zoh")
    _, y, _ = scipy.signal.dlsim(sysd[:4] + (1 / FS,), a)
    return y


def test_model_filter_is_the_zoh_of_the_casing_paths(air):
    rng = np.random.default_rng(1)
    n = 4000
    acc = rng.standard_normal((n, 3)) * 0.1
    filt = CompensationFilter(air, FS, ("ax", "ay", "az"), 88.0, 100, CompensationConfig("model"))
    z = np.zeros(n)
    ya, yc, p1, p2, w = filt.process(acc, z, z, z)
    ref = _zoh_prediction(air, acc, ("ax", "ay", "az"))
    scale = np.max(np.abs(ref[:, 1]))
    assert scale > 0
    np.testing.assert_allclose(p1, ref[:, 1] + ref[:, 0], atol=1e-9 * scale)
    np.testing.assert_allclose(p2, ref[:, 1] - ref[:, 0], atol=1e-9 * scale)
    np.testing.assert_allclose(yc, -ref[:, 1], atol=1e-9 * scale)  # s = 0: output = −prediction
    assert w.shape == (n // 100, 2 * filt.n_weights)


@pytest.mark.parametrize("kind", ["model", "adaptive"])
def test_any_split_gives_the_same_output(air, kind):
    rng = np.random.default_rng(2)
    n = 6000
    acc = rng.standard_normal((n, 3)) * 0.1
    s1, s2 = rng.standard_normal(n) * 1e-6, rng.standard_normal(n) * 1e-6
    theta = (2 * np.pi * 88.0 * np.arange(n) / FS) % (2 * np.pi)
    cfg = CompensationConfig(kind, power_tau_s=0.01)

    def run(splits):
        f = CompensationFilter(air, FS, ("ax", "ay", "az"), 88.0, 100, cfg)
        outs = [f.process(acc[a:b], s1[a:b], s2[a:b], theta[a:b]) for a, b in splits]
        return [np.concatenate([o[i] for o in outs]) for i in range(5)]

    whole = run([(0, n)])
    parts = run([(0, 1234), (1234, 1300), (1300, n)])
    for a, b in zip(whole, parts):
        np.testing.assert_array_equal(a, b)
    if kind == "adaptive":  # the weights moved (it adapted) and are reported as they went
        assert not np.allclose(whole[4][-1], whole[4][0])


def test_accelerometer_noise_gain_and_bandwidth():
    n = 200_000
    acc = Accelerometer(axes=("ay",), noise_density_m_s2_rthz=1e-3)
    noise = CasingAccelerometer(acc, FS, seed=5).measure(None, n)
    # white noise of one-sided density n_a over 0..fs/2: σ = n_a·√(fs/2)
    assert abs(np.std(noise) / (1e-3 * np.sqrt(FS / 2)) - 1) < 0.01
    f, p = scipy.signal.welch(noise[:, 0], fs=FS, nperseg=4096)
    assert abs(np.median(p[(f > 100) & (f < 4000)]) / 1e-6 - 1) < 0.05
    rng = np.random.default_rng(0)
    a0 = rng.standard_normal((5000, 6))
    lp = Accelerometer(axes=("az", "ax"), bandwidth_hz=300.0, bandwidth_order=3, gain_error=0.02)
    got = CasingAccelerometer(lp, FS).measure(a0, 5000)
    sos = scipy.signal.butter(3, 300.0, fs=FS, output="sos")
    ref = 1.02 * scipy.signal.sosfilt(sos, a0[:, [2, 0]], axis=0)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


# --- frequency domain against direct solves -------------------------------------------------------

def _direct_ycor(model, f, axis):
    """casing axis → y_cor by solving (j2πf − A) x = B for every f (no eigendecomposition)."""
    ss = model.state_space(0.0)
    col = 1 + AXES.index(axis)
    eye = np.eye(ss.A.shape[0])
    return np.array([ss.C[1] @ np.linalg.solve(2j * np.pi * fk * eye - ss.A, ss.B[:, col])
                     for fk in f])


def test_residual_transmissibility_by_direct_solves(air, wrong):
    acc = Accelerometer(axes=("ay", "az"), bandwidth_hz=400.0, gain_error=-0.01)
    f = np.linspace(20.0, 200.0, 97)
    h_true, h_model = _direct_ycor(air, f, "ay"), _direct_ycor(wrong, f, "ay")
    _, h_acc = scipy.signal.sosfreqz(scipy.signal.butter(2, 400.0, fs=FS, output="sos"),
                                     worN=f, fs=FS)
    e = air.design.electronics
    f3 = transfer.actuation_frequency_hz(air)
    _, h_lp = scipy.signal.sosfreqz(scipy.signal.butter(e.lpf_order, e.lpf_cutoff_hz, fs=FS,
                                                        output="sos"), worN=np.abs(f - f3), fs=FS)
    h_lp = np.where(f - f3 >= 0, h_lp, np.conj(h_lp))
    ref = 2 / air.design.actuator.amplitude_m * (h_true - h_model * 0.99 * h_acc) * h_lp
    got = residual_transmissibility(air, wrong, acc, f, "ay")
    np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())
    # an axis the accelerometer does not measure keeps its whole transmissibility
    np.testing.assert_allclose(residual_transmissibility(air, wrong, acc, f, "ax"),
                               transfer.transmissibility(air, f, "ax"), rtol=1e-12)


def test_noise_term_by_direct_solves(air, wrong):
    acc = Accelerometer(axes=("ay",), noise_density_m_s2_rthz=1e-4)
    f3 = transfer.actuation_frequency_hz(air)
    f = np.arange(f3 - 60.0, f3 + 60.0, 0.01)
    e = air.design.electronics
    h = _direct_ycor(wrong, f, "ay")
    lp = np.abs(transfer.lowpass_response(f - f3, e.lpf_cutoff_hz, e.lpf_order, FS))
    ref = 1e-4 * np.sqrt(np.trapezoid(np.abs(2 / 70e-6 * h * lp) ** 2, f))
    assert abs(noise_sigma_dphi(air, wrong, acc) / ref - 1) < 0.01


# --- the meter ------------------------------------------------------------------------------------

def _shaken(design, air, compensation, duration=6.0, sensor_noise=False):
    f, p = transfer.flat_psd(0.1492)
    cfg = MeterConfig(seed=1, sensor_noise=sensor_noise, compensation=compensation)
    meter = VirtualMeter(design, cfg, model=air)
    res = run_meter(meter, duration, casing=PsdCasing(f, p, meter.fs_hz, seed=1), progress=False)
    sel = res.t_s > 3.4
    return float(np.std(res.dphi_rad[sel])), meter


def test_exact_model_removes_the_vibration(air):
    """Ideal accelerometer and the meter's own model: ≥ 40 dB (here far more) below the
    uncompensated run of the same disturbance, measured in the same test."""
    d = unlimited_range(air.design)
    off, _ = _shaken(d, air, CompensationConfig())
    model, _ = _shaken(d, air, CompensationConfig("model"))
    adaptive, _ = _shaken(d, air, CompensationConfig("adaptive"))
    assert off > 1e-3
    assert 20 * np.log10(off / model) > 100
    assert 20 * np.log10(off / adaptive) > 40


def test_no_accelerometer_is_one_clear_line(air, capsys, tmp_path):
    d = dataclasses.replace(air.design, accelerometer=None)
    with pytest.raises(VmeterError, match="no \\[accelerometer\\]"):
        VirtualMeter(d, MeterConfig(compensation=CompensationConfig("model")), model=air)
    p = tmp_path / "bare.toml"
    p.write_text(d.to_toml())
    assert main(["run", "--design", str(p), "--compensate", "model", "--duration", "1",
                 "--record", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "accelerometer" in err[0]
    assert not (tmp_path / "x.mcap").exists()


def test_recorded_topics_read_by_mcap_and_protobuf(tmp_path, capsys):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    from vmeter.io import open_recording

    rec = tmp_path / "comp.mcap"
    assert main(["run", "--duration", "2", "--compensate", "adaptive", "--record", str(rec),
                 "--json"]) == 0
    capsys.readouterr()
    r = open_recording(rec)
    assert r.config["run"]["compensate"] == "adaptive"
    assert r.config["meter"]["compensation"]["kind"] == "adaptive"
    blocks = list(r.blocks())
    assert sum(b.n_samples for b in blocks) == 20_000 and all(b.comp is not None for b in blocks)
    res = r.stream("comp_residual")
    filt = r.stream("comp_filter")
    assert res["y_cor_residual_m"].shape == (20_000,) and filt["weights"].shape[0] == 200
    sensors = r.stream("sensors")
    # the residual is measured y_cor minus the prediction (independently: from the topics)
    np.testing.assert_allclose(0.5 * (sensors["s1_m"] + sensors["s2_m"])
                               - 0.5 * (res["s1_pred_m"] + res["s2_pred_m"]),
                               res["y_cor_residual_m"], atol=1e-15)
    seen = {}
    with open(rec, "rb") as fh:
        for sch, ch, msg in make_reader(fh).iter_messages():
            if ch.topic.startswith("/meter/comp/"):
                pool = descriptor_pool.DescriptorPool()
                for fd in descriptor_pb2.FileDescriptorSet.FromString(sch.data).file:
                    pool.Add(fd)
                cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(sch.name))
                seen.setdefault(ch.topic, []).append(cls.FromString(msg.data))
    got = np.concatenate([np.array(m.y_cor_residual_m) for m in seen["/meter/comp/residual"]])
    np.testing.assert_array_equal(got, res["y_cor_residual_m"])
    m0 = seen["/meter/comp/filter"][0]  # 2 s at the 100 Hz output rate, however it is cut
    assert sum(len(m.weights) for m in seen["/meter/comp/filter"]) == 200 * m0.n_weights
    # a recording without compensation has no messages on the compensation topics
    rec2 = tmp_path / "off.mcap"
    assert main(["run", "--duration", "1", "--record", str(rec2)]) == 0
    assert all(b.comp is None for b in open_recording(rec2).blocks())


def test_viewer_shows_the_residual(tmp_path, capsys):
    """The residual panel's series in the .rrd of a run, and in ``vmeter view`` of its MCAP, are
    the recorded values (read back with Rerun's own reader)."""
    from test_view_rrd import read_rrd, scal

    from vmeter.io import open_recording
    from vmeter.view import layout as L

    rrd, mcap = tmp_path / "comp.rrd", tmp_path / "comp.mcap"
    assert main(["run", "--duration", "1", "--compensate", "model", "--record", str(mcap),
                 "--save", str(rrd)]) == 0
    rec = open_recording(mcap)
    res, sens = rec.stream("comp_residual"), rec.stream("sensors")
    again = tmp_path / "view.rrd"
    assert main(["view", str(mcap), "--save", str(again)]) == 0
    for path in (rrd, again):
        data, _ = read_rrd(path)
        t, v = scal(data, L.COMP_RESIDUAL)
        np.testing.assert_array_equal(t, res["t_ns"])
        np.testing.assert_allclose(v[:, 0], res["y_cor_residual_m"] * L.UM_PER_M, rtol=1e-15)
        t, v = scal(data, L.COMP_Y_COR)
        np.testing.assert_allclose(v[:, 0], 0.5 * (sens["s1_m"] + sens["s2_m"]) * L.UM_PER_M,
                                   rtol=1e-12, atol=1e-18)


def test_estimate_cli_compensate_model(capsys):
    assert main(["estimate", "--compensate", "model", "--youngs-error", "0.01",
                 "--accel-noise", "1e-4", "--rms", "0.1492", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["sigma_path_rad"] > 0 and d["sigma_noise_rad"] > 0
    assert d["sigma_dphi_rad"] == pytest.approx(np.hypot(d["sigma_path_rad"], d["sigma_noise_rad"]))
    assert 20 < d["reduction_db"] < 60
    assert main(["estimate", "--compensate", "model", "--youngs-error", "2"]) == 2


def test_study_ranks_with_compensation(air):
    from vmeter.studies.evaluate import evaluate_design
    from vmeter.studies.spec import point_key

    f, p = transfer.flat_psd(0.0377)
    noisy = with_accelerometer_noise(air.design, 1e-4)
    off = evaluate_design(noisy, [("flat", f, p)])
    on = evaluate_design(noisy, [("flat", f, p)], compensate="model", youngs_error_rel=0.01)
    assert on["sigma_dphi_rad:flat"] < off["sigma_dphi_rad:flat"] / 5
    assert on["sigma_dphi_rad:flat"] == pytest.approx(
        sigma_dphi_with(build_model(noisy), f, p, "ay", "model", 0.01))
    k_off = point_key(noisy, {}, ("flat",), "ay", 10.0)
    assert k_off == point_key(noisy, {}, ("flat",), "ay", 10.0, ("off", 0.0))
    assert k_off != point_key(noisy, {}, ("flat",), "ay", 10.0, ("model", 0.0))


# --- the Done-when floors (long) ------------------------------------------------------------------

@pytest.mark.slow
def test_exp4_floors_noise_and_mismatch(air, wrong):
    """Table 1 exp 4, accelerometer noise 1e-4 m/s²/√Hz and a model 1 % off in Young's modulus:
    model ≥ 15 dB, adaptive ≥ 20 dB within 30 s of lock, both against the uncompensated run of
    the same test, and the frequency-domain estimate within 15 % of the time domain."""
    d = with_accelerometer_noise(unlimited_range(air.design), 1e-4)
    cd = mismatched_design(d, 0.01)
    off = run_exp4(d, None, model=air)
    model = run_exp4(d, CompensationConfig("model", cd), model=air)
    adaptive = run_exp4(d, CompensationConfig("adaptive", cd), model=air)
    assert off.window_s[1] - off.lock_time_s < 30.0
    assert 20 * np.log10(off.rms_rad / model.rms_rad) >= 15
    assert 20 * np.log10(off.rms_rad / adaptive.rms_rad) >= 20
    est = exp4_estimate(air, wrong, d)
    assert abs(est["sigma_compensated_rad"] / model.rms_rad - 1) < 0.15
    assert abs(est["sigma_uncompensated_rad"] / off.rms_rad - 1) < 0.15
    # the estimate is not the uncompensated one in disguise: both its parts are there
    assert est["sigma_noise_rad"] > 0.3 * est["sigma_path_rad"] > 0


@pytest.mark.slow
def test_exp4_ideal_exact_floor_and_adaptive_from_zero(air):
    d = unlimited_range(air.design)
    off = run_exp4(d, None, model=air).rms_rad
    exact = run_exp4(d, CompensationConfig("model"), model=air).rms_rad
    zero = run_exp4(d, CompensationConfig("adaptive", init="zero"), model=air).rms_rad
    assert 20 * np.log10(off / exact) >= 40
    # learning the paths online from no model weights at all still removes most of it
    assert 20 * np.log10(off / zero) >= 20
    assert compensated_sigma_dphi(air, air, d.accelerometer, *transfer.flat_psd(0.1492))[
        "sigma_compensated_rad"] == 0.0


def test_replay_reruns_the_recorded_compensation(tmp_path, capsys):
    """A replay of a compensated recording compensates too: its Δφ follows the original's."""
    from vmeter.io import open_recording
    from vmeter.offline import replay

    rec = tmp_path / "comp.mcap"
    psd = tmp_path / "psd.csv"
    from vmeter.psdfile import write_psd_csv

    f = np.linspace(10, 500, 50)
    write_psd_csv(psd, f, np.full(50, 0.1492**2 / 490))
    assert main(["run", "--duration", "5", "--compensate", "model", "--psd", str(psd),
                 "--record", str(rec), "--json"]) == 0
    capsys.readouterr()
    original = open_recording(rec).stream("reading")["dphi_rad"]
    res = replay(rec, record=tmp_path / "replay.mcap")
    again = open_recording(tmp_path / "replay.mcap").stream("reading")["dphi_rad"]
    assert open_recording(tmp_path / "replay.mcap").config["meter"]["compensation"]["kind"] == "model"
    np.testing.assert_allclose(again, original, atol=1e-9)
    assert res is not None


@pytest.mark.parametrize("kind", ["model", "adaptive"])
def test_compensation_keeps_the_flow_signal(air, kind):
    """At a flow, the Coriolis signal in y_cor sits at f₃ like the vibration's part that matters;
    the compensation must remove the vibration, not the flow: the reading's mean stays at the
    true flow and its RMS error falls far below the uncompensated one (same disturbance, same
    test)."""
    d = unlimited_range(air.design.with_fluid("water").with_flow(2e-4))
    water = build_model(d)
    f, p = transfer.flat_psd(0.1492)

    def run(comp):
        meter = VirtualMeter(d, MeterConfig(seed=3, compensation=comp), model=water)
        return run_meter(meter, 10.0, flow_kg_s=2e-4,
                         casing=PsdCasing(f, p, meter.fs_hz, seed=3), progress=False).summary

    off = run(CompensationConfig())
    on = run(CompensationConfig(kind))
    # what is left is the displacement sensors' noise floor (~0.035 mrad of dphi)
    assert on.reading_rms_error_kg_s < off.reading_rms_error_kg_s / 20
    assert abs(on.reading_mean_kg_s - 2e-4) < 3 * on.reading_rms_error_kg_s / np.sqrt(60)


def test_compensation_follows_a_fluid_change(air):
    """Air → water mid-run: the filter is rebuilt for the new fluid (as S is) and keeps
    removing the vibration after the change (against the uncompensated run)."""
    d = unlimited_range(air.design)
    f, p = transfer.flat_psd(0.1492)

    def run(comp):
        meter = VirtualMeter(d, MeterConfig(seed=2, sensor_noise=False, compensation=comp),
                             model=air)
        res = run_meter(meter, 16.0, casing=PsdCasing(f, p, meter.fs_hz, seed=2),
                        fluid_changes=((5.0, "water"),), progress=False)
        sel = res.t_s > 11.0
        return float(np.std(res.dphi_rad[sel])), meter

    off, _ = run(CompensationConfig())
    model, m = run(CompensationConfig("model"))
    assert m._comp.filter.model.design.fluid.name == "water"
    assert 20 * np.log10(off / model) > 40


def test_study_spec_compensation_keys(tmp_path):
    from pathlib import Path

    from vmeter.studies.spec import StudySpecError, load_spec, spec_from_dict

    spec = load_spec(Path(__file__).parents[1] / "examples/studies/compensated.toml")
    assert spec.compensate == "model" and spec.compensate_youngs_error == 0.01
    assert spec_from_dict({}).compensate == "off"
    with pytest.raises(StudySpecError, match="compensate"):
        spec_from_dict({"compensate": "adaptive"})  # the frequency domain has no adaptive filter
    with pytest.raises(StudySpecError, match="compensate_youngs_error"):
        spec_from_dict({"compensate": "model", "compensate_youngs_error": "1%"})


def test_live_view_batches_keep_the_compensation(air):
    """The live view merges blocks into batches: the compensation streams go along."""
    from vmeter.view.meter_view import merge_blocks

    meter = VirtualMeter(air.design, MeterConfig(compensation=CompensationConfig("adaptive")),
                         model=air)
    blocks = [meter.process(None, 0.0, n=n) for n in (250, 300, 450)]
    m = merge_blocks(blocks)
    np.testing.assert_array_equal(m.comp.y_cor_residual_m,
                                  np.concatenate([b.comp.y_cor_residual_m for b in blocks]))
    assert m.comp.weights.shape == (10, 2 * (2 * air.n_modes + 2)) and m.n_out == 10


def test_run_records_the_stated_mismatch(tmp_path, capsys):
    from vmeter.io import open_recording

    rec = tmp_path / "mis.mcap"
    assert main(["run", "--duration", "1", "--compensate", "model", "--youngs-error", "0.01",
                 "--record", str(rec), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["compensate"] == "model"
    cfg = open_recording(rec).config
    assert cfg["run"]["compensate_youngs_error"] == 0.01
    assert "E +1.00%" in cfg["meter"]["compensation"]["model_design"]
    assert main(["run", "--youngs-error", "0.01", "--no-record"]) == 2


@pytest.mark.slow
def test_adaptive_learns_what_the_model_filter_does_not_know(air):
    """An accelerometer with a 200 Hz low-pass (37° of lag at f₃) and a 1 % gain error, on two
    axes: the model filter takes it as ideal and leaves most of the vibration — as the
    frequency-domain estimate says (within 15 %) — while the adaptive one learns the lag."""
    acc = Accelerometer(axes=("ay", "rz"), bandwidth_hz=200.0, gain_error=0.01)
    d = dataclasses.replace(unlimited_range(air.design), accelerometer=acc)
    off = run_exp4(d, None, model=air).rms_rad
    model = run_exp4(d, CompensationConfig("model"), model=air).rms_rad
    adaptive = run_exp4(d, CompensationConfig("adaptive"), model=air).rms_rad
    est = exp4_estimate(air, air, d)["sigma_compensated_rad"]
    assert abs(est / model - 1) < 0.15
    assert 20 * np.log10(off / model) < 10
    assert 20 * np.log10(off / adaptive) >= 20


# --- clipped sensor samples -----------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["model", "adaptive"])
def test_clip_repair_changes_no_bit_when_nothing_clips(air, kind):
    """A finite range that is never reached (repair on) gives the same bits as no range at all
    (repair off)."""
    rng = np.random.default_rng(5)
    n = 6000
    acc = rng.standard_normal((n, 3)) * 0.1
    theta = (2 * np.pi * 88.0 * np.arange(n) / FS) % (2 * np.pi)
    s1 = 70e-6 * np.cos(theta) + rng.standard_normal(n) * 1e-6
    s2 = -70e-6 * np.cos(theta + 1e-3) + rng.standard_normal(n) * 1e-6
    cfg = CompensationConfig(kind, power_tau_s=0.01)

    def run(range_m):
        f = CompensationFilter(air, FS, ("ax", "ay", "az"), 88.0, 100, cfg, sensor_range_m=range_m)
        return f.process(acc, s1, s2, theta)

    for a, b in zip(run(float("inf")), run(85e-6 * 2)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["model", "adaptive"])
def test_exp4_with_the_design_range_clip_repair(air, kind):
    """Experiment 4 with the design's 85 µm range clips ~4 % of the samples; an ideal
    accelerometer and the exact model still give ≥ 40 dB against the uncompensated run of the
    same design (without the clip repair: 38.5 dB model, 36.9 dB adaptive)."""
    d = air.design
    s1 = []
    off = run_exp4(d, None, model=air, on_block=lambda b: s1.append(b.s1_m))
    r = run_exp4(d, CompensationConfig(kind), model=air)
    assert np.mean(np.abs(np.concatenate(s1)) >= d.sensors.range_m) > 0.01  # it does clip
    assert 20 * np.log10(off.rms_rad / r.rms_rad) >= 40
