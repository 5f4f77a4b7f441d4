"""A reading is right or it says it is not: designs that cannot give a sensible S are refused
when they are loaded (the same line from every command), and a meter whose drive is not
locked flags its readings and says so instead of giving a number.

References: Eq 12's leading term in closed form (one Coriolis mode) against the state-space S;
the straight pipe's divergence at Païdoussis' u = 2π; the eigenvalues of Eq 10
(``transfer.modes_at_flow``) for the divergence of the default loop; the true flow for whether a
flagged reading is wrong.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_model_fe import _flow_for_u, straight_design

from vmeter.cli import main
from vmeter.errors import DesignError
from vmeter.frequency import transfer
from vmeter.frequency.design_check import check_design, coriolis_terms, divergence_flow_kg_s
from vmeter.instrument.meter import VirtualMeter
from vmeter.instrument.simulation import run_meter
from vmeter.model import build_model, default_design
from vmeter.model.design import Damping, Model

VMETER = [sys.executable, "-m", "vmeter.cli"]


def _toml(tmp_path, name, text):
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return str(p)


def _error_line(capsys, argv) -> str:
    """Run one command that must be refused: exit 2, one stderr line; its message."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    prefix = f"vmeter {argv[0]}: error: "
    assert err[0].startswith(prefix), err
    return err[0][len(prefix):]


# ---------------------------------------------------------------------------------- S itself


def test_one_mode_estimate_is_eq12_with_one_coriolis_mode():
    """With three modes (swing, in-plane, twist) the only Coriolis mode is mode 1: the closed
    form S_1 = −2ω₃·G₁₃·Γ_cor,1 / (Γ_act,3·(ω₁² − ω₃²)) is S of the state space (Eq 12) at a
    small flow, to the damping's and the flow's second-order share."""
    d = default_design()
    d = dataclasses.replace(d, model=dataclasses.replace(d.model, n_modes=3))
    m = build_model(d)
    terms = coriolis_terms(m)
    assert m.modes[m.act_mode].index == 3 and m.modes[0].role == "coriolis"
    assert terms[0] != 0 and np.all(np.abs(terms[1:]) < 1e-9 * abs(terms[0]))
    s = transfer.sensitivity(m, 1e-6)
    assert terms[0] == pytest.approx(s, rel=1e-3)
    # the full model: the sum of the terms is S to first order in the flow (mode 4 at 210 Hz
    # pulls the other way)
    full = build_model(default_design())
    t = coriolis_terms(full)
    assert np.sum(t) == pytest.approx(transfer.sensitivity(full, 1e-6), rel=1e-3)
    assert t[3] < 0 < t[0]


def test_straight_pipe_divergence_is_paidoussis_u_2pi():
    """The static divergence flow (K_red + Φ²·N_red singular) of a clamped–clamped straight pipe
    is u = 2π; the eigenvalue continuation finds the same onset."""
    d = straight_design(998.0)
    d = dataclasses.replace(d, damping=Damping(ratio=(1e-6,)), model=Model(n_modes=30))
    m = build_model(d)
    phi = divergence_flow_kg_s(m)
    assert phi == pytest.approx(_flow_for_u(d, 2 * np.pi), rel=1e-5)
    assert transfer.modes_at_flow(m, 1.05 * phi).onset.mass_flow_kg_s == pytest.approx(
        phi, rel=1e-6)


def test_shipped_and_test_designs_pass_the_check():
    from conftest import design_2k

    d = default_design()
    pipe = dataclasses.replace(straight_design(998.0), damping=Damping(ratio=(1e-6,)),
                               model=Model(n_modes=30))
    for design in (d, d.with_fluid("water"), d.with_fluid("water").with_flow(1.0), design_2k(),
                   pipe, d.with_fluid("none")):
        check_design(design)
    c = check_design(d)
    assert c.band_rad_s_kg[0] < abs(c.sensitivity_rad_s_kg) < c.band_rad_s_kg[1]
    assert c.coriolis_mode == 1


