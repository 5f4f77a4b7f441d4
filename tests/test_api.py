"""The Python API (``vmeter.load_design``, ``Model``, ``run``, ``open_recording``,
``import_file``, ``analyze``, ``site``) against the command line's ``--json`` answers for the
same inputs, and against closed forms where there are any."""

from __future__ import annotations

import doctest
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vmeter
from vmeter.cli import main
from vmeter.cli._flags import flagged
from vmeter.errors import DesignError, InputDataError, RecordingError

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "recordings" / "table1-exp1.mcap"
WATER = ["--fluid", "water", "--flow", "1e-4"]


def _cli_json(capsys, *argv):
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 0
    return json.loads(capsys.readouterr().out)


def _plain(obj):
    """``obj`` as the command line's JSON would hold it (NaN as null, numpy as plain)."""
    from vmeter.files import dumps_json

    return json.loads(dumps_json(obj))


@pytest.fixture(scope="module")
def water_model():
    return vmeter.Model(vmeter.load_design(fluid="water", mass_flow_kg_s=1e-4))


def test_the_api_is_the_package():
    assert sorted(vmeter.__all__) == sorted(["Model", "analyze", "import_file", "load_design",
                                             "open_recording", "run", "site"])
    for name in vmeter.__all__:
        assert "Examples\n" in getattr(vmeter, name).__doc__, name
    assert (ROOT / "vmeter" / "py.typed").is_file()


def test_help_lists_the_api_and_import_stays_light():
    code = ("import sys, vmeter; heavy = [m for m in ('numpy', 'scipy', 'numba', 'vmeter.model')"
            " if m in sys.modules]; print('HEAVY', heavy); help(vmeter)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PAGER": "cat", "PATH": "/usr/bin:/bin", "TERM": "dumb"},
                         cwd=ROOT).stdout
    assert "HEAVY []" in out
    for name in vmeter.__all__:
        assert f"\n    {name}" in out or f" {name}(" in out, name


@pytest.mark.parametrize("module", ["vmeter", "vmeter.api"])
def test_the_examples_run(module, monkeypatch):
    """The docstrings' examples are doctests (they read the shipped recording by its path)."""
    import importlib

    monkeypatch.chdir(ROOT)
    res = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert res.attempted >= (3 if module == "vmeter" else 20) and res.failed == 0, res


def test_load_design_matches_its_parts():
    d = vmeter.load_design(fluid=850.0, mass_flow_kg_s=2e-4)
    assert d.fluid.density_kg_m3 == 850.0 and d.flow.mass_flow_kg_s == 2e-4
    assert vmeter.load_design().flow.mass_flow_kg_s == 0.0
    with pytest.raises(DesignError):
        vmeter.load_design(fluid="syrup")


def test_model_is_vmeter_modes(water_model, capsys):
    cli = _cli_json(capsys, "modes", "--json", *WATER)
    m = water_model
    assert [x["frequency_zero_flow_hz"] for x in cli["modes"]] == pytest.approx(
        [x.frequency_hz for x in m.modes], rel=1e-12)
    at = m.modes_at_flow()
    assert [x["frequency_hz"] for x in cli["modes"]] == pytest.approx(list(at.frequency_hz),
                                                                      rel=1e-12)
    assert [x["role"] for x in cli["modes"]] == [x.role for x in m.modes]
    assert cli["actuation_frequency_hz"] == pytest.approx(m.actuation_frequency_hz(), rel=1e-12)
    assert cli["sensitivity_rad_s_kg"] == pytest.approx(m.sensitivity(), rel=1e-12)


def test_transmissibility_is_vmeter_response(water_model, capsys):
    cli = _cli_json(capsys, "response", "--json", "--axis", "az", "--fmin", "5", "--fmax", "400",
                    "--points", "60", *WATER)
    f = np.asarray(cli["frequency_hz"])
    assert np.abs(water_model.transmissibility(f, "az", demod=False)) * 1e3 == pytest.approx(
        cli["t_mrad"], rel=1e-12)
    assert np.abs(water_model.transmissibility(f, "az")) * 1e3 == pytest.approx(
        cli["t_demod_mrad"], rel=1e-12, abs=1e-300)


