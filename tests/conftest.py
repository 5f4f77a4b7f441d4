"""Shared fixtures: the default model, air- and water-filled (built once per session)."""

import pytest

from vmeter.model import build_model, default_design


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