# ------------------------------------------------------------------- refused at load, alike


@pytest.mark.parametrize("command", ["run", "modes", "estimate"])
def test_flow_beyond_divergence_is_refused_in_the_same_words(capsys, command):
    """Air at 1 kg/s: the loop diverges at 0.69 kg/s (modes_at_flow's onset)."""
    extra = ["--duration", "1", "--no-record"] if command == "run" else []
    msg = _error_line(capsys, [command, "--flow", "1", *extra])
    onset = transfer.modes_at_flow(build_model(default_design()), 1.0).onset
    assert onset.kind == "divergence"
    assert msg.startswith("mass flow 1 kg/s: beyond the tube's stability, it diverges")
    assert f"{onset.mass_flow_kg_s:.6g} kg/s" in msg
    # the same words from every command
    others = {c: _error_line(capsys, [c, "--flow", "1"]) for c in ("modes", "estimate")}
    assert all(o == msg for o in others.values())


@pytest.mark.parametrize("text, words", [
    ("[flow]\nnominal_max_kg_s = 100\n", "flow.nominal_max_kg_s 100 kg/s: beyond the tube's "
                                         "stability"),
    ('[fluid]\nname = "water"\n[flow]\nnominal_max_kg_s = 19\n', "has the wrong sign"),
    ("[model]\nn_modes = 1\n", "model.n_modes = 1: no Coriolis mode"),
    ("[model]\nn_modes = 2\n", "model.n_modes = 2: too few modes"),
    ("[electronics]\nfs_hz = 100\noutput_rate_hz = 20\n",
     "electronics.fs_hz = 100 Hz: the actuation mode (88.0 Hz) is above 0.45·fs = 45 Hz"),
])
def test_designs_without_a_sensible_s_are_refused_by_every_command(tmp_path, capsys, text,
                                                                    words):
    path = _toml(tmp_path, "bad", text)
    out = tmp_path / "out"
    got = {c: _error_line(capsys, [*c.split(), "--design", path, *extra]) for c, extra in (
        ("run", ["--duration", "1", "--no-record"]), ("modes", []), ("estimate", []),
        ("response", ["--points", "3"]), ("site VC-C", []),
        ("experiment table1", ["--out", str(out)]))}
    assert len(set(got.values())) == 1, got
    assert words in got["run"]
    assert not list(tmp_path.glob("*.mcap")) and not out.exists()


def test_wrong_sign_design_would_have_read_backwards():
    """The water design at full scale 19 kg/s: its S (at 0.19 kg/s) is negative where a small
    forward flow gives a positive phase: every small flow would read with the wrong sign."""
    d = default_design().with_fluid("water")
    m = build_model(d)
    assert transfer.sensitivity(m, 0.19) < 0 < transfer.sensitivity(m, 1e-5)
    bad = dataclasses.replace(d, flow=dataclasses.replace(d.flow, nominal_max_kg_s=19.0))
    with pytest.raises(DesignError, match="wrong sign"):
        VirtualMeter(bad)


