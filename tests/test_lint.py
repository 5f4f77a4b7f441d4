"""The code stays lint-clean: ``ruff check .`` with the rules of pyproject.toml (pycodestyle,
pyflakes, isort, bugbear and pydocstyle's numpy convention) reports nothing."""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ruff") is None,
                                reason="ruff is not installed (the test extra has it)")


def _ruff(root: Path) -> subprocess.CompletedProcess:
    # --no-cache: nothing is written into the tree.
    return subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=root,
                          capture_output=True, text=True, timeout=120)


def test_ruff_reports_nothing():
    out = _ruff(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


def test_an_undocumented_public_function_is_reported(tmp_path):
    # The same configuration on a copy of one package with a public function added that has no
    # docstring: the D rules are active, so the test above can fail.
    shutil.copytree(ROOT / "dsp", tmp_path / "dsp", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _ruff(tmp_path).returncode == 0
    (tmp_path / "dsp" / "added.py").write_text('"""A module."""\n\n\ndef undocumented(x):\n'
                                               "    return x\n")
    out = _ruff(tmp_path)
    assert out.returncode == 1
    assert "D103" in out.stdout and "dsp/added.py:4:5" in out.stdout, out.stdout + out.stderr
