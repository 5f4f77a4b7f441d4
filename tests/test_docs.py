"""The documentation site: it builds with no warning, runs its gallery, and maps the code.

The build (tools/build_docs.py, as tools/docs runs it) is slow; the checks of what the pages
must cover are fast and read the tree itself: the layer contract in pyproject.toml, the
public modules on disk, ``vmeter.__all__``.
"""

import importlib
import importlib.util
import re
import sys
import tomllib
from pathlib import Path

import pytest

import vmeter

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design"
PAGES = ("architecture", "model", "instrument", "recording", "import", "assessment",
         "view", "experiments", "outputs", "performance")


def _public_modules() -> list[str]:
    """Every module of vmeter/ and dsp/ outside cli/ whose dotted name has no private part."""
    names = []
    for top in ("vmeter", "dsp"):
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if any(p.startswith("_") for p in parts) or parts[:2] == ["vmeter", "cli"]:
                continue
            names.append(".".join(parts))
    return names


def _layers() -> list[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    layers = project["tool"]["importlinter"]["contracts"][0]["layers"]
    return [m.strip() for layer in layers for m in layer.split("|")]


def test_the_design_pages_exist_and_the_contract_cites_one():
    for page in PAGES:
        assert (DESIGN / f"{page}.md").is_file(), page
    cited = re.findall(r"docs/design/[\w.]+\.md", (ROOT / "pyproject.toml").read_text())
    assert cited, "pyproject.toml's layer contract cites no design page"
    for path in cited:
        assert (ROOT / path).is_file(), path


def test_the_readme_is_short_and_its_links_and_pictures_exist():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if "://" not in t]
    assert any(t.startswith("docs/design/") for t in local)
    for target in local:
        assert (ROOT / target).exists(), target


def test_architecture_names_every_layer_of_the_contract():
    text = (DESIGN / "architecture.md").read_text()
    missing = [m for m in _layers() if f"`{m}`" not in text]
    assert not missing, f"docs/design/architecture.md does not name {missing}"


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_module_and_name_the_design_pages_cite_exists():
    # `vmeter.x.y` and `dsp.x` in backquotes: a module, or a name in one.  (`vmeter.SensorBlock`
    # and the like, a capital after the root, are protobuf message types of the recordings.)
    cited = re.compile(r"`((?:vmeter|dsp)(?:\.[a-z_][A-Za-z0-9_]*)(?:\.[A-Za-z_][A-Za-z0-9_]*)*)")
    missing = []
    for page in sorted(DESIGN.glob("*.md")):
        for name in sorted(set(cited.findall(page.read_text()))):
            if not _resolves(name):
                missing.append(f"{page.name}: {name}")
    assert not missing, missing


def test_the_reference_reaches_every_public_module():
    # reference.rst lists packages and modules recursively: each public module on disk must
    # sit under one of its entries (or be the API page's vmeter itself).
    listed = re.findall(r"^   ((?:vmeter|dsp)[\w.]*)$", (ROOT / "docs" / "reference.rst")
                        .read_text(), flags=re.M)
    assert listed
    for name in _public_modules():
        if name in ("vmeter", "vmeter.api"):
            continue
        assert any(name == top or name.startswith(top + ".") for top in listed), name


def test_the_api_page_lists_all_of_vmeter():
    text = (ROOT / "docs" / "api.rst").read_text()
    for name in vmeter.__all__:
        assert re.search(rf"^   {name}$", text, flags=re.M), name


def test_each_example_is_a_gallery_script():
    examples = sorted((ROOT / "examples").glob("plot_*.py"))
    assert len(examples) >= 5
    for path in examples:
        text = path.read_text()
        # sphinx-gallery's form: a docstring first, a title underlined with '=' to its length
        m = re.match(r'r?"""\n(.+)\n(=+)\n', text)
        assert m and len(m.group(2)) == len(m.group(1)), path.name
        assert "plt.show()" in text or "plt.savefig" in text, path.name


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("sphinx_gallery") is None,
                    reason="the docs extra is not installed")
def test_the_site_builds_without_warnings_and_runs_the_gallery(tmp_path):
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        from build_docs import build
    finally:
        sys.path.remove(str(ROOT / "tools"))
    out = tmp_path / "html"
    done = build(out)
    log = done.stdout + done.stderr
    assert done.returncode == 0, log[-4000:]
    assert "WARNING" not in log and "ERROR" not in log, log[-4000:]
    # the gallery ran: every example has its page and at least one figure
    for path in sorted((ROOT / "examples").glob("plot_*.py")):
        assert (out / "gallery" / f"{path.stem}.html").is_file(), path.name
        assert list((out / "_images").glob(f"sphx_glr_{path.stem}_*.png")), path.name
    # the API reference: one page per name of vmeter.__all__, one per public module
    for name in vmeter.__all__:
        assert (out / "generated" / f"vmeter.{name}.html").is_file(), name
    for name in _public_modules():
        if name not in ("vmeter", "vmeter.api"):  # vmeter.api: the API page
            assert (out / "generated" / f"{name}.html").is_file(), name
    for page in PAGES:
        assert (out / "design" / f"{page}.html").is_file(), page
    # nothing of the build landed in the tracked tree
    assert not (ROOT / "docs" / "generated").exists()
    assert not (ROOT / "docs" / "gallery").exists()
