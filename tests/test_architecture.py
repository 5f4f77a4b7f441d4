"""Imports run one way, down the layers: the import-linter contract in pyproject.toml."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"

pytestmark = pytest.mark.skipif(not LINT_IMPORTS.exists(),
                                reason="import-linter is not installed (the test extra has it)")


def _lint(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=root, capture_output=True,
                          text=True, timeout=120, env={"PYTHONPATH": str(root), "PATH": ""})


def test_layers_hold():
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout


@pytest.mark.parametrize("module,line", [
    ("dsp/spectra.py", "import vmeter.errors\n"),                      # dsp knows no vmeter
    ("vmeter/model/modal.py", "import vmeter.view.layout\n"),          # the model knows no view
    ("vmeter/frequency/transfer.py", "from vmeter.instrument import block\n"),   # analysis is below it
    ("vmeter/instrument/plant.py", "from dsp._kernels import onepole_step\n"),  # private kernels
])
def test_an_import_up_breaks_the_contract(tmp_path, module, line):
    # The same contract on a copy of the tree with one import added that runs up.
    for name in ("vmeter", "dsp"):
        shutil.copytree(ROOT / name, tmp_path / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.toml"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / module
    target.write_text(target.read_text() + "\n" + line)
    out = _lint(tmp_path)
    assert out.returncode != 0
    assert "BROKEN" in out.stdout