def test_sigma_dphi_is_vmeter_estimate(water_model, capsys):
    cli = _cli_json(capsys, "estimate", "--json", "--rms", "0.05", *WATER)
    f = np.linspace(10.0, 500.0, 4000)  # the flat 10-500 Hz spectrum of --rms (Table 1's band)
    sigma = water_model.sigma_dphi(f, np.full(f.size, 0.05 ** 2 / 490.0))
    assert sigma == pytest.approx(cli["sigma_dphi_rad"], rel=1e-9)
    assert sigma / water_model.sensitivity() == pytest.approx(cli["sigma_flow_kg_s"], rel=1e-9)


@pytest.mark.parametrize("f0_offset_hz, demod", [(-50.0, False), (2.0, True), (150.0, False)])
def test_sigma_of_a_narrow_band_is_t_times_its_rms(water_model, f0_offset_hz, demod):
    """Closed form of Eq 16 for a band too narrow for |T| to change: σ = |T(f0)|·a_rms."""
    f0 = water_model.actuation_frequency_hz() + f0_offset_hz
    half, a_rms = 1e-3, 0.02
    f = np.linspace(f0 - half, f0 + half, 41)
    sigma = water_model.sigma_dphi(f, np.full(f.size, a_rms ** 2 / (2 * half)), demod=demod)
    t0 = abs(water_model.transmissibility([f0], demod=demod)[0])
    assert sigma == pytest.approx(t0 * a_rms, rel=1e-4)


def test_a_dry_tube_has_no_sensitivity():
    with pytest.raises(DesignError, match="no fluid"):
        vmeter.Model(vmeter.load_design(fluid="none")).sensitivity()


def test_run_is_vmeter_run(capsys, tmp_path):
    """The arrays and summary of :func:`vmeter.run` are ``vmeter run --json``'s run, and its
    reading is the flow: mean Δφ / Φ after settling is S of Eq 12 (time domain against
    frequency domain)."""
    psd = tmp_path / "floor.csv"
    f = np.linspace(5.0, 300.0, 60).tolist()
    psd.write_text("frequency_hz,psd\n" + "".join(f"{a!r},{1e-6!r}\n" for a in f))
    cli = _cli_json(capsys, "run", "--json", "--duration", "6", "--seed", "3", "--no-record",
                    "--psd", psd, *WATER)
    design = vmeter.load_design(fluid="water", mass_flow_kg_s=1e-4)
    r = vmeter.run(design, 6.0, psd=psd, seed=3)
    timing = {"realtime_factor", "realtime_lag_s", "cpu_s"}
    api = {k: v for k, v in _plain(r.summary.as_dict()).items() if k not in timing}
    assert api == {k: v for k, v in cli.items() if k in api}
    assert set(cli) - set(api) <= timing | {"compensate", "files"}
    rate = design.electronics.output_rate_hz
    assert r.t_s.size == round(6.0 * rate) and np.diff(r.t_s) == pytest.approx(1 / rate)
    for name in ("dphi_rad", "reading_kg_s", "flow_true_kg_s", "locked", "drive_freq_hz"):
        assert getattr(r, name).shape == r.t_s.shape, name
    settled = r.t_s >= r.summary.settle_s
    S = vmeter.Model(design).sensitivity()
    assert np.mean(r.dphi_rad[settled]) / 1e-4 == pytest.approx(S, rel=5e-3)
    assert np.mean(r.reading_kg_s[settled]) == pytest.approx(r.summary.reading_mean_kg_s,
                                                             rel=1e-9)


def test_run_records_and_open_recording_reads_it(capsys, tmp_path):
    rec = tmp_path / "run.mcap"
    r = vmeter.run(duration_s=1.0, record=rec, seed=2)
    info = _cli_json(capsys, "info", "--json", rec)
    opened = vmeter.open_recording(rec)
    assert opened.complete and info["complete"]
    assert opened.duration_s() == pytest.approx(info["duration_s"]) == pytest.approx(1.0)
    assert info["seed"] == 2 and r.t_s.size == round(1.0 * 100)
    with pytest.raises(RecordingError, match="exists"):
        vmeter.run(duration_s=1.0, record=rec)


