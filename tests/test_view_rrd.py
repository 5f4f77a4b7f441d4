"""vmeter.view: what goes into an .rrd equals what the blocks hold (read back independently)."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

from vmeter.instrument.block import AXES, synthetic_blocks
from vmeter.model.design import default_design
from vmeter.view import TubeGeometry, ViewError, open_view
from vmeter.view import layout as L
from vmeter.view.meter_view import decimation_step, keep_mask


def make_geometry(n_nodes: int = 60, n_modes: int = 12) -> TubeGeometry:
    """The default design's path resampled by arc length, with smooth made-up mode shapes."""
    d = default_design()
    path = d.path()
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, s[-1], n_nodes)
    nodes = np.column_stack([np.interp(u, s, path[:, i]) for i in range(3)])
    xi = u / s[-1]
    modes = np.zeros((n_modes, n_nodes, 3))
    for i in range(n_modes):
        # clamped at both ends, out of plane (y) with i+1 half waves, a little in-plane (x)
        modes[i, :, 1] = np.sin((i + 1) * np.pi * xi) * 1e-3
        modes[i, :, 0] = 0.2 * np.sin((i + 2) * np.pi * xi) * 1e-3
    return TubeGeometry(nodes, modes, np.asarray(d.sensors.points_m),
                        np.asarray(d.actuator.points_m))


def read_rrd(path):
    """{entity path: (times ns, list of row values)} for every non-static chunk, time-sorted."""
    out: dict[str, list] = {}
    static: dict[str, dict] = {}
    for ch in RrdReader(path).stream():
        rb = ch.to_record_batch()
        names = [f.name for f in rb.schema]
        if ch.is_static:
            static.setdefault(ch.entity_path, {}).update(
                {n: rb.column(n).to_pylist() for n in names if ":" in n})
            continue
        t = rb.column(L.TIMELINE).cast("int64").to_numpy()
        for n in names:
            if ":" in n:
                out.setdefault((ch.entity_path, n), []).append((t, rb.column(n).to_pylist()))
    merged = {}
    for key, parts in out.items():
        t = np.concatenate([p[0] for p in parts])
        rows = [r for p in parts for r in p[1]]
        order = np.argsort(t, kind="stable")
        merged[key] = (t[order], [rows[i] for i in order])
    return merged, static


def scal(data, entity):
    t, rows = data[("/" + entity, "Scalars:scalars")]
    return t, np.array(rows, dtype=np.float64)


@pytest.fixture(scope="module")
def blocks():
    return synthetic_blocks(n_blocks=4, n=1000, fs_hz=10_000.0, decim=100, n_modes=12)


@pytest.fixture(scope="module")
def geometry():
    return make_geometry()


@pytest.fixture(scope="module")
def saved(tmp_path_factory, blocks, geometry):
    path = tmp_path_factory.mktemp("view") / "run.rrd"
    f = np.logspace(0, 3, 200)
    t_abs = 1e-2 / np.abs(1 - (f / 88.0) ** 2 + 0.01j)
    t_demod = t_abs / (1 + (np.abs(f - 88.0) / 5.0) ** 4)
    psd = np.full_like(f, 1e-4)
    cum = np.sqrt(np.concatenate([[0.0], np.cumsum(np.diff(f) * psd[1:])]))
    sink = open_view(save=path)
    sink.log_model(geometry, f, t_abs, t_demod, f, psd, cum)
    for b in blocks:
        sink.log_block(b)
    sink.close()
    return path, read_rrd(path)


def test_full_rate_streams_bit_for_bit(saved, blocks):
    _, (data, _) = saved
    t_all = np.concatenate([b.t_ns() for b in blocks])
    for entity, attr in ((L.RAW_S1, "s1_m"), (L.RAW_S2, "s2_m")):
        t, v = scal(data, entity)
        np.testing.assert_array_equal(t, t_all)
        want = np.concatenate([getattr(b, attr) for b in blocks]) * L.UM_PER_M
        np.testing.assert_array_equal(v[:, 0], want)
    t, a0 = scal(data, L.CASING)
    np.testing.assert_array_equal(t, t_all)
    np.testing.assert_array_equal(a0, np.concatenate([b.a0 for b in blocks]))
    assert a0.shape[1] == len(AXES)


