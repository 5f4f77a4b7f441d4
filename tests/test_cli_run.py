"""`vmeter run` and `vmeter demo` from the command line."""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from vmeter.cli import main
from vmeter.instrument.plant import check_nyquist
from vmeter.model import build_model, default_design
from vmeter.model.design import loads_design
from vmeter.psdfile import write_psd_csv

VMETER = [sys.executable, "-m", "vmeter.cli"]


def test_run_json_keys_and_files(tmp_path):
    out = tmp_path / "run.npz"
    rec = tmp_path / "run.mcap"
    psd = tmp_path / "psd.csv"
    f = np.linspace(10, 500, 50)
    write_psd_csv(psd, f, np.full(50, 0.05**2 / 490))
    r = subprocess.run(VMETER + ["run", "--duration", "4", "--flow", "2e-4", "--fluid", "water",
                                 "--psd", str(psd), "--seed", "3", "--out", str(out),
                                 "--record", str(rec), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("flow_true_kg_s", "reading_mean_kg_s", "reading_rms_error_kg_s", "dphi_rms_rad",
                "lock_time_s", "saturated_samples", "realtime_factor"):
        assert key in d
    assert d["flow_true_kg_s"] == 2e-4
    assert abs(d["reading_mean_kg_s"] - 2e-4) < 3 * d["reading_rms_error_kg_s"] + 1e-6
    z = np.load(out)
    assert z["reading_kg_s"].shape == z["t_s"].shape and z["t_s"].size == 400
    assert rec.stat().st_size > 0
    # the same command again must not overwrite the recording
    r2 = subprocess.run(VMETER + ["run", "--duration", "1", "--record", str(rec), "--no-record"],
                        capture_output=True, text=True, timeout=300)
    assert r2.returncode == 2 and "Traceback" not in r2.stderr

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("argv,needle", [
    (["run", "--duration", "-1", "--no-record"], "--duration"),
    (["run", "--duration", "nan", "--no-record"], "--duration"),
    # beyond the int64-nanosecond clock: refused, not started (it would never end)
    (["run", "--duration", "1e30", "--no-record"], "292 years"),
    (["run", "--duration", "1e10", "--seeds", "2", "--no-record"], "292 years"),
    # numpy's seed sequences take no negative seed (it was a traceback)
    (["run", "--duration", "1", "--seed", "-1", "--no-record"], "--seed"),
    (["demo", "--duration", "1", "--seed", "-1"], "--seed"),
    (["run", "--design", "/nonexistent.toml", "--no-record"], "no such design file"),
    (["run", "--psd", "/nonexistent.csv", "--no-record"], "nonexistent.csv"),
    (["run", "--fluid", "mercuryish", "--no-record"], "fluid"),
    (["run", "--fluid", "none", "--flow", "1e-4", "--no-record"], "fluid"),
])
def test_run_bad_input_is_one_line_exit_2(argv, needle, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_existing_recording_is_never_overwritten(tmp_path, capsys):
    rec = tmp_path / "keep.mcap"
    rec.write_bytes(b"precious")
    assert main(["run", "--duration", "0.5", "--record", str(rec)]) == 2
    assert rec.read_bytes() == b"precious"
    assert "exists" in capsys.readouterr().err


def test_modes_above_nyquist_are_dropped_with_a_warning():
    d = default_design()
    text = d.to_toml().replace("fs_hz = 10000.0", "fs_hz = 2000.0").replace(
        "output_rate_hz = 100.0", "output_rate_hz = 100.0")
    low = loads_design(text)
    m = build_model(low)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        kept = check_nyquist(m, low.electronics.fs_hz)
    assert kept.n_modes < m.n_modes
    assert np.all(kept.frequencies_hz < 0.45 * 2000.0)
    assert any("dropping modes" in str(x.message) for x in w)
    assert kept.modes[kept.act_mode].role == "actuation"


def test_demo_prints_estimate_and_measured(tmp_path):
    r = subprocess.run(VMETER + ["demo", "--duration", "8", "--out", str(tmp_path / "d")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "model estimate (Eq 16)" in r.stdout and "virtual meter (measured)" in r.stdout
    assert (tmp_path / "d" / "demo.mcap").stat().st_size > 0
    assert (tmp_path / "d" / "demo.rrd").stat().st_size > 0
    # refuses to write into the same folder again
    r2 = subprocess.run(VMETER + ["demo", "--duration", "1", "--out", str(tmp_path / "d")],
                        capture_output=True, text=True, timeout=600)
    assert r2.returncode == 2 and "exists" in r2.stderr


def test_json_output_is_strict():
    """--json never prints NaN/Infinity (not JSON): they become null."""
    from vmeter.files import dumps_json

    text = dumps_json({"a": float("nan"), "b": [1.0, float("inf")], "c": np.float64(2.5),
                       "d": np.arange(2)})
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": 2.5, "d": [0, 1]}
    assert "NaN" not in text and "Infinity" not in text


def test_run_seeds_prints_the_distribution_over_seeds(tmp_path):
    psd = tmp_path / "psd.csv"
    f = np.linspace(10, 500, 50)
    write_psd_csv(psd, f, np.full(50, 0.1**2 / 490))
    r = subprocess.run(VMETER + ["run", "--duration", "4", "--psd", str(psd), "--seeds", "3",
                                 "--seed", "10", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["seeds"] == [10, 11, 12] and len(d["rms_error_kg_s"]) == 3
    v = np.array(d["rms_error_kg_s"])
    st = d["rms_error_stats_kg_s"]
    assert abs(st["mean"] - v.mean()) < 1e-18 and abs(st["std"] - v.std(ddof=1)) < 1e-18
    assert len(set(d["rms_error_kg_s"])) == 3  # different seeds, different runs
    assert not list(tmp_path.glob("*.mcap"))  # an ensemble records nothing


@pytest.mark.parametrize("argv,needle", [
    (["run", "--seeds", "0"], "--seeds"),
    (["run", "--seeds", "2", "--record", "x.mcap"], "--record"),
    (["run", "--seeds", "2", "--workers", "0"], "--workers"),
    (["run", "--seeds", "100000000", "--no-record"], "--seeds"),
    (["run", "--workers", "2", "--no-record"], "--workers"),
])
def test_run_seeds_bad_input_is_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_command_table_matches_the_modules(capsys):
    """vmeter.cli.COMMANDS (the lazy parser's table) names each command's own module: one
    module per command, named after it, registering that command and no other; the full and
    the lazy parser both know each command (``--help`` of it exits 0)."""
    import argparse
    import importlib
    import keyword
    import pkgutil

    import vmeter.cli as cli

    public = {m.name for m in pkgutil.iter_modules(cli.__path__) if not m.name.startswith("_")}
    assert public == set(cli.COMMANDS.values())
    for command, module in cli.COMMANDS.items():
        assert module == (command + "_" if keyword.iskeyword(command) else command)
        s = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(f"vmeter.cli.{module}").register(s)
        assert set(s.choices) == {command}, (command, module)
    full = cli.build_parser()
    for command in cli.COMMANDS:
        for parser in (full, cli.build_parser(command)):
            with pytest.raises(SystemExit) as stop:
                parser.parse_args([command, "--help"])
            assert stop.value.code == 0, command
    capsys.readouterr()


@pytest.mark.parametrize("word, value", [("-1e-3", -1e-3), ("-2.5E+2", -250.0), ("-.5", -0.5),
                                         ("-3", -3.0), ("-0.25", -0.25), ("-4.e-1", -0.4)])
def test_negative_numbers_in_any_notation_are_values(word, value):
    """argparse alone takes ``-1e-3`` for an unknown option ("expected one argument")."""
    import vmeter.cli as cli

    args = cli.build_parser("run").parse_args(["run", "--flow", word, "--duration", "1"])
    assert args.flow == value


def test_an_option_after_an_option_is_still_an_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "--flow", "--duration", "1"])
    assert e.value.code == 2
    assert "--flow: expected one argument" in capsys.readouterr().err


def test_command_warnings_are_one_line_each(capsys):
    """What info, analyze and replay show of the warnings their work raises."""
    from vmeter.cli._output import warning_lines
    from vmeter.io import RecoveredRecordingWarning

    with warning_lines("info"):
        warnings.warn("a column\nof the file is empty", UserWarning, stacklevel=1)
        warnings.warn("a column\nof the file is empty", UserWarning, stacklevel=1)
        warnings.warn("dropping modes above 0.45·fs = 4500 Hz: 5000 Hz", UserWarning,
                      stacklevel=1)
        warnings.warn("chunk 3 is damaged; read up to it", RecoveredRecordingWarning,
                      stacklevel=1)
    err = capsys.readouterr().err.splitlines()
    assert err == ["vmeter info: warning: a column of the file is empty",
                   "vmeter info: warning: chunk 3 is damaged; read up to it"]


def test_library_runs_refuse_an_unrepresentable_duration():
    """The time stamps are int64 nanoseconds: a run longer than they hold is refused before
    it starts, by the library too (one line naming the duration)."""
    from vmeter.errors import MAX_DURATION_S, InputDataError
    from vmeter.instrument.simulation import simulate

    for bad in (1e30, 2 * MAX_DURATION_S, 0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputDataError, match="duration"):
            simulate(default_design(), bad)
    assert MAX_DURATION_S * 1e9 < 2.0**63  # what the bound stands for


def test_meter_config_refuses_a_seed_numpy_cannot_take():
    from vmeter.errors import InputDataError
    from vmeter.instrument import MeterConfig

    for bad in (-1, 1.5, "3", True, None):
        with pytest.raises(InputDataError, match="seed"):
            MeterConfig(seed=bad)
    assert MeterConfig(seed=np.int64(7)).seed == 7
    assert MeterConfig(seed=2**70).seed == 2**70  # any size numpy can take


def test_a_run_shorter_than_the_settling_says_so(capsys):
    """Its statistics include the start-up; the summary (settle_s = 0) and the text say so
    instead of claiming the usual settling."""
    from vmeter.instrument.meter import settle_time_s

    assert 2.0 < settle_time_s(default_design())
    assert main(["run", "--duration", "2", "--no-record", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["settle_s"] == 0.0 and np.isfinite(d["reading_rms_error_kg_s"])
    assert main(["run", "--duration", "2", "--no-record"]) == 0
    assert "start-up included" in capsys.readouterr().out
    assert main(["run", "--duration", "5", "--no-record", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["settle_s"] == settle_time_s(default_design())
    # shorter than one output sample: nothing to read
    assert main(["run", "--duration", "0.005", "--no-record"]) == 2
    assert "output sample" in capsys.readouterr().err


def test_more_workers_than_cores_are_capped_with_a_note(capsys):
    """--workers 1000 would fork 999 processes onto this machine's cores: capped, said once."""
    from vmeter.instrument.pool import default_workers

    cores = default_workers()
    assert main(["run", "--seeds", "3", "--workers", str(cores + 1000), "--duration", "0.5",
                 "--no-record", "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["workers"] == min(cores, 3)
    assert cap.err.count("\n") == 1 and f"may use {cores}" in cap.err


@pytest.mark.parametrize("argv", [
    ["analyze", "recordings/table1-exp1.mcap", "--json"],
    ["optimize", "--max-f-act", "0"],  # refused after the workers are checked: no search
])
def test_dask_pools_are_capped_too(argv, capsys, monkeypatch):
    """A local Dask cluster of --workers 1000 would start 1000 worker processes."""
    from vmeter.instrument.pool import default_workers

    monkeypatch.chdir(ROOT)
    rc = main([*argv, "--workers", "1000"])
    err = capsys.readouterr().err
    assert f"--workers 1000: this process may use {default_workers()}" in err
    assert rc in (0, 2) and "Traceback" not in err


def test_a_short_ensemble_runs_on_one_core_unless_told(capsys):
    """--seeds without --workers: one core under ONE_CORE_BELOW_S simulated seconds in all
    (the workers' server would cost more than it gains), all cores from there."""
    from vmeter.cli.run import ONE_CORE_BELOW_S
    from vmeter.instrument.pool import default_workers

    short = ONE_CORE_BELOW_S / 2 / 4  # 2 seeds, a quarter of the limit in all
    for argv, workers in ((["--duration", f"{short:g}"], 1),
                          (["--duration", f"{short:g}", "--workers", "2"], min(2, default_workers())),
                          (["--duration", f"{ONE_CORE_BELOW_S / 2:g}"], min(2, default_workers()))):
        assert main(["run", "--seeds", "2", *argv, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["workers"] == workers, argv