@pytest.mark.parametrize("call, param", [
    (lambda m: vmeter.run(duration_s=0.0), "duration_s"),
    (lambda m: vmeter.run(duration_s=0.001), "duration_s"),  # not one output sample
    (lambda m: vmeter.run(duration_s=1.0, axis="up"), "axis"),
    (lambda m: vmeter.run(duration_s=1.0, compensate="magic"), "compensate"),
    (lambda m: vmeter.run(duration_s=1.0, compensate="model", youngs_error_rel=0.9),
     "youngs_error_rel"),
    (lambda m: vmeter.run(duration_s=1.0, youngs_error_rel=0.01), "youngs_error_rel"),
    (lambda m: vmeter.site("VC-C", axis="up"), "axis"),
    (lambda m: vmeter.site("VC-C", youngs_error_rel=float("nan"), compensate="model"),
     "youngs_error_rel"),
    (lambda m: m.transmissibility([10.0], axis="up"), "axis"),
    (lambda m: m.sigma_dphi([10.0, 5.0], [1.0, 1.0]), "psd"),
    (lambda m: m.sigma_dphi([10.0, 20.0], [1.0, -1.0]), "psd"),
])
def test_bad_input_names_the_parameter(call, param, water_model):
    """One line naming the parameter, as data and in backquotes; nothing names a flag."""
    with pytest.raises(InputDataError) as e:
        call(water_model)
    assert e.value.params == (param,) or e.value.params[0] == param, str(e.value)
    assert "\n" not in str(e.value) and "--" not in str(e.value)


def test_import_file_is_vmeter_import(capsys, tmp_path):
    src = tmp_path / "log.csv"
    t = (np.arange(400) / 200.0).tolist()
    src.write_text("time_s,ay\n" + "".join(f"{a!r},{0.01 * math.sin(60 * a)!r}\n" for a in t))
    cli = _cli_json(capsys, "import", src, "--record", tmp_path / "cli.mcap", "--json")
    res = vmeter.import_file(src, tmp_path / "api.mcap")
    api = _plain(res.as_dict())
    assert api.pop("out") == str(tmp_path / "api.mcap") and cli.pop("out") == str(tmp_path / "cli.mcap")
    # the notes name the parameters a script passes, the flags on the command line
    assert "no unit in the file or `units`" in api["notes"][-1]
    assert [flagged(n, "import") for n in api.pop("notes")] == cli.pop("notes")
    assert api == cli
    assert res.fs_hz == 200.0 and res.samples == 400
    a = vmeter.analyze(tmp_path / "api.mcap")
    assert a["accel"]["rms"]["ay"] == pytest.approx(0.01 / math.sqrt(2), rel=0.05)


def test_analyze_is_vmeter_analyze(capsys):
    from vmeter.offline import to_json

    cli = _cli_json(capsys, "analyze", "--json", SHIPPED)
    api = _plain(to_json(vmeter.analyze(SHIPPED)))
    assert api.pop("notes") == cli.pop("notes") == []
    assert api.pop("path") == str(SHIPPED) == cli.pop("path")
    assert api == cli


def test_site_is_vmeter_site(capsys):
    cli = _cli_json(capsys, "site", "VC-C", "--json")
    assert _plain(vmeter.site("VC-C")) == cli
    design = vmeter.load_design(fluid="water")
    rep = vmeter.site("VC-C", [design])
    assert [d["design"] for d in rep["designs"]] == [design.name]
    # the VC-C curve is 12.5 µm/s RMS velocity in each 1/3-octave band: its class is VC-C
    assert rep["vc_class"] == "VC-C" and rep["vc_margin"] == pytest.approx(1.0, rel=1e-6)


def test_modules_below_the_api_take_only_the_version_from_the_root():
    """The root package re-exports vmeter.api (the top layer; pyproject's import contract
    ignores that one re-export): modules below may take only ``__version__`` from it."""
    import ast

    found = []
    for p in sorted((ROOT / "vmeter").rglob("*.py")):
        if p.name == "__init__.py" and p.parent.name == "vmeter":
            continue
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "vmeter" and node.level == 0:
                bad = [a.name for a in node.names
                       if a.name != "__version__" and not (ROOT / "vmeter" / a.name).is_dir()
                       and not (ROOT / "vmeter" / f"{a.name}.py").is_file()]
                found += [f"{p.relative_to(ROOT)}:{node.lineno}: {b}" for b in bad]
            elif isinstance(node, ast.Import) and any(a.name == "vmeter" for a in node.names):
                found.append(f"{p.relative_to(ROOT)}:{node.lineno}: import vmeter")
    assert not found, found
