"""The reading's response to a flow step: the frequency-domain prediction
(vmeter.frequency.reading_response) against the time-domain virtual meter (plant, drive loop,
demodulator), and the filter's own rise time against scipy's sections filtering a step."""

import dataclasses

import numpy as np
import pytest
import scipy.signal as ss

from vmeter.frequency import transfer
from vmeter.frequency.demod_filter import leak_offsets_hz
from vmeter.frequency.reading_response import (
    filter_rise_time_s,
    reading_step_response,
    rise_time_10_90_s,
)
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import run_meter
from vmeter.model import build_model, default_design

T_STEP_S, F1, F2 = 4.0, 1e-4, 5e-4


def _design(cutoff, order, output_rate, notches=(), q=10.0, fluid="air"):
    d = default_design().with_fluid(fluid)
    return dataclasses.replace(d, electronics=dataclasses.replace(
        d.electronics, lpf_cutoff_hz=cutoff, lpf_order=order, output_rate_hz=output_rate,
        lpf_notches_hz=tuple(notches), lpf_notch_q=q))


def _meter_step(design, model, t_step_s):
    """The meter's reading after a flow step F1 → F2 at ``t_step_s``, normalised to 0 … 1,
    against the time from the step."""
    meter = VirtualMeter(design, MeterConfig(sensor_noise=False), model=model)
    r = run_meter(meter, t_step_s + 2.0, flow_kg_s=lambda t: np.where(t < t_step_s, F1, F2))
    sel = r.t_s >= t_step_s - 0.05
    return r.t_s[sel] - t_step_s, (r.reading_kg_s[sel] - F1) / (F2 - F1)


CASES = {
    "default filter": dict(cutoff=5.0, order=4, output_rate=100.0),
    "10 Hz, 2nd order": dict(cutoff=10.0, order=2, output_rate=1000.0),
    "notches at modes 1, 2": dict(cutoff=5.0, order=4, output_rate=1000.0, notches="leak2", q=5.0),
    "water, 2.5 Hz, 6th order": dict(cutoff=2.5, order=6, output_rate=1000.0, fluid="water"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_meter_flow_step_rise_time_matches_the_prediction(case):
    """Steps at four instants an eighth of a drive period apart: the image of the step at
    2·f₃ (the reading of a driven tube is periodic in time, not time-invariant) has phases
    0, π/2, π, 3π/2 in them and cancels in their mean, which is the prediction's (time-invariant)
    step response.  Its 10–90 % rise time is within 2 % of the prediction's, and so is each
    step's when the low-pass keeps the image out."""
    kw = dict(CASES[case])
    if kw.get("notches") == "leak2":
        kw["notches"] = leak_offsets_hz(build_model(_design(5.0, 4, 1000.0)))[:2]
    d = _design(**kw)
    m = build_model(d)
    pred = reading_step_response(m)
    f_drive = transfer.actuation_frequency_hz(m, F1)
    t_grid = np.arange(-0.02, 1.5, 1.0 / d.electronics.output_rate_hz / 4)
    curves, rises = [], []
    for k in range(4):
        t, y = _meter_step(d, m, T_STEP_S + k / (8.0 * f_drive))
        curves.append(np.interp(t_grid, t, y))
        rises.append(rise_time_10_90_s(t[t > 0], y[t > 0]))
    rise_mean = rise_time_10_90_s(t_grid, np.mean(curves, axis=0))
    assert abs(rise_mean / pred.rise_time_s - 1) < 0.02, (rise_mean, pred.rise_time_s, rises)
    if case != "10 Hz, 2nd order":  # the image lies under this low-pass's skirt
        for r in rises:
            assert abs(r / pred.rise_time_s - 1) < 0.02, (rises, pred.rise_time_s)
    # the filter alone would not say it: the tube's dynamics shape the reading too
    assert abs(filter_rise_time_s(d.electronics) / pred.rise_time_s - 1) > 0.003


def test_filter_rise_time_is_that_of_scipys_sections_filtering_a_step():
    for cutoff, order, notches, q in ((5.0, 4, (), 10.0), (3.0, 6, (43.4, 46.0), 5.0),
                                      (20.0, 1, (), 10.0)):
        d = _design(cutoff, order, 1000.0, notches, q)
        fs = d.electronics.fs_hz
        sos = ss.butter(order, cutoff, fs=fs, output="sos")
        for f0 in notches:
            sos = np.vstack([sos, ss.tf2sos(*ss.iirnotch(f0, q, fs=fs))])
        n = int(40 * fs / cutoff)
        y = ss.sosfilt(sos, np.ones(n))
        t = np.arange(n) / fs
        lo, hi = (np.flatnonzero(y >= level)[0] for level in (0.1, 0.9))
        ref = (hi - (y[hi] - 0.9) / (y[hi] - y[hi - 1])) / fs - (lo - (y[lo] - 0.1) / (y[lo] - y[lo - 1])) / fs
        assert abs(filter_rise_time_s(d.electronics) - ref) < 1e-3 / cutoff
        assert abs(rise_time_10_90_s(t, y) - ref) < 1e-9



def test_the_apis_rise_time_is_the_meters():
    import vmeter

    d = default_design().with_fluid("water")
    t, y = _meter_step(d, build_model(d), T_STEP_S)
    got = vmeter.Model(d).rise_time_s()
    assert abs(rise_time_10_90_s(t[t > 0], y[t > 0]) / got - 1) < 0.02


@pytest.mark.slow
def test_a_dual_tube_meters_flow_step_matches_the_prediction():
    """The shipped dual-tube design: the meter's four flow steps (optimize's step check)
    against the prediction, within 2 %."""
    from pathlib import Path

    import vmeter
    from vmeter.model import load_design
    from vmeter.studies.optimize import step_check

    d = load_design(Path(vmeter.__file__).parent / "designs" / "dual.toml")
    r = step_check(d)
    assert abs(r["simulated_rise_s"] / r["predicted_rise_s"] - 1) < 0.02, r
