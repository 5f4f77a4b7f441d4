"""The versions vmeter is tested on, one nox session each.

=========  ======================================================  ===========
session    what                                                    Python
=========  ======================================================  ===========
lock       the full suite (slow tests too) on requirements.lock    3.11
floors     the fast suite on the declared floors                   3.11
           (constraints-floors.txt: the lowest release of every
           dependency that pyproject.toml admits)
newest     the fast suite on the newest releases pyproject.toml    3.12
           admits
py313      the fast suite on requirements.lock                     3.13
=========  ======================================================  ===========

``tools/test --all`` runs them all (as CI does) and prints each one's time; ``nox -s floors``
runs one, ``nox -s floors -- tests/test_design.py`` one file in it.  Each session builds a
fresh virtual environment under ``.nox/`` (with uv when it is installed, as the ``ci`` extra
installs it), installs vmeter editable and runs pytest on ``pytest-xdist``'s workers.  A session
fails on any pytest exit code but 0, so a run that collects no test (exit code 5) fails too.
The interpreters are found by ``tools/pythons.py`` (pyenv's, the system's, then ``PATH``).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import nox

sys.path.insert(0, str(Path(__file__).resolve().parent / "tools"))
from pythons import find_python  # noqa: E402

nox.options.default_venv_backend = "uv|virtualenv"
nox.options.error_on_missing_interpreters = True
nox.options.sessions = ["lock", "floors", "newest", "py313"]

#: The lock is resolved on the oldest Python that requires-python admits (tools/lock).
LOCK_PYTHON = "3.11"
#: The floors' numba (0.60) runs on Python 3.9 to 3.12: the floors run on the oldest admitted.
FLOORS_PYTHON = "3.11"
NEWEST_PYTHON = "3.12"

FAST = ("-m", "not slow")
FULL = ("-m", "")


def _python(version: str) -> str:
    # A path when an interpreter runs; else the bare version, which nox reports as missing
    # (and, with error_on_missing_interpreters, fails on).
    return find_python(version) or version


def _pytest(session: nox.Session, marks: tuple[str, ...], installed_s: float) -> None:
    """Run pytest on all cores (``-n auto``) and log how long the install and the tests took."""
    env = {k: os.environ.get(k, "1")
           for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    t0 = time.monotonic()
    session.run("python", "-m", "pytest", "-n", "auto", "-p", "no:cacheprovider", *marks,
                *session.posargs, env=env)
    session.log(f"{session.name}: install {installed_s:.0f} s, tests "
                f"{time.monotonic() - t0:.0f} s")


def _install_lock(session: nox.Session) -> float:
    t0 = time.monotonic()
    session.install("-r", "requirements.lock")
    session.install("--no-deps", "-e", ".")
    return time.monotonic() - t0


@nox.session(python=_python(LOCK_PYTHON))
def lock(session: nox.Session) -> None:
    """The full suite on the locked versions (requirements.lock)."""
    _pytest(session, FULL, _install_lock(session))


@nox.session(python=_python(FLOORS_PYTHON))
def floors(session: nox.Session) -> None:
    """The fast suite on the declared floors (constraints-floors.txt)."""
    t0 = time.monotonic()
    session.install("-c", "constraints-floors.txt", "-e", ".[test]")
    _pytest(session, FAST, time.monotonic() - t0)


@nox.session(python=_python(NEWEST_PYTHON))
def newest(session: nox.Session) -> None:
    """The fast suite on the newest releases that pyproject.toml admits."""
    t0 = time.monotonic()
    session.install("--upgrade", "-e", ".[test]")
    _pytest(session, FAST, time.monotonic() - t0)


@nox.session(python=_python("3.13"))
def py313(session: nox.Session) -> None:
    """The fast suite on the locked versions under Python 3.13."""
    _pytest(session, FAST, _install_lock(session))
