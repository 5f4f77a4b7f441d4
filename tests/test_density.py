"""Density from the drive frequency and the drive-gain alarm (issue 13 item 2).

The references are independent of the calibration: the true density of each run (the design's
fluid), and for the alarm the damping ratio the run was given.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from vmeter.frequency import transfer
from vmeter.instrument.density import DensityCalibration, DriveGainAlarm, calibrate_density
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import run_meter
from vmeter.model import build_model, default_design
from vmeter.model.design import Damping


@pytest.fixture(scope="module")
def design():
    return default_design()


@pytest.fixture(scope="module")
def cal(design):
    return calibrate_density(design)


def test_two_point_line_reads_its_calibration_points_and_a_model_third(design, cal):
    assert cal.density_kg_m3(cal.f_lo_hz) == pytest.approx(1.2, abs=1e-9)
    assert cal.density_kg_m3(cal.f_hi_hz) == pytest.approx(998.0, rel=1e-12)
    # a third density, from the model's f₃ alone: 1/f² is linear in ρ (to the torsional inertia)
    f = transfer.actuation_frequency_hz(build_model(design.with_fluid(1500.0)))
    assert cal.density_kg_m3(f) == pytest.approx(1500.0, rel=1e-5)
    assert cal.f_hi_hz < cal.f_lo_hz  # water is heavier
    with pytest.raises(ValueError, match="method"):
        calibrate_density(design, method="guess")


@pytest.mark.slow
@pytest.mark.parametrize("rho", [500.0, 1110.0, 1500.0])
def test_density_read_in_time_domain_within_0p1_percent(design, cal, rho):
    meter = VirtualMeter(design.with_fluid(rho), MeterConfig(seed=3), density_calibration=cal)
    r = run_meter(meter, 7.0, flow_kg_s=2e-4)
    s = r.summary
    assert s.density_reading_kg_m3 == pytest.approx(rho, rel=1e-3)
    assert s.as_dict()["density_reading_kg_m3"] == s.density_reading_kg_m3
    assert not any(e.kind == "drive_gain_alarm" for e in r.events)
    # the output-rate series is really varying with the drive frequency (not a copy of ρ)
    sel = r.t_s > s.settle_s
    np.testing.assert_allclose(r.density_kg_m3[sel], cal.density_kg_m3(r.drive_freq_hz[sel]))
    assert 0 < np.std(r.density_kg_m3[sel]) < 0.002 * rho


@pytest.mark.slow
def test_meter_calibration_agrees_with_model_calibration(design, cal):
    """The factory way (runs on air and water) and the model's f₃ give the same line."""
    cm = calibrate_density(design, method="meter", duration_s=6.0)
    assert cm.method == "meter"
    for rho in (500.0, 1500.0):
        f = transfer.actuation_frequency_hz(build_model(design.with_fluid(rho)))
        assert cm.density_kg_m3(f) == pytest.approx(cal.density_kg_m3(f), rel=5e-4)
    assert cm.gain_hi_nm == pytest.approx(cal.gain_hi_nm, rel=0.01)


@pytest.mark.slow
def test_fluid_change_shows_in_density_within_2s(design):
    meter = VirtualMeter(design, MeterConfig(seed=4))
    r = run_meter(meter, 9.0, flow_kg_s=1e-4, fluid_changes=((5.0, "water"),))
    before = (r.t_s > 4.0) & (r.t_s < 5.0)
    assert np.mean(r.density_kg_m3[before]) == pytest.approx(1.2, abs=1.0)
    after = r.t_s >= 7.0
    assert np.all(np.abs(r.density_kg_m3[after] / 998.0 - 1) < 0.005)
    assert np.mean(r.density_kg_m3[after]) == pytest.approx(998.0, rel=1e-3)
    kinds = [e.kind for e in r.events]
    assert "fluid_change" in kinds and "drive_gain_alarm" not in kinds  # a transient is no alarm


@pytest.mark.slow
def test_drive_gain_alarm_on_raised_damping(design, cal):
    """Twice the damping needs twice the drive: the alarm fires; the nominal meter stays quiet."""
    damp = dataclasses.replace(design, damping=Damping(ratio=(0.010,)))
    meter = VirtualMeter(damp, MeterConfig(seed=5), density_calibration=cal)
    r = run_meter(meter, 6.0)
    alarms = [e for e in r.events if e.kind == "drive_gain_alarm"]
    assert len(alarms) == 1
    ratio = float(re.search(r"drive gain ([0-9.]+)x", alarms[0].detail).group(1))
    assert ratio == pytest.approx(2.0, rel=0.05)
    lock = next(e.t_ns for e in r.events if e.kind == "lock_acquired")
    assert alarms[0].t_ns >= lock


def test_gain_alarm_hold_and_hysteresis():
    cal = DensityCalibration(0.0, 1000.0, 90.0, 85.0, 1.0, 1.0)
    alarm = DriveGainAlarm(cal, band_rel=0.3, hold_samples=3)
    rho = np.full(12, 500.0)
    locked = np.ones(12, bool)
    gain = np.array([1.0, 1.5, 1.5, 1.0, 1.5, 1.5, 1.5, 1.5, 1.25, 1.1, 1.1, 1.1])
    ev = alarm.update(gain, locked, rho)
    # raised after 3 samples beyond ±30 % (index 6), cleared after 3 within ±24 % (index 11)
    assert [(j, k) for j, k, _ in ev] == [(6, "drive_gain_alarm"), (11, "drive_gain_normal")]
    # unlocked samples never count
    alarm = DriveGainAlarm(cal, band_rel=0.3, hold_samples=3)
    assert alarm.update(np.full(5, 2.0), np.array([1, 1, 0, 1, 1], bool), rho[:5]) == []


def test_run_json_reports_density(capsys, tmp_path):
    import json

    from vmeter.cli import main

    assert main(["run", "--duration", "5", "--fluid", "1110", "--no-record", "--json",
                 "--seed", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["density_reading_kg_m3"] == pytest.approx(1110.0, rel=1e-3)
