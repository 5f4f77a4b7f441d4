"""``vmeter modes | response | estimate``: the installed command (subprocess) and, for the many
bad-input cases, the same ``main`` in-process (each subprocess costs seconds of imports)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vmeter.cli import main
from vmeter.errors import InputDataError
from vmeter.psdfile import read_psd_csv, write_psd_csv

VMETER = Path(sys.executable).with_name("vmeter")


def run(*args, cwd=None):
    p = subprocess.run([str(VMETER), *args], capture_output=True, text=True, cwd=cwd, timeout=300)
    assert "Traceback" not in p.stderr, p.stderr
    return p


def test_modes_json():
    p = run("modes", "--json", "--fluid", "water", "--flow", "1e-4")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert {"modes", "sensitivity_rad_s_kg", "actuation_frequency_hz"} <= set(out)
    modes = out["modes"]
    assert len(modes) == 12
    assert set(modes[0]) == {"index", "frequency_hz", "frequency_zero_flow_hz", "damping_ratio",
                             "plane", "symmetry", "role"}
    assert modes[0]["frequency_hz"] != modes[0]["frequency_zero_flow_hz"]  # at 1e-4 kg/s
    assert [m["role"] for m in modes[:4]] == ["coriolis", "other", "actuation", "coriolis"]
    assert modes[2]["frequency_hz"] == pytest.approx(88.0 * 0.9407, rel=0.02)  # water-filled
    assert out["sensitivity_rad_s_kg"] > 0 and out["fluid"] == "water"


def test_response_csv_png_json(tmp_path):
    csv_path, png_path = tmp_path / "t.csv", tmp_path / "t.png"
    p = run("response", "--points", "300", "--csv", str(csv_path), "--png", str(png_path), "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    f = np.asarray(out["frequency_hz"])
    t, td = np.asarray(out["t_mrad"]), np.asarray(out["t_demod_mrad"])
    assert f.size == 300 and f[0] == pytest.approx(10.0) and f[-1] == pytest.approx(500.0)
    assert abs(f[np.argmax(td)] - 88.0) < 5.0 and abs(f[np.argmax(t)] - 42.0) < 1.0
    rows = csv_path.read_text().splitlines()
    assert rows[0] == "frequency_hz,t_mrad_per_m_s2,t_demod_mrad_per_m_s2" and len(rows) == 301
    np.testing.assert_allclose(np.loadtxt(csv_path, delimiter=",", skiprows=1)[:, 1], t, rtol=1e-15)
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png_path.stat().st_size > 10_000


def test_estimate_table1_and_psd_file(tmp_path):
    p = run("estimate", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert {"sigma_dphi_rad", "sigma_flow_kg_s", "axis", "cases"} <= set(out)
    assert [c["rms_m_s2"] for c in out["cases"]] == [0.0072, 0.0113, 0.0377, 0.1492, 0.2977]
    for c in out["cases"][2:]:
        assert c["sigma_dphi_rad"] * 1e3 == pytest.approx(c["paper_model_mrad"], rel=0.3)
    # the same spectrum as a CSV file (3 points: flat 10–500 Hz) gives the same σ
    level = 0.1492**2 / 490.0
    psd = write_psd_csv(tmp_path / "flat.csv", [10.0, 255.0, 500.0], [level] * 3)
    q = run("estimate", "--psd", str(psd), "--json")
    assert q.returncode == 0, q.stderr
    one = json.loads(q.stdout)
    assert one["axis"] == "ay"
    assert one["sigma_dphi_rad"] == pytest.approx(out["cases"][3]["sigma_dphi_rad"], rel=1e-3)
    assert one["sigma_flow_kg_s"] == pytest.approx(one["sigma_dphi_rad"] / one["sensitivity_rad_s_kg"])
    table = run("estimate")
    assert table.returncode == 0 and "3.525" in table.stdout and "0.2977" in table.stdout


def test_bad_input_via_subprocess(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("frequency_hz,psd\n10,1\n20,-1\n")
    p = run("estimate", "--psd", str(bad))
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "row 3" in p.stderr and str(bad) in p.stderr


BAD = [
    (["modes", "--design", "/no/such.toml"], "no such design file"),
    (["modes", "--fluid", "lava"], "lava"),
    (["modes", "--fluid", "20000"], "fluid.density_kg_m3"),
    (["modes", "--fluid", "none", "--flow", "1e-4"], "mass_flow_kg_s"),
    (["modes", "--flow", "nan"], "--flow"),
    (["modes", "--flow", "abc"], "--flow"),
    (["response", "--fmin", "0"], "--fmin"),
    (["response", "--fmin", "100", "--fmax", "50"], "--fmax"),
    (["response", "--points", "1"], "--points"),
    (["response", "--axis", "aw"], "--axis"),
    (["response", "--csv", "/no/such/dir/t.csv"], "does not exist"),
    (["estimate", "--psd", "/no/such.csv"], "no such PSD file"),
    (["estimate", "--rms", "-1"], "--rms"),
    (["estimate", "--rms", "inf"], "--rms"),
    # flags of --compensate model alone were ignored without it
    (["estimate", "--rms", "0.1", "--accel-noise", "1e-4"], "--accel-noise: needs --compensate"),
    (["estimate", "--rms", "0.1", "--youngs-error", "0.01"], "--youngs-error: needs --compensate"),
    (["site", "VC-C", "--youngs-error", "0.01"], "--youngs-error: needs --compensate"),
    (["optimize", "--youngs-error", "0.01", "--out", "/nonexistent-dir/x.toml"],
     "--youngs-error: needs --compensate"),
]


@pytest.mark.parametrize("argv, expect", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_bad_input_one_line_exit_2(capsys, argv, expect):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse usage errors exit through the parser
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and expect in err, err


def test_bad_design_file_and_no_overwrite(tmp_path, capsys):
    design = tmp_path / "d.toml"
    design.write_text("[tube]\nwall_m = 0.5e-3\n")
    assert main(["modes", "--design", str(design)]) == 2
    assert "tube.wall_m" in capsys.readouterr().err
    # an output path that is the input file is refused, the file stays as it was
    good = tmp_path / "g.toml"
    good.write_text("[fluid]\nname = \"water\"\n")
    before = good.read_bytes()
    assert main(["response", "--design", str(good), "--csv", str(good)]) == 2
    assert "overwrite" in capsys.readouterr().err and good.read_bytes() == before
    # an existing output is replaced whole, and a rotation axis is labelled as such
    out = tmp_path / "r.csv"
    out.write_text("old")
    assert main(["response", "--axis", "rx", "--points", "5", "--csv", str(out)]) == 0
    assert out.read_text().startswith("frequency_hz,t_mrad_per_rad_s2,")
    capsys.readouterr()
    with pytest.raises(InputDataError, match="header"):
        read_psd_csv(out)  # not a PSD file: the header says so
