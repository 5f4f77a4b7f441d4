"""The paper's experiments on the virtual meter: Fig 8 sweep, Table 1, generators, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dsp.generators import ExpSweep
from dsp.spectra import welch_psd
from vmeter.cli import main
from vmeter.experiments.disturbances import (
    table1_disturbances,
    tone_spacing_hz,
)
from vmeter.experiments.shaker_sweep import (
    SweepConfig,
    analyse_sweep,
    default_amplitude_m_s2,
    run_sweep,
    sweep_summary,
)
from vmeter.experiments.table1 import run_one
from vmeter.frequency import transfer
from vmeter.model.design import load_design
from vmeter.model.modal import build_model
from vmeter.paper import FIT_BAND_HZ, TABLE1


@pytest.fixture(scope="module")
def air_design_model():
    """The default design filled with air, and its model: a (design, model) pair."""
    d = load_design(None)
    return d, build_model(d)


# --------------------------------------------------------------------------- generators


def test_multisine_psd_equals_target_at_every_tone(air_design_model):
    """One period of each Table 1 multisine, one FFT bin per tone (rectangular window): the
    PSD at the tones is the target PSD (to 0.1 dB), RMS exact, crest factor low."""
    d, m = air_design_model
    fs = d.electronics.fs_hz
    f3 = transfer.actuation_frequency_hz(m)
    for dist in table1_disturbances()[::3]:  # exps 1 (with the 25 Hz peak) and 4 (flat)
        g = dist.multisine(fs, f3)
        x = g.generate(g.period_samples)
        f, p = welch_psd(x, fs, nperseg=x.size, window="boxcar")
        k = np.round(g.freqs_hz / (f[1] - f[0])).astype(int)
        _, target = dist.psd(f[k])
        on = target > 1e-3 * target.max() * 1e-6
        err_db = 10 * np.log10(p[k][on] / target[on])
        assert np.max(np.abs(err_db[1:-1])) < 0.1, (dist.experiment, np.max(np.abs(err_db)))
        assert abs(np.sqrt(np.mean(x**2)) / dist.rms_m_s2 - 1) < 1e-9
        assert np.max(np.abs(x)) / dist.rms_m_s2 < 2.5


def test_psd_noise_welch_within_1db_on_a_long_run(air_design_model):
    """The random casing source (dsp PsdNoise, as ``vmeter run --psd`` uses) for the flat
    Table 1 spectrum: Welch PSD of 400 s within ±1 dB of the target over 12–490 Hz."""
    from dsp.generators import PsdNoise

    d, _ = air_design_model
    fs = 2000.0
    dist = table1_disturbances()[3]
    f0, p0 = dist.psd()
    g = PsdNoise(f0, p0, fs, seed=7)
    x = g.generate(int(400 * fs))
    f, p = welch_psd(x, fs, nperseg=int(fs))
    _, target = dist.psd(f)
    sel = (f >= 12) & (f <= 490)
    err_db = 10 * np.log10(p[sel] / target[sel])
    assert np.max(np.abs(err_db)) < 1.0, np.max(np.abs(err_db))
    assert abs(np.std(x) / dist.rms_m_s2 - 1) < 0.02


def test_multisine_phases_kept_in_memory_and_on_disk_give_the_same_bits(tmp_path, monkeypatch):
    """A disturbance's multisine made from its kept phases (this process's, then the on-disk
    entry's) is bit for bit the one made with the 40 crest iterations; a damaged entry is
    made again, and so is everything with the cache off."""
    from vmeter.experiments import disturbances as D
    from vmeter.model import cache

    monkeypatch.setenv("VMETER_CACHE_DIR", str(tmp_path / "cache"))
    fs, f3 = 2000.0, 87.99935  # a short period (20 000 samples): the same code path as 10 kHz
    dist = table1_disturbances()[0]  # the flat band and the 25 Hz peak
    direct = dist._multisine(fs, f3, dist.experiment)  # no cache: the iterations run
    D._phases.cache_clear()
    first = dist.multisine(fs, f3)  # made, kept, written
    entries = list((tmp_path / "cache").glob("*.npz"))
    assert len(entries) == 1
    again = dist.multisine(fs, f3)  # from this process
    D._phases.cache_clear()
    from_disk = dist.multisine(fs, f3)
    for g in (first, again, from_disk):
        assert np.array_equal(g.period, direct.period)
        assert np.array_equal(g.phases, direct.phases)
    assert not D._phases(dist, fs, f3, dist.experiment).flags.writeable
    assert not np.array_equal(dist.multisine(fs, f3, seed=7).period, direct.period)
    entries[0].write_bytes(b"not an npz")  # damaged: ignored, made again and rewritten
    D._phases.cache_clear()
    assert np.array_equal(dist.multisine(fs, f3).period, direct.period)
    assert cache.load_entry(entries[0].stem) is not None
    monkeypatch.setenv("VMETER_CACHE_DIR", "off")
    D._phases.cache_clear()
    assert np.array_equal(dist.multisine(fs, f3).period, direct.period)
    D._phases.cache_clear()


def test_multisines_prepared_together_are_those_made_one_by_one(monkeypatch):
    """The phases made for several disturbances at once, on a thread per core, equal those
    made one by one (the cache off: nothing is read back)."""
    from vmeter.experiments import disturbances as D

    monkeypatch.setenv("VMETER_CACHE_DIR", "off")
    fs, f3 = 2000.0, 87.99935
    dists = table1_disturbances()[:3]
    one_by_one = [d._multisine(fs, f3, s).phases for d, s in zip(dists, (4, 5, 6))]
    D._phases.cache_clear()
    D.prepare_multisines(dists, fs, f3, seeds=(4, 5, 6))
    assert D._phases.cache_info().currsize == 3
    for d, s, ph in zip(dists, (4, 5, 6), one_by_one):
        assert np.array_equal(D._phases(d, fs, f3, s), ph)
    assert D._phases.cache_info().misses == 3  # all three were made by the preparation
    with pytest.raises(ValueError):
        D.prepare_multisines(dists, fs, f3, seeds=(1, 2))
    D._phases.cache_clear()


def test_multisine_refuses_bad_given_phases():
    from dsp.generators import Multisine

    m = Multisine(10.0, 20.0, 1.0, 1000.0, df_hz=1.0, crest_iterations=0)
    assert np.array_equal(
        Multisine(10.0, 20.0, 1.0, 1000.0, df_hz=1.0, phases=m.phases, crest_iterations=0).period,
        m.period)
    for bad in (m.phases[:-1], np.full(m.phases.shape, np.nan)):
        with pytest.raises(ValueError, match="one per tone"):
            Multisine(10.0, 20.0, 1.0, 1000.0, df_hz=1.0, phases=bad)
    with pytest.raises(ValueError, match="'random', 'schroeder' or an array"):
        Multisine(10.0, 20.0, 1.0, 1000.0, df_hz=1.0, phases="sorted")


def test_tone_grid_puts_f3_a_quarter_spacing_off():
    df = tone_spacing_hz(10_000.0, 87.99935)
    frac = (87.99935 / df) % 1
    assert abs(frac - 0.25) < 0.01
    assert abs(10_000.0 / df - round(10_000.0 / df)) < 1e-9  # whole samples per period


def test_sweep_instantaneous_frequency_follows_eq15():
    """Zero crossings of the generated sweep vs f(t) = f1·(f2/f1)^(t/T) (Eq 15)."""
    fs, f1, f2, T = 20_000.0, 10.0, 200.0, 20.0
    x = ExpSweep(f1, f2, T, 1.0, fs).generate(int(T * fs))
    t = np.arange(x.size) / fs
    s = np.flatnonzero(np.signbit(x[:-1]) != np.signbit(x[1:]))
    tz = t[s] - x[s] / (x[s + 1] - x[s]) / fs  # linear interpolation of the crossing
    f_meas = 0.5 / np.diff(tz)
    tm = 0.5 * (tz[1:] + tz[:-1])
    f_eq15 = f1 * (f2 / f1) ** (tm / T)
    sel = tm > 0.2
    assert np.max(np.abs(f_meas[sel] / f_eq15[sel] - 1)) < 2e-3


# --------------------------------------------------------------------------- Fig 8


def test_default_sweep_amplitude_keeps_sensors_in_range(air_design_model):
    d, m = air_design_model
    a = default_amplitude_m_s2(m, 10.0, 200.0)
    f = np.linspace(41.5, 42.5, 2001)
    peak = np.max(np.abs(transfer.transmissibility(m, f, "ay", demod=False))) * d.actuator.amplitude_m / 2
    assert d.actuator.amplitude_m + a * peak < d.sensors.range_m
    assert d.actuator.amplitude_m + a * peak > d.actuator.amplitude_m + 0.7 * (d.sensors.range_m - d.actuator.amplitude_m)


def test_sweep_matches_model_83_93_hz_and_shows_42_hz_peak(air_design_model):
    """A 35 → 100 Hz sweep (Eq 15) in 60 s: both estimates within 2 dB of the model over
    83–93 Hz; a peak near the 42 Hz Coriolis mode above the noise floor."""
    d, m = air_design_model
    run = run_sweep(d, SweepConfig(f1_hz=35.0, f2_hz=100.0, duration_s=60.0), model=m)
    assert run.saturated_samples < 1000  # only the drive's start-up, before the sweep
    a = analyse_sweep(run, m)
    f, e = a.error_db(FIT_BAND_HZ)
    assert f.size > 20 and np.max(np.abs(e)) < 2.0, e
    fh, eh = a.h1_error_db(FIT_BAND_HZ)
    assert fh.size > 50 and np.max(np.abs(eh)) < 2.0, eh
    # the paper's RMS ratio (1 s windows) away from f_drive, where it is not biased
    assert a.max_abs_error_db(FIT_BAND_HZ, "rms", exclude_hz=1.0) < 2.0
    peak_hz, prominence = a.peak(36.0, 48.0)
    assert 41.0 < peak_hz < 43.5 and prominence > 5
    s = sweep_summary(a)
    assert s["coriolis_peak_above_floor"]
    # the model's peak is where the estimate's is (independent check of the model curve)
    fm = np.linspace(36, 48, 4001)
    f_model_peak = fm[np.argmax(np.abs(transfer.transmissibility(m, fm, "ay")))]
    assert abs(peak_hz - f_model_peak) < 1.0


def test_sweep_below_noise_floor_at_the_low_end(air_design_model):
    """As in the paper, the ends of a 10 → 200 Hz sweep are below the noise floor (a short,
    fast sweep), the middle is not."""
    d, m = air_design_model
    a = analyse_sweep(run_sweep(d, SweepConfig(duration_s=40.0, n_points=200), model=m), m)
    mid = (a.freq_hz > 50) & (a.freq_hz < 80)
    assert not np.any(a.below_floor[mid])
    assert np.mean(a.below_floor[a.freq_hz > 170]) > 0.5


# --------------------------------------------------------------------------- Table 1


@pytest.mark.slow
def test_table1_criteria(air_design_model):
    d, m = air_design_model
    rows = {r.experiment: r for r in
            (run_one(d, dist, model=m) for dist in table1_disturbances())}
    for i in (2, 3, 4):
        assert abs(rows[i].ratio - 1) < 0.15, (i, rows[i].ratio)
    # exp 1: the noise floor (≈ 0.035 mrad) dominates: measured clearly above Eq 16
    assert rows[1].measured_rms_rad > 1.4 * rows[1].model_rad
    assert 0.025e-3 < rows[1].measured_rms_rad < 0.06e-3
    # exp 5: the range pushes the reading away from the estimate; without it they agree
    r5 = rows[5]
    assert r5.saturated_fraction > 0.05
    assert abs(r5.ratio - 1) > 0.02
    assert abs(r5.measured_no_range_rad / r5.model_rad - 1) < 0.01
    assert abs(r5.ratio - 1) > 3 * abs(rows[4].ratio - 1)
    # our Eq 16 vs the paper's model column, experiments 3–5
    for i in (3, 4, 5):
        assert abs(rows[i].model_rad / rows[i].paper_model_rad - 1) < 0.30
    assert [r.experiment for r in TABLE1] == sorted(rows)


def test_table1_one_experiment_measured_equals_eq16_without_noise_or_range(air_design_model):
    """Experiment 3, one measurement period: the time-domain RMS equals Eq 16 within 1 %."""
    d, m = air_design_model
    r = run_one(d, table1_disturbances()[2], model=m, no_range=False)
    assert abs(r.ratio - 1) < 0.01, r.ratio
    assert r.saturated_fraction == 0


def test_disturbance_shapes_reproduce_the_papers_ratio(air_design_model):
    """Every disturbance has the paper's RMS.  Exps 3–5 are flat: our Eq 16 against the paper's
    model column is an independent comparison there.  Exps 1–2 are *fitted* to that column (the
    share of the RMS in the flat band is chosen from it), so comparing them with it would be
    circular; what is tested instead is the physics the fit relies on: the 25 Hz platform peak,
    far from f₃, adds RMS but (almost) no error (Fig 6), so σ_Δφ is that of the flat part alone.
    """
    d, m = air_design_model
    for dist, row in zip(table1_disturbances(), TABLE1):
        f, p = dist.psd()
        assert abs(np.sqrt(np.trapezoid(p, f)) / row.disturbance_rms_m_s2 - 1) < 1e-9
        ours = transfer.sigma_dphi(m, f, p)
        if row.experiment >= 3:
            assert dist.band_fraction == 1.0
            assert abs(ours / row.model_rad - 1) < 0.30, dist.experiment
        else:
            assert 0.05 < dist.band_fraction < 0.95
            assert np.trapezoid(p[f > 40.0], f[f > 40.0]) < 1.05 * (
                dist.band_fraction * row.disturbance_rms_m_s2) ** 2
            fl, pl = transfer.flat_psd(dist.band_fraction * row.disturbance_rms_m_s2)
            flat_only = transfer.sigma_dphi(m, fl, pl)
            assert abs(ours / flat_only - 1) < 0.02, (dist.experiment, ours / flat_only)


# --------------------------------------------------------------------------- CLI


def test_cli_table1_json_keys(tmp_path, capsys, air_design_model):
    rc = main(["experiment", "table1", "--out", str(tmp_path / "r"), "--no-record", "--json",
               "--no-progress"])
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["experiment"] for r in rows] == [1, 2, 3, 4, 5]
    for r in rows:
        for k in ("disturbance_rms_m_s2", "measured_rms_rad", "model_rad", "paper_measured_rad",
                  "paper_model_rad"):
            assert isinstance(r[k], float) and r[k] > 0
    assert (tmp_path / "r" / "table1.csv").is_file()
    # a second run refuses to overwrite, with one line and exit 2
    rc = main(["experiment", "table1", "--out", str(tmp_path / "r"), "--no-record"])
    err = capsys.readouterr().err
    assert rc == 2 and "exists" in err and err.count("\n") == 1


def test_cli_fig6_fig9_and_recording(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["experiment", "fig6", "--out", str(out)]) == 0
    assert main(["experiment", "fig9", "--out", str(out)]) == 0
    capsys.readouterr()
    for name in ("fig6.png", "fig6.csv", "fig9.png", "fig9.csv"):
        assert (out / name).stat().st_size > 1000
    head = (out / "fig6.csv").read_text().splitlines()[1]
    assert head == "frequency_hz,t_no_demod_rad_per_m_s2,t_demod_rad_per_m_s2"


def test_cli_sweep_records_and_reads_back(tmp_path, capsys):
    from vmeter.io import open_recording

    out = tmp_path / "s"
    rc = main(["experiment", "sweep", "--f1", "60", "--f2", "120", "--duration", "8",
               "--out", str(out), "--json", "--no-progress"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["amplitude_m_s2"] > 0 and "sweep_max_abs_error_db" in s
    rec = open_recording(out / "recordings" / "sweep.mcap")
    assert rec.duration_s() > 8
    assert (out / "recordings" / "sweep-noise.mcap").is_file()


@pytest.mark.parametrize("argv,needle", [
    (["experiment", "sweep", "--duration", "-5"], "--duration"),
    (["experiment", "table1", "--duration", "1e12"], "292 years"),
    (["experiment", "sweep", "--seed", "-5"], "--seed"),
    (["experiment", "sweep", "--f1", "50", "--f2", "20"], "--f2"),
    (["experiment", "sweep", "--amplitude", "0"], "--amplitude"),
    (["experiment", "table1", "--periods", "0"], "--periods"),
    (["experiment", "sweep", "--f2", "6000"], "--f2"),
    (["experiment", "nosuch"], "invalid choice"),
])
def test_cli_bad_input_one_line_exit_2(argv, needle, tmp_path, capsys):
    try:
        rc = main(argv + ["--out", str(tmp_path / "x"), "--no-record"])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_cli_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("keep")
    assert main(["experiment", "fig6", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert f.read_text() == "keep"
