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
