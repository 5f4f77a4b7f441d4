"""Build the documentation site: Sphinx on a copy of docs/ and examples/, warnings as errors.

    python tools/build_docs.py OUT_DIR

The copy (in a temporary folder, with recordings/ linked beside it for the examples that read
one) takes what the build generates — the API pages, the gallery's pages and figures — so
nothing lands in the tracked tree.  Every ``examples/plot_*.py`` runs; an example that fails
fails the build.  ``tools/docs`` sets up .venv and calls this; tests/test_docs.py calls it with
the running interpreter.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: A build that takes longer than this has hung (it takes a few minutes on a loaded 2-core host).
TIMEOUT_S = 1800


def build(out: Path, python: str = sys.executable) -> subprocess.CompletedProcess:
    """Run sphinx-build into ``out``; its output is captured and returned.

    Raises
    ------
    subprocess.TimeoutExpired
        The build ran longer than :data:`TIMEOUT_S`.
    """
    with tempfile.TemporaryDirectory(prefix="vmeter-docs-") as work:
        work_dir = Path(work)
        ignore = shutil.ignore_patterns("__pycache__", "_build")
        shutil.copytree(ROOT / "docs", work_dir / "docs", ignore=ignore)
        shutil.copytree(ROOT / "examples", work_dir / "examples", ignore=ignore)
        (work_dir / "recordings").symlink_to(ROOT / "recordings")
        env = {**os.environ, "MPLBACKEND": "Agg"}
        return subprocess.run(
            [python, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
             "-d", str(work_dir / "doctrees"), str(work_dir / "docs"), str(out)],
            cwd=work_dir, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python tools/build_docs.py OUT_DIR", file=sys.stderr)
        return 2
    out = Path(argv[0]).resolve()
    try:
        done = build(out)
    except subprocess.TimeoutExpired:
        print(f"tools/docs: the build took more than {TIMEOUT_S} s: stopped", file=sys.stderr)
        return 1
    sys.stdout.write(done.stdout)
    sys.stderr.write(done.stderr)
    if done.returncode:
        print(f"tools/docs: the build failed (exit {done.returncode}): warnings are errors",
              file=sys.stderr)
        return 1
    print(f"tools/docs: wrote {out / 'index.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
