"""The package as built and as declared: the wheel that setuptools builds from a copy of the tree
holds every module and data file of ``vmeter`` and ``dsp`` and the MIT licence, every
package-data pattern matches a file, and the floors that ``noxfile.py``'s ``floors`` session
installs (constraints-floors.txt) are exactly the floors that ``pyproject.toml`` declares."""

from __future__ import annotations

import email
import fnmatch
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGES = ("vmeter", "dsp")


def _source_files() -> list[str]:
    """The files of the packages, relative to the root, as the repository holds them."""
    out = subprocess.run(["git", "ls-files", "--", *PACKAGES], cwd=ROOT, capture_output=True,
                         text=True)
    if out.returncode == 0 and out.stdout.strip():
        files = out.stdout.split()
    else:  # not a git checkout: the files on disk, less what Python writes
        files = [str(p.relative_to(ROOT)) for name in PACKAGES for p in (ROOT / name).rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc",)]
    return sorted(f for f in files if (ROOT / f).is_file())


def _requirements() -> list[Requirement]:
    """Every requirement of the project and of its extras but ``ci`` (the test runner's own
    tools), less the extras' references to vmeter itself."""
    project = PYPROJECT["project"]
    reqs = list(project["dependencies"])
    for extra, items in project["optional-dependencies"].items():
        if extra != "ci":
            reqs += items
    return [Requirement(r) for r in reqs if canonicalize_name(Requirement(r).name) != "vmeter"]


def _floor(req: Requirement) -> Version | None:
    lows = [Version(s.version) for s in req.specifier if s.operator == ">="]
    return max(lows) if lows else None


def _floor_pins() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / "constraints-floors.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            req = Requirement(line)
            (spec,) = req.specifier
            assert spec.operator == "==", line
            pins[canonicalize_name(req.name)] = Version(spec.version)
    return pins


def test_every_requirement_has_a_floor_and_the_floors_file_pins_exactly_it():
    reqs = _requirements()
    assert len(reqs) > 20  # the parse saw the lists
    floors = {canonicalize_name(r.name): _floor(r) for r in reqs}
    assert [n for n, f in floors.items() if f is None] == []
    build = [Requirement(r) for r in PYPROJECT["build-system"]["requires"]]
    floors.update({canonicalize_name(r.name): _floor(r) for r in build})
    assert _floor_pins() == floors


def test_every_floor_is_inside_its_own_range():
    # an upper bound below its floor would admit nothing
    for req in _requirements():
        assert req.specifier.contains(_floor(req), prereleases=True), str(req)


def test_every_package_data_pattern_matches_a_file():
    files = _source_files()
    for package, patterns in PYPROJECT["tool"]["setuptools"]["package-data"].items():
        for pattern in patterns:
            hits = fnmatch.filter(files, f"{package}/{pattern}")
            assert hits, f"package-data {package}: {pattern!r} matches no file"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    """The wheel that the build backend makes from a copy of the tree (the tree stays as it is)."""
    pytest.importorskip("setuptools", reason="the test extra installs setuptools")
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    for f in _source_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / f, src / f)
    out = tmp_path_factory.mktemp("dist")
    build = ("import sys; from setuptools import build_meta as b; "
             "print(b.build_wheel(sys.argv[1]))")
    r = subprocess.run([sys.executable, "-c", build, str(out)], cwd=src, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return zipfile.ZipFile(out / r.stdout.split()[-1])


def test_the_wheel_holds_every_file_of_the_packages(wheel):
    names = set(wheel.namelist())
    assert [f for f in _source_files() if f not in names] == []
    assert "vmeter/designs/default.toml" in names
    # and nothing from outside them (tests, tools, recordings)
    tops = {n.split("/", 1)[0] for n in names if not n.split("/", 1)[0].endswith(".dist-info")}
    assert tops == set(PACKAGES)


def test_the_wheel_declares_the_mit_licence_and_carries_its_text(wheel):
    (meta_name,) = [n for n in wheel.namelist() if n.endswith(".dist-info/METADATA")]
    meta = email.message_from_bytes(wheel.read(meta_name))
    assert meta["License-Expression"] == "MIT"
    assert meta.get_all("License-File") == ["LICENSE"]
    licence = meta_name.replace("METADATA", "licenses/LICENSE")
    assert wheel.read(licence) == (ROOT / "LICENSE").read_bytes()
    assert b"MIT License" in wheel.read(licence)
    # the entry point of the command the tests run
    (entry,) = [n for n in wheel.namelist() if n.endswith(".dist-info/entry_points.txt")]
    assert "vmeter = vmeter.cli:entry" in wheel.read(entry).decode()
