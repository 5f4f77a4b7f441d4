"""Shared fixtures: the default model, air- and water-filled (built once per session).

``air`` and ``water`` are models (:class:`~vmeter.model.modal.ReducedModel`); the modules that
need the design as well take ``air_design_model`` / ``water_design_model``, (design, model)
pairs of their own.

The tests that signal a ``vmeter`` process expect Ctrl-C to reach it.  A suite started in the
background of a non-interactive shell (``tools/test &``) inherits SIGINT ignored, and so would
every process it starts (Python keeps an inherited ``SIG_IGN``): this process takes Python's
handler back, which a new program's ``exec`` turns into the default action.

Hypothesis keeps what it stores (its example database, its constants) in the temporary
folder (``HYPOTHESIS_STORAGE_DIRECTORY``), not in the working tree, where no test writes."""

import os
import signal
import tempfile

import pytest

from vmeter.model import build_model, default_design

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

os.environ.setdefault("HYPOTHESIS_STORAGE_DIRECTORY",
                      os.path.join(tempfile.gettempdir(), "vmeter-hypothesis"))


@pytest.fixture(scope="session")
def air():
    return build_model(default_design())


@pytest.fixture(scope="session")
def water():
    return build_model(default_design().with_fluid("water"))


@pytest.fixture(scope="session", autouse=True)
def _model_cache_dir(tmp_path_factory):
    """The on-disk model cache of this test session (never the user's ~/.cache; inherited by the
    commands the tests run as subprocesses)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("VMETER_CACHE_DIR", str(tmp_path_factory.mktemp("vmeter-cache")))
    yield
    mp.undo()


def plant_vs_dlsim(model, fs_hz: float, flow_kg_s: float, u):
    """Largest error of the open-loop plant kernel against scipy's exact ZOH + ``dlsim`` on the
    same input ``u`` (n, 7), relative to each output's peak (an independent reference)."""
    import numpy as np
    import scipy.signal

    from vmeter.instrument.plant import DiscretePlant

    ss = model.state_space(flow_kg_s)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / fs_hz, "zoh")
    _, y_ref, _ = scipy.signal.dlsim((Ad, Bd, Cd, Dd, 1 / fs_hz), u)
    plant = DiscretePlant(model, fs_hz)
    plant.set_flow(flow_kg_s)
    y = plant.run_open_loop(u)
    return float(np.max(np.abs(y - y_ref) / np.max(np.abs(y_ref), axis=0)))


def design_2k():
    """The default design with its electronics at 2 kHz and 11 modes (as the shipped
    recordings): small, fast recordings for the replay and offline tests."""
    import dataclasses

    from vmeter.model.design import default_design

    d = default_design()
    return dataclasses.replace(d, electronics=dataclasses.replace(d.electronics, fs_hz=2000.0),
                               model=dataclasses.replace(d.model, n_modes=11))


def record_sweep(path, seed: int):
    """Record a shaker sweep at ``path``: 80 -> 96 Hz in 30 s on a_y after the drive has settled
    (:func:`design_2k`), the sweep law in the configuration the way tools/make_recordings.py
    writes it.  Returns ``path``."""
    from dsp.generators import ExpSweep
    from vmeter.experiments.experiment_run import DelayedSource
    from vmeter.instrument.meter import MeterConfig, VirtualMeter, settle_time_s
    from vmeter.instrument.simulation import run_meter
    from vmeter.io import Recorder

    d = design_2k()
    start = settle_time_s(d)
    meter = VirtualMeter(d, MeterConfig(seed=seed))
    exc = {"kind": "sweep", "f1_hz": 80.0, "f2_hz": 96.0, "duration_s": 30.0,
           "amplitude_m_s2": 0.03, "start_s": start, "axis": "ay"}
    cfg = {"design": d.to_dict(), "run": {"duration_s": start + 30.5, "seed": seed, "axis": "ay",
                                          "flow_kg_s": 0.0, "excitation": exc}}
    casing = DelayedSource(ExpSweep(80.0, 96.0, 30.0, 0.03, meter.fs_hz),
                           int(round(start * meter.fs_hz)))
    with Recorder(path, config=cfg, design_toml=d.to_toml(), seed=seed) as rec:
        run_meter(meter, start + 30.5, casing=casing, sinks=(rec,))
    return path


@pytest.fixture
def small_disk(tmp_path):
    """A 24 MiB file system of its own (tmpfs), where this process may mount one."""
    import os
    import subprocess

    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mnt)],
            capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small file system here")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