def test_output_rate_streams_bit_for_bit(saved, blocks):
    _, (data, _) = saved
    t_out = np.concatenate([b.out_t_ns() for b in blocks])
    cat = {k: np.concatenate([getattr(b, k) for b in blocks]) for k in
           ("y_act", "y_cor", "drive_freq_hz", "drive_gain_nm", "locked", "dphi_rad",
            "flow_reading_kg_s")}
    checks = {
        L.DPHI: cat["dphi_rad"] * L.MRAD_PER_RAD,
        L.FLOW_READING: cat["flow_reading_kg_s"] * L.G_H_PER_KG_S,
        L.DRIVE_FREQ: cat["drive_freq_hz"],
        L.DRIVE_GAIN: cat["drive_gain_nm"] * L.UNM_PER_NM,
        L.DRIVE_LOCK: cat["locked"].astype(float),
    }
    for entity, want in checks.items():
        t, v = scal(data, entity)
        np.testing.assert_array_equal(t, t_out, err_msg=entity)
        np.testing.assert_array_equal(v[:, 0], want, err_msg=entity)
    for entity, z in ((L.Y_ACT, cat["y_act"]), (L.Y_COR, cat["y_cor"])):
        t, v = scal(data, entity)
        np.testing.assert_array_equal(t, t_out)
        np.testing.assert_array_equal(v[:, 0] + 1j * v[:, 1], z * L.UM_PER_M)
    # true flow at the output instants = the full-rate sample carrying the same time stamp
    t, v = scal(data, L.FLOW_TRUE)
    full_t = np.concatenate([b.t_ns() for b in blocks])
    full_q = np.concatenate([b.flow_true_kg_s for b in blocks])
    np.testing.assert_array_equal(v[:, 0], full_q[np.searchsorted(full_t, t)] * L.G_H_PER_KG_S)


def test_tube_follows_modal_coordinates(saved, blocks, geometry):
    _, (data, static) = saved
    t, strips = data[("/" + L.tube_path("total", "line"), "LineStrips3D:strips")]
    np.testing.assert_array_equal(t, np.concatenate([b.out_t_ns() for b in blocks]))
    z = np.concatenate([b.z_modal for b in blocks])
    pos = np.array([s[0] for s in strips])                    # (m, N, 3), float32
    d = pos - geometry.node_xyz_m[None]
    want = np.einsum("mi,inc->mnc", z, geometry.mode_shapes_xyz)
    # one exaggeration factor for the whole run: d = k · Σ z_i φ_i, peak = 12 % of the tube size
    k = np.sum(d * want) / np.sum(want * want)
    np.testing.assert_allclose(d, k * want, atol=2e-6 * geometry.size_m() + 1e-7)
    assert np.max(np.linalg.norm(d, axis=2)) == pytest.approx(
        0.12 * geometry.size_m(), rel=0.3)
    rest = static["/" + L.tube_path("total", "rest")]["LineStrips3D:strips"][0][0]
    np.testing.assert_allclose(np.array(rest), geometry.node_xyz_m, rtol=1e-6, atol=1e-9)


def test_events_and_spectra_and_blueprint(saved, blocks):
    path, (data, static) = saved
    t, rows = data[("/" + L.EVENTS, "TextLog:text")]
    evs = [e for b in blocks for e in b.events]
    assert list(t) == [e.t_ns for e in evs]
    assert rows[0][0].startswith(evs[0].kind)
    spectra = [p for p in static if p.startswith("/" + L.SPECTRA)]
    assert any("with_demodulation" in p for p in spectra)
    assert any(p.startswith("/" + L.PSD) for p in spectra)
    assert any(p.startswith("/" + L.CUM_RMS) for p in spectra)
    assert RrdReader(path).blueprints(), "the default blueprint goes into the file"
    assert not list(path.parent.glob(f".{path.name}*"))  # no temporary or lock file


