"""``vmeter view`` shows what a recording holds: a floor log gets the floor layout with the
numbers ``vmeter site`` prints, a real meter's log the meter panels it can fill, and no panel
of the blueprint points at an entity without data (read back with Rerun's own reader)."""

from __future__ import annotations

import json
import uuid

import numpy as np
import pytest
from rerun.chunk import RrdReader

from vmeter.cli import main
from vmeter.instrument.block import AXES
from vmeter.view import layout as L


def write_floor_csv(path, fs_hz: float = 1000.0, duration_s: float = 60.0, seed: int = 1,
                    axes=("ax", "ay", "az")):
    """A floor survey as an accelerometer logger writes it: a time column and PSD-shaped noise
    (flat, 1–400 Hz, 0.05 m/s² RMS) on each axis, with an offset on y and 1 g on z."""
    from dsp.generators import PsdNoise
    from vmeter.frequency.transfer import flat_psd

    n = int(fs_hz * duration_s)
    f, p = flat_psd(0.05, 1.0, 400.0, 50)
    offset = {"ax": 0.0, "ay": 0.02, "az": 9.81}
    cols = [np.arange(n) / fs_hz] + [PsdNoise(f, p, fs_hz, seed=seed + i).generate(n)
                                     + offset[a] for i, a in enumerate(axes)]
    np.savetxt(path, np.column_stack(cols), delimiter=",", fmt="%.9g",
               header=",".join(["t", *axes]), comments="")
    return path


# ------------------------------------------------------------------ reading the .rrd back

#: Archetypes that carry data (a SeriesLines style alone does not).
_DATA = ("Scalars:", "TextLog:", "TextDocument:", "LineStrips2D:", "LineStrips3D:",
         "Points2D:", "Points3D:")


def entities_with_data(path) -> set[str]:
    """Entity paths of the recording that hold data: a data archetype's column, or (static)
    named values."""
    out = set()
    for ch in RrdReader(path).stream():
        names = [f.name for f in ch.to_record_batch().schema]
        if any(n.startswith(_DATA) for n in names) or (
                ch.is_static and any(":" not in n and not n.startswith("rerun.")
                                     for n in names)):
            out.add(str(ch.entity_path))
    return out


def blueprint_views(path) -> list[tuple[str, str]]:
    """(class, origin) of every view reachable from the viewport of the file's last blueprint
    (the one made active last)."""
    r = RrdReader(path)
    comps: dict[str, dict] = {}
    for ch in r.stream(store=r.blueprints()[-1]):
        rb = ch.to_record_batch()
        d = comps.setdefault(str(ch.entity_path), {})
        for n in rb.schema.names:
            if ":" in n:
                d[n] = rb.column(n).to_pylist()[-1]
    root = uuid.UUID(bytes=bytes(comps["/viewport"]["ViewportBlueprint:root_container"][0]))
    views, todo = [], [f"container/{root}"]
    while todo:
        item = todo.pop()
        c = comps["/" + item]
        if item.startswith("view/"):
            views.append((c["ViewBlueprint:class_identifier"][0],
                          c["ViewBlueprint:space_origin"][0]))
        else:
            todo.extend(c["ContainerBlueprint:contents"])
    return views


def covered(origin: str, have: set[str]) -> bool:
    return any(p == "/" + origin or p.startswith("/" + origin + "/") for p in have)


def static_values(path, entity: str) -> dict:
    for ch in RrdReader(path).stream():
        if str(ch.entity_path) == entity and ch.is_static:
            rb = ch.to_record_batch()
            return {n: rb.column(n).to_pylist()[-1] for n in rb.schema.names
                    if not n.startswith("rerun.")}
    raise KeyError(entity)


