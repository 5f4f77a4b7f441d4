"""vmeter import of files as other programs' exporters write them.

Each file is written by the format's own library (pyuff, mcap-ros2-support, h5py, the csv
module) and then shaped byte for byte as the exporter writes it (HBM catman's 80-column UFF
lines, a ROS 2 Imu bag's header stamps, Sensor Logger's nanosecond epoch times, Excel's
``sep=`` line); the imported values are compared with the values written.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from vmeter.cli import main as cli_main
from vmeter.io import open_recording

G = 9.80665


def _run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli_main(list(map(str, argv)))
    return rc, out.getvalue(), err.getvalue()


def _refused(*argv) -> str:
    """The one-line refusal (exit code 2, no traceback) of a vmeter command."""
    rc, out, err = _run(*argv)
    assert rc == 2, (rc, out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ---------------------------------------------------------------------------------------------
# UFF as HBM catman writes it: every line, the closing -1 lines too, padded to 80 columns

def _catman_pad(data: bytes, *, crlf: bool) -> bytes:
    """The -1 delimiter lines of a pyuff file padded with blanks to 80 columns (catman), and,
    for an ASCII file, CR LF line ends (catman is a Windows program)."""
    lines = data.split(b"\n")  # (in 58b the closing -1 follows the binary data directly)
    out = [ln + b" " * 74 if ln.endswith(b"    -1") else ln for ln in lines]
    return (b"\r\n" if crlf else b"\n").join(out)


def _uff_sets(pyuff, data: dict, fs: float, binary: int) -> list:
    n = len(next(iter(data.values())))
    return [pyuff.prepare_58(
        binary=binary, func_type=1, id1=name, rsp_node=1, rsp_dir=k + 2, ref_node=0,
        ref_dir=0, data=x, x=np.arange(n) / fs, abscissa_spacing=1, abscissa_min=0.0,
        abscissa_inc=1 / fs, abscissa_spec_data_type=17, ordinate_spec_data_type=12,
        ordinate_axis_units_lab="m/s^2", orddenom_spec_data_type=0, z_axis_spec_data_type=0)
        for k, (name, x) in enumerate(data.items())]


@pytest.mark.parametrize("binary,crlf", [(0, False), (0, True), (1, False)],
                         ids=["58-ascii", "58-ascii-crlf", "58b-binary"])
def test_uff_with_catman_padded_delimiters(tmp_path, binary, crlf):
    pyuff = pytest.importorskip("pyuff")
    fs, n = 1000.0, 1500
    t = np.arange(n) / fs
    data = {"ay": 0.3 * np.sin(2 * np.pi * 85.0 * t), "az": 0.1 * np.cos(2 * np.pi * 40.0 * t)}
    plain = tmp_path / "plain.uff"
    pyuff.UFF(str(plain)).write_sets(_uff_sets(pyuff, data, fs, binary), mode="add")
    src = tmp_path / "catman.uff"
    src.write_bytes(_catman_pad(plain.read_bytes(), crlf=crlf))
    assert src.read_bytes().rstrip(b"\r\n").endswith(b"    -1" + b" " * 74)
    rc, out, err = _run("import", src, "--list", "--json")
    assert rc == 0, err
    listed = {c["name"]: c["samples"] for c in json.loads(out)["channels"]}
    assert listed == {"ay": n, "az": n}
    rc, out, err = _run("import", src, "--record", tmp_path / "r.mcap", "--map", "ay=ay",
                        "--map", "az=az", "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert res["samples"] == listed["ay"] == res["source"]["samples_in"]["ay"]
    acc = open_recording(tmp_path / "r.mcap").stream("accel")
    for j, name in ((1, "ay"), (2, "az")):  # 58 ASCII keeps 12 significant digits
        np.testing.assert_allclose(acc["a0"][:, j], data[name], rtol=0, atol=1e-11)


def test_uff_cut_inside_its_last_record_is_still_refused(tmp_path):
    pyuff = pytest.importorskip("pyuff")
    """A file cut inside its last record, then padded with blanks, has no closing -1 line."""
    src = tmp_path / "cut.uff"
    pyuff.UFF(str(src)).write_sets(
        _uff_sets(pyuff, {"ay": np.linspace(-1.0, 1.0, 400)}, 1e3, 0), mode="add")
    data = src.read_bytes()
    cut = b"\n".join(data.split(b"\n")[:-3])
    assert not cut.rstrip().endswith(b"-1")
    src.write_bytes(cut + b" " * 200 + b"\n")
    line = _refused("import", src, "--record", tmp_path / "r.mcap", "--map", "ay=ay")
    assert "truncated" in line
