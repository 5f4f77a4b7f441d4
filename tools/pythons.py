"""Find a Python interpreter of a given version that runs: ``python tools/pythons.py 3.13``
prints its path, or says on one line that there is none and exits 1.

``--install`` installs Debian's ``pythonX.Y`` (and its venv module) with apt-get when no
interpreter is found and the package exists, then looks again.

Looked for, in order: pyenv's versions (``$PYENV_ROOT/versions/X.Y.*``, the newest patch
release first), the system's (``/usr/bin``, ``/usr/local/bin``), then ``pythonX.Y`` on
``PATH``.  Each candidate is run once and must report the version asked for, so a pyenv shim
that cannot run it (the version installed but not selected) is passed over.  The noxfile uses
:func:`find_python` for its sessions' interpreters.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path


def _runs_as(path: str, version: str) -> bool:
    try:
        out = subprocess.run([path, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0 and out.stdout.strip() == version


def _patch_key(path: Path) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", path.name))


def candidates(version: str) -> list[str]:
    """Paths that may hold an interpreter of ``version`` ("3.13"), most preferred first."""
    exe = f"python{version}"
    pyenv_root = Path(os.environ.get("PYENV_ROOT") or Path.home() / ".pyenv")
    found = sorted((d for d in pyenv_root.glob(f"versions/{version}.*")
                    if re.fullmatch(rf"{re.escape(version)}\.\d+", d.name)),
                   key=_patch_key, reverse=True)
    paths = [str(d / "bin" / exe) for d in found]
    paths += [f"/usr/bin/{exe}", f"/usr/local/bin/{exe}"]
    on_path = shutil.which(exe)
    if on_path:
        paths.append(on_path)
    return [p for p in dict.fromkeys(paths) if os.access(p, os.X_OK)]


def find_python(version: str) -> str | None:
    """The path of an interpreter of ``version`` that runs, or None."""
    for path in candidates(version):
        if _runs_as(path, version):
            return path
    return None


def apt_install(version: str) -> bool:
    """Install Debian's ``pythonX.Y`` and ``pythonX.Y-venv`` when apt knows them (as root)."""
    if shutil.which("apt-get") is None or os.geteuid() != 0:
        return False
    pkgs = [f"python{version}", f"python{version}-venv"]
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    subprocess.run(["apt-get", "update", "-qq"], capture_output=True, env=env)
    policy = subprocess.run(["apt-cache", "policy", pkgs[0]], capture_output=True, text=True)
    if "Candidate:" not in policy.stdout or "Candidate: (none)" in policy.stdout:
        return False
    done = subprocess.run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *pkgs],
                          capture_output=True, env=env)
    return done.returncode == 0


def main(argv: list[str]) -> int:
    install = "--install" in argv
    versions = [a for a in argv if a != "--install"]
    if len(versions) != 1 or not re.fullmatch(r"3\.\d+", versions[0]):
        print("usage: tools/pythons.py [--install] 3.X", file=sys.stderr)
        return 2
    version = versions[0]
    path = find_python(version)
    if path is None and install and apt_install(version):
        path = find_python(version)
    if path is None:
        print(f"pythons: no Python {version} interpreter found (pyenv, /usr/bin, PATH)",
              file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
