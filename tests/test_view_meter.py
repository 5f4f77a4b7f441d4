"""The real meter's view: ``vmeter run --save F.rrd`` holds exactly what the meter put out.

The ``.rrd`` is read back with ``rerun.chunk.RrdReader`` and compared with the blocks of an
independent in-process run of the same design, seed and casing PSD (``run_meter`` with an
``on_block`` hook), and with the ``--out F.npz`` the same command wrote.  The model spectra in
the file are mapped back from plot coordinates and compared with ``vmeter.frequency.transfer``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_view_rrd import read_rrd, scal

from vmeter.cli import main
from vmeter.frequency import transfer
from vmeter.frequency.transfer import flat_psd
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import PsdCasing, run_meter
from vmeter.model.design import default_design
from vmeter.psdfile import read_psd_csv, write_psd_csv
from vmeter.view import layout as L
from vmeter.view.plot2d import plot_ranges

DURATION_S = 3.0
SEED = 7


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("meter_view")
    psd_csv = write_psd_csv(d / "flat.csv", *flat_psd(0.149, 10.0, 500.0, 50))
    rrd, npz = d / "run.rrd", d / "run.npz"
    # the same run, independently, in this process: its blocks are the reference.  It goes
    # first, so that a cold numba cache is compiled here and not inside the CLI run's
    # realtime factor (test_summary_reports_lag_and_cpu failed when this file ran alone)
    design = default_design()
    f, p = read_psd_csv(psd_csv)
    meter = VirtualMeter(design, MeterConfig(seed=SEED))
    blocks = []
    run_meter(meter, DURATION_S, flow_kg_s=design.flow.mass_flow_kg_s,
              casing=PsdCasing(f, p, meter.fs_hz, axis="ay", seed=SEED),
              on_block=blocks.append)

    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["run", "--duration", str(DURATION_S), "--psd", str(psd_csv), "--no-record",
                   "--seed", str(SEED), "--save", str(rrd), "--out", str(npz), "--json"])
    assert rc == 0
    summary = json.loads(out.getvalue())
    data, static = read_rrd(rrd)
    return {"data": data, "static": static, "blocks": blocks, "meter": meter, "psd": (f, p),
            "npz": dict(np.load(npz)), "summary": summary, "rrd": rrd}


def _cat(blocks, name):
    return np.concatenate([getattr(b, name) for b in blocks])


def test_full_rate_streams_equal_the_meter(run):
    data, blocks = run["data"], run["blocks"]
    t_all = np.concatenate([b.t_ns() for b in blocks])
    assert t_all.size == round(DURATION_S * run["meter"].fs_hz)
    for entity, attr in ((L.RAW_S1, "s1_m"), (L.RAW_S2, "s2_m")):
        t, v = scal(data, entity)
        np.testing.assert_array_equal(t, t_all)
        np.testing.assert_array_equal(v[:, 0], _cat(blocks, attr) * L.UM_PER_M, err_msg=entity)
    t, a0 = scal(data, L.CASING)
    np.testing.assert_array_equal(t, t_all)
    np.testing.assert_array_equal(a0, _cat(blocks, "a0"))
    # the casing really was shaken (along ay only), and the sensors really move ~±70 µm
    assert np.std(a0[:, 1]) == pytest.approx(0.149, rel=0.15)
    assert not np.any(a0[:, [0, 2, 3, 4, 5]])
    s1 = scal(data, L.RAW_S1)[1][:, 0]
    assert 50 < np.max(np.abs(s1[len(s1) // 2:])) < 120


def test_output_rate_streams_equal_the_meter(run):
    data, blocks = run["data"], run["blocks"]
    t_out = np.concatenate([b.out_t_ns() for b in blocks])
    want = {
        L.DPHI: _cat(blocks, "dphi_rad") * L.MRAD_PER_RAD,
        L.FLOW_READING: _cat(blocks, "flow_reading_kg_s") * L.G_H_PER_KG_S,
        L.DRIVE_FREQ: _cat(blocks, "drive_freq_hz"),
        L.DRIVE_GAIN: _cat(blocks, "drive_gain_nm") * L.UNM_PER_NM,
        L.DRIVE_LOCK: _cat(blocks, "locked").astype(float),
    }
    for entity, w in want.items():
        t, v = scal(data, entity)
        np.testing.assert_array_equal(t, t_out, err_msg=entity)
        np.testing.assert_array_equal(v[:, 0], w, err_msg=entity)
    for entity, attr in ((L.Y_ACT, "y_act"), (L.Y_COR, "y_cor")):
        t, v = scal(data, entity)
        np.testing.assert_array_equal(t, t_out)
        np.testing.assert_array_equal(v[:, 0] + 1j * v[:, 1], _cat(blocks, attr) * L.UM_PER_M)
    # the drive locked during the run, and the file says so
    assert scal(data, L.DRIVE_LOCK)[1][-1, 0] == 1.0
    # the same command's .npz: the same reading and Δφ at the same instants
    npz = run["npz"]
    np.testing.assert_array_equal(np.round(npz["t_s"] * 1e9).astype(np.int64), t_out)
    np.testing.assert_array_equal(scal(data, L.FLOW_READING)[1][:, 0],
                                  npz["reading_kg_s"] * L.G_H_PER_KG_S)
    np.testing.assert_array_equal(scal(data, L.DPHI)[1][:, 0], npz["dphi_rad"] * L.MRAD_PER_RAD)
    t, q = scal(data, L.FLOW_TRUE)
    np.testing.assert_array_equal(q[:, 0], npz["flow_true_kg_s"] * L.G_H_PER_KG_S)
    events = [e for b in blocks for e in b.events]
    t, rows = data[("/" + L.EVENTS, "TextLog:text")]
    assert list(t) == [e.t_ns for e in events]
    assert [r[0].split(":")[0] for r in rows] == [e.kind for e in events]


def test_tube_moves_with_the_meter_modal_coordinates(run):
    data, blocks, meter = run["data"], run["blocks"], run["meter"]
    g = meter.model.geometry()
    t, strips = data[("/" + L.tube_path("total", "line"), "LineStrips3D:strips")]
    np.testing.assert_array_equal(t, np.concatenate([b.out_t_ns() for b in blocks]))
    pos = np.array([s[0] for s in strips], dtype=float)
    d = pos - g.node_xyz_m[None]
    want = g.displacement(_cat(blocks, "z_modal"))
    k = np.sum(d * want) / np.sum(want * want)            # one exaggeration for the run
    assert k > 1
    np.testing.assert_allclose(d, k * want, atol=1e-6 * g.size_m())     # float32 positions


def test_model_spectra_in_the_file_are_the_models(run):
    static, meter = run["static"], run["meter"]
    model = meter.model
    f, p = run["psd"]
    sigma = transfer.cumulative_sigma_dphi(model, f, p, "ay", demod=True) * L.MRAD_PER_RAD
    pts = np.array(static["/" + L.CUM_RMS + "/0_cumulative_RMS_of"]["LineStrips2D:strips"][0][0],
                   dtype=float)
    (lx0, lx1), (ybot, ytop) = plot_ranges([("", f, sigma, None)], "linear")
    f_back = 10 ** (lx0 + pts[:, 0] / L.PLOT_W * (lx1 - lx0))
    y_back = ytop - pts[:, 1] / L.PLOT_H * (ytop - ybot)
    np.testing.assert_allclose(f_back, f, rtol=1e-5)
    np.testing.assert_allclose(y_back, sigma, atol=1e-5 * ytop)
    # Eq 16 for the paper's flat 0.149 m/s² case: a few mrad (the paper: 3.5 mrad)
    assert 1.0 < sigma[-1] < 10.0
    fg = np.geomspace(5, 1000, 1500)
    t_dem = np.abs(transfer.transmissibility(model, fg, "ay")) * L.MRAD_PER_RAD
    pts = np.array(static["/" + L.TRANSMISSIBILITY + "/1_with_demodulation___LPF"]
                   ["LineStrips2D:strips"][0][0], dtype=float)
    # the drawn curve peaks where the model's |T_demod| does
    (lx0, lx1), _ = plot_ranges([("", fg, t_dem, None)], "db")
    f_plot = 10 ** (lx0 + pts[:, 0] / L.PLOT_W * (lx1 - lx0))
    f_peak = fg[np.argmax(t_dem)]
    assert f_plot[np.argmin(pts[:, 1])] == pytest.approx(f_peak, rel=0.01)


def test_summary_reports_lag_and_cpu(run):
    s = run["summary"]
    assert s["realtime_factor"] > 1                      # not paced: ran ahead of the clock
    assert s["realtime_lag_s"] < 0
    wall = s["duration_s"] / s["realtime_factor"]
    assert s["realtime_lag_s"] == pytest.approx(wall - DURATION_S, abs=0.05)
    assert 0 < s["cpu_s"] < 4 * wall