def test_dropped_modes_are_one_vmeter_warning_line(tmp_path):
    """fs = 400 Hz drops the modes above 180 Hz: one line of vmeter's own, no Python warning."""
    path = _toml(tmp_path, "fs400", "[electronics]\nfs_hz = 400\noutput_rate_hz = 20\n")
    r = subprocess.run(VMETER + ["run", "--design", path, "--duration", "1", "--no-record"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [l for l in lines if l.startswith("vmeter run: warning: dropping modes "
                                                     "above 0.45·fs = 180 Hz: 210, ")], lines
    assert len(lines) == 1


# ------------------------------------------------------------------------- lock and validity


def test_water_at_1000x_nominal_says_no_valid_reading(tmp_path, capsys):
    """At 1 kg/s of water the twist mode has moved to 10 Hz: the drive never locks and the
    reading (≈ 0) is far from the truth; the summary says so instead of a number."""
    argv = ["run", "--fluid", "water", "--flow", "1", "--duration", "5", "--no-record"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "drive not locked: no valid reading" in out
    assert "kg/s  (after" not in out.split("mean reading")[1].splitlines()[0]
    assert main(argv + ["--json", "--out", str(tmp_path / "r.npz")]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["locked_fraction"] == 0.0 and d["reading_mean_kg_s"] is None
    assert d["note"] == "drive not locked: no valid reading"
    z = np.load(tmp_path / "r.npz")
    assert not z["reading_valid"].any()
    assert np.all(np.abs(z["reading_kg_s"] - 1.0) > 0.5)  # the flagged readings are wrong


def test_lost_lock_flags_the_readings_taken_without_it():
    """A flow step from 1 g/s to 1 kg/s of water at 5 s: the drive loses lock; the readings
    before are valid and right, those after are flagged (and wrong)."""
    d = default_design().with_fluid("water")
    meter = VirtualMeter(d)
    blocks = []
    res = run_meter(meter, 9.0, flow_kg_s=lambda t: np.where(t < 5.0, 1e-3, 1.0),
                    on_block=blocks.append)
    t, v, r = res.t_s, res.reading_valid, res.reading_kg_s
    assert np.array_equal(v, np.concatenate([b.reading_valid for b in blocks]))
    before = (t > 3.0) & (t < 5.0)
    assert v[before].all()
    np.testing.assert_allclose(r[before], 1e-3, rtol=0.02)
    late = t > 6.0
    assert not v[late].any()
    assert np.all(np.abs(r[late] - 1.0) > 0.5)
    assert any(e.kind == "lock_lost" for e in res.events)
    assert 0 < res.summary.locked_fraction < 1


def test_the_recording_has_the_flag(tmp_path, capsys):
    """The flag is in the recording: read back by vmeter and by the mcap package's generic
    protobuf decoder (the schema stored in the file); it is the drive's lock."""
    pytest.importorskip("mcap_protobuf")
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from vmeter.io import open_recording

    path = tmp_path / "unlocked.mcap"
    assert main(["run", "--fluid", "water", "--flow", "1", "--duration", "2", "--record",
                 str(path)]) == 0
    capsys.readouterr()
    blocks = list(open_recording(path).blocks())
    valid = np.concatenate([b.reading_valid for b in blocks])
    assert valid.size and not valid.any()
    assert np.array_equal(valid, np.concatenate([b.locked for b in blocks]))
    generic = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for *_, decoded in reader.iter_decoded_messages(topics=["/meter/reading"]):
            assert len(decoded.reading_valid) == len(decoded.dphi_rad)
            generic.extend(decoded.reading_valid)
    assert generic == valid.tolist()


def test_recordings_from_before_the_flag_still_read():
    """A shipped recording has no reading_valid: its blocks' validity is their lock."""
    from vmeter.io import open_recording

    rec = open_recording(Path(__file__).resolve().parents[1] / "recordings" / "table1-exp1.mcap")
    b = next(iter(rec.blocks()))
    assert b.reading_valid is None
    assert np.array_equal(b.valid_readings(), b.locked)
    assert "reading_valid" not in rec.stream("reading")


def test_an_ensemble_that_never_locks_says_so(capsys):
    """1 s runs end before the drive locks (about 1.1 s): no valid reading in any seed, so the
    ensemble gives no figure (not a NaN mean)."""
    argv = ["run", "--seeds", "2", "--duration", "1", "--workers", "1"]
    assert main(argv + ["--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["locked_fraction"] == [0.0, 0.0]
    assert d["note"] == "drive not locked: no valid reading in 2 of 2 runs"
    assert d["rms_error_stats_kg_s"]["mean"] is None
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "drive not locked: no valid reading (in none of the runs)" in out and "nan" not in out