def test_viewer_stream_is_thinned_to_recorded_samples(tmp_path, blocks):
    """The live stream keeps every k-th sample (≤ 1 kHz raw) — values and times unchanged."""
    import rerun as rr

    from vmeter.view.meter_view import MeterView

    rec = rr.RecordingStream("vmeter-test", recording_id="thin")
    rec.save(tmp_path / "thin.rrd")
    view = MeterView(rec, raw_max_hz=1000.0, out_max_hz=50.0)
    for b in blocks:
        view.log_block(b)
    rec.flush()
    rec.disconnect()
    data, _ = read_rrd(tmp_path / "thin.rrd")
    t, v = scal(data, L.RAW_S1)
    t_all = np.concatenate([b.t_ns() for b in blocks])
    s_all = np.concatenate([b.s1_m for b in blocks]) * L.UM_PER_M
    assert len(t) == len(t_all) // 10
    np.testing.assert_array_equal(t, t_all[::10])
    np.testing.assert_array_equal(v[:, 0], s_all[::10])
    t, _ = scal(data, L.DPHI)
    np.testing.assert_array_equal(t, np.concatenate([b.out_t_ns() for b in blocks])[1::2])


def test_merged_blocks_log_the_same_rows(tmp_path, blocks, saved):
    """A live viewer gets batches of blocks (merge_blocks): the same samples at the same times."""
    import rerun as rr

    from vmeter.view.meter_view import MeterView, merge_blocks

    merged = merge_blocks(blocks[1:])
    assert merged.n_samples == sum(b.n_samples for b in blocks[1:])
    rec = rr.RecordingStream("vmeter-test", recording_id="merged")
    rec.save(tmp_path / "merged.rrd")
    view = MeterView(rec)
    view.log_block(blocks[0])
    view.log_block(merged)
    rec.flush()
    rec.disconnect()
    data, _ = read_rrd(tmp_path / "merged.rrd")
    _, (want, _) = saved
    for entity in (L.RAW_S1, L.CASING, L.DPHI, L.FLOW_TRUE, L.Y_COR, L.DRIVE_LOCK):
        t, v = scal(data, entity)
        t0, v0 = scal(want, entity)
        np.testing.assert_array_equal(t, t0, err_msg=entity)
        np.testing.assert_array_equal(v, v0, err_msg=entity)
    t, rows = data[("/" + L.EVENTS, "TextLog:text")]
    assert list(t) == [e.t_ns for b in blocks for e in b.events]


def test_casing_stream_thinned_on_its_own(tmp_path, blocks):
    import rerun as rr

    from vmeter.view.meter_view import MeterView

    rec = rr.RecordingStream("vmeter-test", recording_id="casing")
    rec.save(tmp_path / "casing.rrd")
    view = MeterView(rec, raw_max_hz=1000.0, casing_max_hz=250.0)
    for b in blocks:
        view.log_block(b)
    rec.flush()
    rec.disconnect()
    data, _ = read_rrd(tmp_path / "casing.rrd")
    t_all = np.concatenate([b.t_ns() for b in blocks])
    a0 = np.concatenate([b.a0 for b in blocks])
    t, v = scal(data, L.CASING)
    np.testing.assert_array_equal(t, t_all[::40])
    np.testing.assert_array_equal(v, a0[::40])
    assert len(scal(data, L.RAW_S1)[0]) == len(t_all) // 10


@pytest.mark.parametrize("rate,limit,step", [(10_000, 1000, 10), (10_000, 3000, 4), (100, 1000, 1),
                                             (100, None, 1), (1000, 999.9, 2)])
def test_decimation_step(rate, limit, step):
    assert decimation_step(rate, limit) == step
    assert rate / step <= (limit or rate)


def test_keep_mask_any_split_same_samples():
    whole = keep_mask(0, 100, 1000, 7)
    parts = np.concatenate([keep_mask(k0 * 100, 100, n, 7)
                            for k0, n in ((0, 333), (333, 1), (334, 666))])
    np.testing.assert_array_equal(whole, parts)
    assert whole.sum() == len(range(0, 1000, 7))


def test_bad_save_paths(tmp_path):
    with pytest.raises(ViewError, match="must end in .rrd"):
        open_view(save=tmp_path / "x.mcap")
    with pytest.raises(ViewError, match="does not exist"):
        open_view(save=tmp_path / "nope" / "x.rrd")
    with pytest.raises(ViewError, match="expected a URL"):
        open_view(connect="localhost:9876")
