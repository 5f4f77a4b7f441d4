"""Inputs beyond what the tool can represent, and outputs that cannot be written, are one
error line and exit code 2, never a traceback or a run of garbage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vmeter.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "recordings" / "table1-exp1.mcap"


@pytest.mark.parametrize("argv,needle", [
    (["experiment", "table1", "--no-record", "--out", "{blocked}"], "cannot create the folder"),
    (["experiment", "table1", "--no-record", "--out", "{file}"], "not a folder"),
    (["analyze", str(SHIPPED), "--out", "{blocked}"], "cannot create the folder"),
    (["replay", str(SHIPPED), "--no-record", "--out", "{blocked}"], "cannot create the folder"),
    (["run", "--duration", "0.5", "--no-record", "--out", "{blocked}.npz"], "cannot write"),
])
def test_unwritable_output_is_one_line_exit_2(argv, needle, tmp_path, capsys):
    blocker = tmp_path / "a-file"  # a regular file where a folder would have to be
    blocker.write_bytes(b"precious")
    argv = [a.format(blocked=blocker / "sub", file=blocker) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err
    assert blocker.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # nothing half-written


def test_npz_output_is_written_whole(tmp_path):
    import numpy as np

    out = tmp_path / "run.npz"
    assert main(["run", "--duration", "0.5", "--no-record", "--out", str(out)]) == 0
    z = np.load(out)
    assert z["t_s"].shape == z["reading_kg_s"].shape and z["t_s"].size == 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]  # no temporary left


@pytest.mark.parametrize("argv,needle", [
    (["estimate", "--rms", "1e300"], "1000 g"),  # it overflowed: a traceback
    (["demo", "--rms", "1e300", "--duration", "1"], "1000 g"),
    (["experiment", "sweep", "--amplitude", "1e300", "--no-record"], "1000 g"),
    (["estimate", "--psd", "{huge}"], "1000 g"),  # it printed 6e147 kg/s
    (["site", "{huge}"], "1000 g"),
    (["run", "--psd", "{huge}", "--duration", "1", "--no-record"], "1000 g"),  # it ran, saturated
])
def test_accelerations_beyond_1000_g_are_refused(argv, needle, tmp_path, capsys):
    huge = tmp_path / "huge.csv"
    huge.write_text("frequency_hz,psd\n10,1e300\n100,1e300\n")
    argv = [a.format(huge=huge) for a in argv] + (
        ["--out", str(tmp_path / "out")] if argv[0] in ("demo", "experiment") else [])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "out").exists()


def test_the_bound_is_far_above_any_floor():
    """The paper's disturbances pass (Table 1: 0.02-0.15 m/s2 RMS), and so do 1000 g."""
    from vmeter.errors import MAX_ACCEL_M_S2, InputDataError, check_accel_m_s2
    from vmeter.frequency import transfer
    from vmeter.paper import TABLE1

    for row in TABLE1:
        f, p = transfer.flat_psd(row.disturbance_rms_m_s2)
        assert np.sqrt(np.trapezoid(p, f)) == pytest.approx(row.disturbance_rms_m_s2, rel=1e-12)
    assert check_accel_m_s2(MAX_ACCEL_M_S2, "x") == MAX_ACCEL_M_S2
    assert check_accel_m_s2(0.0, "x", zero_ok=True) == 0.0
    for bad, zero_ok in ((0.0, False), (-1.0, True), (np.inf, True), (np.nan, True),
                         (1.0001 * MAX_ACCEL_M_S2, True)):
        with pytest.raises(InputDataError, match="^x "):
            check_accel_m_s2(bad, "x", zero_ok=zero_ok)