def scalars(path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    parts = []
    for ch in RrdReader(path).stream():
        if str(ch.entity_path) == entity and not ch.is_static:
            rb = ch.to_record_batch()
            if "Scalars:scalars" in rb.schema.names:
                parts.append((rb.column(L.TIMELINE).cast("int64").to_numpy(),
                              np.array(rb.column("Scalars:scalars").to_pylist(), float)))
    t = np.concatenate([p[0] for p in parts])
    v = np.concatenate([p[1] for p in parts])
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def text_log(path, entity: str) -> list[str]:
    out = []
    for ch in RrdReader(path).stream():
        if str(ch.entity_path) == entity:
            rb = ch.to_record_batch()
            if "TextLog:text" in rb.schema.names:
                out += [r[0] for r in rb.column("TextLog:text").to_pylist()]
    return out


def assert_every_panel_has_data(rrd):
    assert len(RrdReader(rrd).blueprints()) == 1  # one layout, chosen before the view opened
    have = entities_with_data(rrd)
    views = blueprint_views(rrd)
    assert views
    empty = [v for v in views if not covered(v[1], have)]
    assert not empty, (empty, sorted(have))
    return views, have


#: Entities only a simulated run has: a floor log or a meter's log must not show them.
RUN_ONLY = [L.DRIVE_FREQ, L.DRIVE_GAIN, L.DRIVE_LOCK, L.DENSITY, L.CASING,
            L.tube_path("total", "line")]


# ------------------------------------------------------------------ a floor log

def _site_json(capsys, rec, axis):
    capsys.readouterr()
    assert main(["site", str(rec), "--axis", axis, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def floor(tmp_path_factory):
    from vmeter.io.importer import import_file

    d = tmp_path_factory.mktemp("floor")
    rec = d / "floor.mcap"
    import_file(write_floor_csv(d / "floor.csv"), rec, say=lambda *_: None)
    rrd = d / "floor.rrd"
    assert main(["view", str(rec), "--save", str(rrd)]) == 0
    return rec, rrd


def test_floor_log_gets_the_floor_layout_and_no_meter_panel(floor):
    _, rrd = floor
    views, have = assert_every_panel_has_data(rrd)
    origins = {o for _, o in views}
    assert origins == {L.CASING_ABOUT_MEAN, L.FLOOR_SUMMARY, L.FLOOR_WARNINGS, L.FLOOR_PSD,
                       L.FLOOR_CUM}
    assert not any(covered(p, have) for p in RUN_ONLY + [L.RAW_S1, L.DPHI, L.FLOW_READING])
    # only the recorded axes, no stand-ins
    assert {p for p in have if p.startswith("/" + L.CASING_ABOUT_MEAN)} == {
        "/" + L.casing_axis_path(a) for a in ("ax", "ay", "az")}
    # the PSD plot holds each axis's PSD and the VC curves, by name
    from vmeter.floor import CURVES

    psd = {p.rsplit("/", 1)[1].split("_", 1)[1] for p in have
           if p.startswith(f"/{L.FLOOR_PSD}/") and p[len(L.FLOOR_PSD) + 2].isdigit()}
    assert psd == {"ax", "ay", "az"} | {c.replace("-", "_") for c in CURVES}


def test_floor_figures_equal_site_json(floor, capsys):
    """The numbers logged for each axis are those ``vmeter site --axis A --json`` prints for
    the same file and design (1e-9), and the acceleration is the recorded one minus site's
    mean."""
    from vmeter.io import open_recording

    rec, rrd = floor
    t_rec, a0, _ = open_recording(rec).acceleration()
    warned = []
    for axis in ("ax", "ay", "az"):
        doc = _site_json(capsys, rec, axis)
        d = doc["designs"][0]
        warned += [f"{w['code']}: {w['message']}" for w in doc["warnings"] + d["warnings"]]
        got = static_values(rrd, "/" + L.floor_values_path(axis))
        want = {"mean_m_s2": [doc["mean_m_s2"]], "rms_m_s2": [doc["rms_m_s2"]],
                "rms_ci95_m_s2": doc["rms_ci95_m_s2"], "vc_margin": [doc["vc_margin"]],
                "sigma_dphi_rad": [d["sigma_dphi_rad"]],
                "sigma_dphi_ci95_rad": d["sigma_dphi_ci95_rad"],
                "flow_error_g_h": [d["flow_error_g_h"]],
                "flow_error_g_h_ci95": d["flow_error_g_h_ci95"],
                "error_band_hz": d["error_band_hz"]}
        for k, v in want.items():
            assert got[k] == pytest.approx(v, rel=1e-9, abs=0.0), (axis, k)
        t, v = scalars(rrd, "/" + L.casing_axis_path(axis))
        np.testing.assert_array_equal(t, t_rec)
        np.testing.assert_allclose(v[:, 0], a0[:, AXES.index(axis)] - doc["mean_m_s2"],
                                   rtol=0, atol=1e-12)
        assert abs(np.mean(v[:, 0])) < 1e-9  # about its mean: no DC line
    summary = static_values(rrd, "/" + L.FLOOR_SUMMARY)["TextDocument:text"][0]
    doc = _site_json(capsys, rec, "az")
    assert f"{doc['mean_m_s2']:.4g} m/s²" in summary and doc["vc_class"] in summary
    # the warnings panel: site's findings for every axis, each once, with their codes
    assert text_log(rrd, "/" + L.FLOOR_WARNINGS) == (
        list(dict.fromkeys(warned)) or ["no warnings: the log supports every figure"])


def test_design_flag_gives_sites_figures_for_that_design(floor, tmp_path, capsys):
    """``view --design`` assesses the log for another design, as ``site --design`` does."""
    from conftest import design_2k

    rec, _ = floor
    toml = tmp_path / "d2k.toml"
    toml.write_text(design_2k().to_toml())
    rrd = tmp_path / "d2k.rrd"
    assert main(["view", str(rec), "--design", str(toml), "--save", str(rrd)]) == 0
    capsys.readouterr()
    assert main(["site", str(rec), "--design", str(toml), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)["designs"][0]
    got = static_values(rrd, "/" + L.floor_values_path("ay"))
    assert got["sigma_dphi_rad"][0] == pytest.approx(d["sigma_dphi_rad"], rel=1e-9)
    assert got["sigma_dphi_ci95_rad"] == pytest.approx(d["sigma_dphi_ci95_rad"], rel=1e-9)
    assert len(RrdReader(rrd).blueprints()) == 1  # the floor layout only


def test_phone_log_shows_why_the_error_cannot_be_told(tmp_path, capsys):
    """A 100 Hz log (Nyquist below the design's error band): no cumulative σ_Δφ panel, the
    summary says it cannot be told, the warnings panel holds site's findings with codes."""
    from vmeter.io.importer import import_file

    rec = tmp_path / "phone.mcap"
    import_file(write_floor_csv(tmp_path / "phone.csv", fs_hz=100.0, duration_s=60.0,
                                axes=("ay",)), rec, say=lambda *_: None)
    rrd = tmp_path / "phone.rrd"
    assert main(["view", str(rec), "--save", str(rrd)]) == 0
    views, have = assert_every_panel_has_data(rrd)
    assert L.FLOOR_CUM not in {o for _, o in views}
    assert not covered(L.FLOOR_CUM, have)
    doc = _site_json(capsys, rec, "ay")
    d = doc["designs"][0]
    assert d["sigma_dphi_rad"] is None
    lines = text_log(rrd, "/" + L.FLOOR_WARNINGS)
    want = [f"{w['code']}: {w['message']}" for w in doc["warnings"] + d["warnings"]]
    assert lines == list(dict.fromkeys(want)) and any(ln.startswith("bandwidth: ") for ln in lines)
    summary = static_values(rrd, "/" + L.FLOOR_SUMMARY)["TextDocument:text"][0]
    assert "cannot be told from this log (bandwidth)" in summary
    vals = static_values(rrd, "/" + L.floor_values_path("ay"))
    assert np.isnan(vals["sigma_dphi_rad"][0])
    assert vals["rms_m_s2"][0] == pytest.approx(doc["rms_m_s2"], rel=1e-9)


def test_floor_rrd_viewed_again_keeps_the_floor_layout(floor, tmp_path):
    _, rrd = floor
    again = tmp_path / "again.rrd"
    assert main(["view", str(rrd), "--save", str(again)]) == 0
    views, _ = assert_every_panel_has_data(again)
    assert {o for _, o in views} == {o for _, o in blueprint_views(rrd)}


# ------------------------------------------------------------------ a real meter's log

@pytest.fixture(scope="module")
def meter_log(tmp_path_factory):
    """A 2 kHz run shaken along y, recorded, and the lab log of it (s1, s2 and the casing
    acceleration only), written by the mcap library (tests/_strip.py)."""
    from _strip import strip_recording
    from conftest import design_2k

    from vmeter.app import RunRequest, execute_run
    from vmeter.frequency import transfer

    tmp = tmp_path_factory.mktemp("meterlog")
    native = tmp / "native.mcap"
    execute_run(RunRequest(design=design_2k(), duration_s=8.0, psd=transfer.flat_psd(0.03),
                           seed=5, record=native, progress=False))
    log = strip_recording(native, tmp / "lab-log.mcap", ["/meter/sensors", "/casing/accel"])
    rrd = tmp / "lab-log.rrd"
    assert main(["view", str(log), "--save", str(rrd)]) == 0
    return native, log, rrd


def test_real_meter_log_gets_the_panels_it_can_fill(meter_log):
    _, _, rrd = meter_log
    views, have = assert_every_panel_has_data(rrd)
    origins = {o for _, o in views}
    # (the warnings panel only when the log's acceleration has findings: then it holds them)
    assert origins - {L.EVENTS} == {"raw", "demod", L.DPHI, "flow", L.CASING_ABOUT_MEAN,
                                    L.TRANSMISSIBILITY, L.PSD, L.CUM_RMS}
    assert not any(covered(p, have) for p in RUN_ONLY)
    assert covered(L.FLOW_READING, have)
    assert not covered(L.FLOW_TRUE, have)  # the log records none: no made-up "true" flow


def test_real_meter_log_dphi_is_the_meters_own(meter_log):
    """Δφ demodulated offline from the log's s1, s2 against the meter's own Δφ (recorded by
    its demodulator while it ran): the same RMS after settling within 1 %, and in step."""
    from vmeter.instrument.meter import settle_time_s
    from vmeter.io import open_recording

    native, log, rrd = meter_log
    rec = open_recording(native)
    d = rec.stream("reading")
    t_out, dphi = d["t_ns"], d["dphi_rad"]
    t, v = scalars(rrd, "/" + L.DPHI)
    from conftest import design_2k

    t0 = int(rec.topics()["/meter/sensors"]["t0_ns"]) + settle_time_s(design_2k()) * 1e9
    sel = t >= t0
    mine = v[sel, 0] / L.MRAD_PER_RAD
    ref = np.interp(t[sel], t_out, dphi)
    assert np.sqrt(np.mean(mine ** 2)) == pytest.approx(np.sqrt(np.mean(ref ** 2)), rel=0.01)
    assert np.corrcoef(mine, ref)[0, 1] > 0.99
    # the sensors are the log's, every sample
    s = open_recording(log).stream("sensors")
    ts, s1 = scalars(rrd, "/" + L.RAW_S1)
    np.testing.assert_array_equal(ts, s["t_ns"])
    np.testing.assert_array_equal(s1[:, 0], s["s1_m"] * L.UM_PER_M)


def test_noise_as_sensors_gets_no_flow_panel_and_says_why(tmp_path):
    """Accelerometer noise mapped as s1, s2: no plausible drive, so no Δφ and no flow panel;
    the warnings panel says implausible_drive."""
    from vmeter.io.importer import import_file

    n, fs = 20000, 2000.0
    rng = np.random.default_rng(4)
    src = tmp_path / "noise.csv"
    np.savetxt(src, np.column_stack([np.arange(n) / fs, rng.normal(0, 1e-6, n),
                                     rng.normal(0, 1e-6, n)]), delimiter=",", fmt="%.9g",
               header="t,s1,s2", comments="")
    rec = tmp_path / "noise.mcap"
    import_file(src, rec, say=lambda *_: None)
    rrd = tmp_path / "noise.rrd"
    assert main(["view", str(rec), "--save", str(rrd)]) == 0
    views, have = assert_every_panel_has_data(rrd)
    origins = {o for _, o in views}
    assert "raw" in origins and L.EVENTS in origins
    assert not origins & {L.DPHI, "flow", "demod"}
    assert not covered(L.DPHI, have)
    lines = text_log(rrd, "/" + L.EVENTS)
    assert len(lines) == 1 and lines[0].startswith("implausible_drive: ")


# ------------------------------------------------------------------ a simulated run

def test_simulated_run_keeps_the_full_layout(tmp_path):
    from conftest import design_2k

    from vmeter.app import RunRequest, execute_run

    rec = tmp_path / "run.mcap"
    execute_run(RunRequest(design=design_2k(), duration_s=2.0, seed=1, record=rec,
                           progress=False))
    rrd = tmp_path / "run.rrd"
    assert main(["view", str(rec), "--save", str(rrd)]) == 0
    views = blueprint_views(rrd)
    origins = {o for _, o in views}
    assert origins == {"raw", "demod", L.DRIVE_FREQ, L.DRIVE_GAIN, L.DRIVE_LOCK, "density",
                       L.DPHI, "flow", L.CASING, L.EVENTS, L.TUBE, L.TRANSMISSIBILITY, L.PSD,
                       L.CUM_RMS}
    have = entities_with_data(rrd)
    for p in (L.RAW_S1, L.Y_ACT, L.DRIVE_FREQ, L.DRIVE_LOCK, L.DPHI, L.FLOW_READING, L.CASING,
              L.tube_path("total", "line"), L.TRANSMISSIBILITY):
        assert covered(p, have), p


def test_floor_log_too_short_to_assess_is_shown_as_recorded(tmp_path, capsys):
    """Ten samples: no PSD (site refuses it), so no figures; the view says why in one
    warning line and shows the samples alone, as recorded, in the one panel that has data."""
    from vmeter.io.importer import import_file

    rec = tmp_path / "short.mcap"
    import_file(write_floor_csv(tmp_path / "short.csv", fs_hz=100.0, duration_s=0.1,
                                axes=("ay",)), rec, say=lambda *_: None)
    rrd = tmp_path / "short.rrd"
    capsys.readouterr()
    assert main(["view", str(rec), "--save", str(rrd)]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert len(err) == 1 and "no floor assessment" in err[0] and "10 acceleration" in err[0]
    views, have = assert_every_panel_has_data(rrd)
    assert {o for _, o in views} == {L.CASING_ABOUT_MEAN}
    assert not covered(L.FLOOR, have)
    style = static_values(rrd, "/" + L.casing_axis_path("ay"))
    assert style["SeriesLines:names"] == ["ay as recorded"]
    from vmeter.io import open_recording

    _, a0, _ = open_recording(rec).acceleration()
    t, v = scalars(rrd, "/" + L.casing_axis_path("ay"))
    np.testing.assert_array_equal(v[:, 0], a0[:, AXES.index("ay")])
