"""Sphinx configuration of the vmeter documentation site (built by ``tools/docs``).

The site has four parts: the API reference (autodoc and autosummary with numpydoc), the gallery
of examples (sphinx-gallery runs every ``examples/plot_*.py`` and keeps its figures), the design
by topic (``design/*.md``, MyST markdown) and the index.  ``tools/docs`` builds it from a copy of
``docs/`` and ``examples/`` in a temporary folder with warnings as errors, so nothing the build
generates lands in the tracked tree.
"""

import re
from pathlib import Path

import vmeter

HERE = Path(__file__).resolve().parent
# The gallery's scripts: examples/ beside docs/ (tools/docs copies both, and links recordings/).
EXAMPLES = HERE.parent / "examples"

project = "vmeter"
author = "the vmeter authors"
copyright = "the vmeter authors, MIT licence"
release = version = vmeter.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# notes.md is the lead's working notes per open issue, not a page of the site; img/ holds the
# README's pictures.
exclude_patterns = ["_build", "_templates", "notes.md", "img", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

# -- API reference ----------------------------------------------------------------------------
autosummary_generate = True
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"          # numpydoc's Parameters sections say the types
# numpydoc: no autosummary table of every class member (the members are documented in place).
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# -- Markdown (the design pages) ----------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

# -- The gallery --------------------------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": [str(EXAMPLES)],
    "gallery_dirs": ["gallery"],
    "filename_pattern": r"/plot_",       # execute every plot_*.py
    "ignore_pattern": r"__init__\.py",
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "matplotlib_animations": False,
    "reset_modules": ("matplotlib",),
    "within_subsection_order": "FileNameSortKey",
    "show_memory": False,
}

# -- HTML ---------------------------------------------------------------------------------------
html_theme = "alabaster"
html_title = f"vmeter {release}"
html_static_path: list[str] = []
html_theme_options = {
    "description": "A virtual Coriolis mass-flow meter",
    "fixed_sidebar": True,
    "page_width": "1100px",
}


# -- Docstrings ---------------------------------------------------------------------------------
# vmeter's docstrings write a magnitude as |x| (|y_act|, |T|², |f − f₃|), plain text as in the
# paper.  reStructuredText reads |x| as a substitution: keep the bars literal, except in a grid
# table's rows and inside ``literals``.
_LITERAL = re.compile(r"(``.+?``)")


def _literal_bars(app, what, name, obj, options, lines):
    """Escape the bars of |x| in a docstring's lines, in place."""
    for i, line in enumerate(lines):
        if "|" not in line or line.lstrip().startswith(("| ", "+-", "+=")):
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(p if k % 2 else p.replace("|", r"\|") for k, p in enumerate(parts))


def setup(app):
    """Sphinx's hook for this project's own handlers."""
    app.connect("autodoc-process-docstring", _literal_bars)
