"""Outputs that cannot be written are one error line and exit code 2, never a traceback."""

from __future__ import annotations

from pathlib import Path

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
