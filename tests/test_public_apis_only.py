"""vmeter uses its dependencies and CPython through their public APIs only.

Every ``.py`` file under ``vmeter/``, ``dsp/``, ``tools/`` and ``tests/`` is parsed (:mod:`ast`)
and checked for

- a private name (``_x``; dunders such as ``__version__`` are public) of a watched package,
  imported (``import numba._x``, ``from numpy import _core``, ``from mcap._y import z``) or
  reached through an attribute chain rooted at a name imported from it (``np._core``,
  ``numba.core.dispatcher._x``, ``getattr(atexit, "_run_exitfuncs")``, ``os._exit`` but in
  the child's branch after ``pid = os.fork()``, its documented use), or through a value a
  third-party package's call or attribute returned in the same function
  (``d = numba.njit(f)``; ``d._cache``);
- a private attribute of a watched package's class used from a subclass of it
  (``self._negative_number_matcher`` in a subclass of ``argparse.ArgumentParser``);
- the process tricks of CPython: the collector switched off or frozen (``gc.disable``,
  ``gc.freeze``, ``gc.unfreeze``, ``gc.set_threshold``) and ``sys.modules`` written to
  (item assignment or deletion, its mutating methods, ``monkeypatch.setitem``).  The one
  exception is in ``tests/``: ``monkeypatch.setitem(sys.modules, name, None)``, the import
  system's documented way to make ``import name`` fail as if the package were not installed,
  undone by pytest after the test.

The watched packages: numba, llvmlite, numpy, scipy, mcap, mcap_ros2, mcap_protobuf, rerun,
dask, distributed, google.protobuf and CPython's standard library (:data:`sys.stdlib_module_names`).
A static check cannot follow every value to its type; what it cannot see (a private attribute
of an object handed in as an argument) the review has to.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TREES = ("vmeter", "dsp", "tools", "tests")

THIRD_PARTY = ("numba", "llvmlite", "numpy", "scipy", "mcap", "mcap_ros2", "mcap_protobuf",
               "rerun", "dask", "distributed", "google.protobuf")
#: Calls that switch CPython's cyclic collector off or freeze the heap.
GC_TRICKS = {"disable", "freeze", "unfreeze", "set_threshold"}
#: Methods of a dict that change it (``sys.modules`` must not be changed).
MUTATING = {"pop", "popitem", "setdefault", "update", "clear", "__setitem__", "__delitem__"}

#: Files allowed a listed finding, each entry commented with why and until when.  Empty: the
#: tree holds none.
ALLOWED: dict[str, set[str]] = {}


def _private(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def _third_party(dotted: str) -> bool:
    return any(dotted == p or dotted.startswith(p + ".") for p in THIRD_PARTY)


def _watched(dotted: str) -> bool:
    return _third_party(dotted) or dotted.split(".")[0] in sys.stdlib_module_names


def _chain(node) -> tuple[str, list[str]] | None:
    """``(root name, [attr, ...])`` of ``a.b.c`` (``None`` when it is not rooted at a name)."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        return node.id, parts[::-1]
    return None


def _root_of(node):
    """The Name under an expression built by attributes, calls and subscripts, or None."""
    while isinstance(node, (ast.Attribute, ast.Call, ast.Subscript)):
        node = node.func if isinstance(node, ast.Call) else node.value
    return node.id if isinstance(node, ast.Name) else None


class _Checker:
    def __init__(self, tree: ast.Module, rel: str):
        self.tree, self.rel = tree, rel
        self.found: list[tuple[int, str]] = []
        self.imported: dict[str, str] = {}  # local name -> dotted name it stands for
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.asname:
                        self.imported[a.asname] = a.name
                    else:
                        top = a.name.split(".")[0]
                        self.imported[top] = top
                    self._check_dotted(node, a.name, f"import {a.name}")
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                self._check_dotted(node, node.module, f"from {node.module} import ...")
                for a in node.names:
                    dotted = f"{node.module}.{a.name}"
                    self.imported[a.asname or a.name] = dotted
                    if _watched(node.module) and _private(a.name):
                        self.add(node, f"from {node.module} import {a.name}")

    def add(self, node, what: str) -> None:
        self.found.append((node.lineno, what))

    def _check_dotted(self, node, dotted: str, what: str) -> None:
        if _watched(dotted) and any(_private(p) for p in dotted.split(".")):
            self.add(node, what)

    def dotted(self, node) -> str | None:
        """The dotted name of an attribute chain rooted at an imported name, else None."""
        c = _chain(node)
        if c is None or c[0] not in self.imported:
            return None
        return ".".join([self.imported[c[0]], *c[1]])

    def run(self) -> list[tuple[int, str]]:
        self.inner = {id(n.value) for n in ast.walk(self.tree) if isinstance(n, ast.Attribute)}
        self.in_forked_child = self._forked_children()
        for node in ast.walk(self.tree):
            self._attribute(node)
            self._getattr(node)
            self._gc(node)
            self._sys_modules(node)
            if isinstance(node, ast.ClassDef):
                self._subclass(node)
        for scope in [self.tree] + [n for n in ast.walk(self.tree)
                                    if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]:
            self._values_of_third_parties(scope)
        return sorted(set(self.found))

    def _forked_children(self) -> set[int]:
        """ids of the nodes inside ``if pid == 0:`` (or ``if not pid:``) after ``pid = os.fork()``."""
        pids = {t.id for n in ast.walk(self.tree) if isinstance(n, ast.Assign)
                and isinstance(n.value, ast.Call) and self.dotted(n.value.func) == "os.fork"
                for t in n.targets if isinstance(t, ast.Name)}
        out = set()
        for n in ast.walk(self.tree):
            if not isinstance(n, ast.If):
                continue
            t = n.test
            child = (isinstance(t, ast.Compare) and isinstance(t.left, ast.Name)
                     and t.left.id in pids and len(t.ops) == 1 and isinstance(t.ops[0], ast.Eq)
                     and isinstance(t.comparators[0], ast.Constant)
                     and t.comparators[0].value == 0) or (
                isinstance(t, ast.UnaryOp) and isinstance(t.op, ast.Not)
                and isinstance(t.operand, ast.Name) and t.operand.id in pids)
            if child:
                out |= {id(x) for b in n.body for x in ast.walk(b)}
        return out

    def _attribute(self, node) -> None:
        """The outermost attribute of each chain: its dotted name up to its first private part."""
        if not isinstance(node, ast.Attribute) or id(node) in self.inner:
            return
        d = self.dotted(node)
        if d == "os._exit" and id(node) in self.in_forked_child:
            return
        if d is None or not _watched(d):
            return
        parts = d.split(".")
        for i, p in enumerate(parts):
            if _private(p):
                self.add(node, ".".join(parts[:i + 1]))
                return

    def _getattr(self, node) -> None:
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "setattr", "hasattr", "delattr")
                and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
                and isinstance(node.args[1].value, str) and _private(node.args[1].value)):
            d = self.dotted(node.args[0]) if not isinstance(node.args[0], ast.Name) else \
                self.imported.get(node.args[0].id)
            if d is not None and _watched(d):
                self.add(node, f"{node.func.id}({d}, {node.args[1].value!r})")

    def _gc(self, node) -> None:
        if isinstance(node, ast.Attribute) and self.dotted(node) in {f"gc.{t}" for t in GC_TRICKS}:
            self.add(node, self.dotted(node))

    def _is_sys_modules(self, node) -> bool:
        return isinstance(node, ast.Attribute) and self.dotted(node) == "sys.modules"

    def _sys_modules(self, node) -> None:
        targets = []
        if isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign, ast.Delete)):
            targets = node.targets if isinstance(node, (ast.Assign, ast.Delete)) else [node.target]
        for t in targets:
            if self._is_sys_modules(t) or (isinstance(t, ast.Subscript)
                                           and self._is_sys_modules(t.value)):
                self.add(node, "sys.modules changed")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr in MUTATING and self._is_sys_modules(node.func.value):
                self.add(node, f"sys.modules.{node.func.attr}(...)")
            if (node.func.attr in ("setitem", "delitem") and node.args
                    and self._is_sys_modules(node.args[0])):
                blocks_import = (node.func.attr == "setitem" and len(node.args) == 3
                                 and isinstance(node.args[2], ast.Constant)
                                 and node.args[2].value is None)
                if not (blocks_import and self.rel.startswith("tests/")):
                    self.add(node, f"{node.func.attr}(sys.modules, ...)")

    def _subclass(self, cls: ast.ClassDef) -> None:
        bases = [d for d in (self.dotted(b) if isinstance(b, ast.Attribute)
                             else self.imported.get(getattr(b, "id", "")) for b in cls.bases)
                 if d is not None and _watched(d)]
        if not bases:
            return
        own = {t.attr for n in ast.walk(cls) for t in _assigned(n)
               if isinstance(t, ast.Attribute) and _root_of(t) == "self"}
        used = {n.attr: n for n in ast.walk(cls) if isinstance(n, ast.Attribute)
                and isinstance(n.value, ast.Name) and n.value.id == "self" and _private(n.attr)}
        for dotted in bases:
            theirs = _private_attributes(dotted)
            for name, node in used.items():
                if name in theirs:
                    self.add(node, f"self.{name} of {dotted}" + (" (replaced)" if name in own
                                                                 else ""))

    def _values_of_third_parties(self, scope) -> None:
        """Names bound in ``scope`` to what a third-party package returned, and their private
        attributes."""
        body = list(_own_nodes(scope))
        held: set[str] = set()
        changed = True
        while changed:
            changed = False
            for n in body:
                if isinstance(n, (ast.Assign, ast.AnnAssign)) and n.value is not None:
                    root = _root_of(n.value)
                    rooted = (root in held or (root in self.imported
                                               and _third_party(self.imported[root])))
                    if rooted and not isinstance(n.value, ast.Name):
                        for t in (n.targets if isinstance(n, ast.Assign) else [n.target]):
                            if isinstance(t, ast.Name) and t.id not in held:
                                held.add(t.id)
                                changed = True
        for n in body:
            if (isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                    and n.value.id in held and _private(n.attr)):
                self.add(n, f"{n.value.id}.{n.attr} (a value from a third-party package)")


def _assigned(node):
    if isinstance(node, ast.Assign):
        return node.targets
    if isinstance(node, (ast.AugAssign, ast.AnnAssign)):
        return [node.target]
    return []


def _own_nodes(scope):
    """The nodes of ``scope`` outside the functions and classes nested in it."""
    todo = list(ast.iter_child_nodes(scope))
    while todo:
        n = todo.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        yield n
        todo.extend(ast.iter_child_nodes(n))


def _private_attributes(dotted: str) -> set[str]:
    """Private names a watched class and its watched bases define: class attributes and the
    ``self._x`` their methods assign (read from their source with :mod:`ast`)."""
    module, _, name = dotted.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return set()
    out = set()
    for c in getattr(cls, "__mro__", ()):
        if not _watched(c.__module__) or c is object:
            continue
        out |= {k for k in vars(c) if _private(k)}
        try:
            src = textwrap.dedent(inspect.getsource(c))
        except (OSError, TypeError):
            continue
        for n in ast.walk(ast.parse(src)):
            for t in _assigned(n):
                if (isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name)
                        and t.value.id == "self" and _private(t.attr)):
                    out.add(t.attr)
    return out


def findings(path: Path, rel: str | None = None) -> list[str]:
    """``"rel:line: what"`` for each private access in the Python file at ``path``."""
    rel = rel or path.relative_to(ROOT).as_posix()
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return [f"{rel}:{line}: {what}" for line, what in _Checker(tree, rel).run()]


def _files():
    for top in TREES:
        yield from sorted((ROOT / top).rglob("*.py"))


def test_the_tree_uses_public_apis_only():
    files = [p for p in _files() if ".venv" not in p.parts]
    assert len(files) > 100
    bad = []
    for p in files:
        rel = p.relative_to(ROOT).as_posix()
        allowed = ALLOWED.get(rel, set())
        bad += [f for f in findings(p) if f.split(": ", 1)[1] not in allowed]
    assert not bad, "private names of dependencies or of CPython:\n" + "\n".join(bad)


# Each rule against code it must catch and code it must let through.
CAUGHT = {
    "import numpy as np\nx = np._core._multiarray_umath.__cpu_features__\n": "numpy._core",
    "import numba.core.dispatcher\nnumba.core.dispatcher._x = 1\n": "numba.core.dispatcher._x",
    "from numba.core.runtime import _nrt_python as c\n": "import _nrt_python",
    "import mcap._internal\n": "import mcap._internal",
    "from mcap._reader import x\n": "from mcap._reader import",
    "import os\nos._exit(0)\n": "os._exit",
    "import os\npid = os.fork()\nif pid:\n    os._exit(0)\n": "os._exit",  # the parent's
    "import sys\nf = sys._getframe(1)\n": "sys._getframe",
    "import atexit\nf = getattr(atexit, '_run_exitfuncs', None)\n": "_run_exitfuncs",
    "import gc\ngc.disable()\n": "gc.disable",
    "import gc\ngc.freeze()\n": "gc.freeze",
    "import sys\nsys.modules['yaml'] = None\n": "sys.modules changed",
    "import sys\ndel sys.modules['yaml']\n": "sys.modules changed",
    "import sys\nsys.modules.update(yaml=None)\n": "sys.modules.update",
    "from google.protobuf import _message\n": "from google.protobuf import _message",
    "import numba\ndef f(g):\n    d = numba.njit(g)\n    return d._cache\n": "d._cache",
    "import argparse\nclass P(argparse.ArgumentParser):\n    def __init__(self):\n"
    "        super().__init__()\n        self._negative_number_matcher = None\n":
        "self._negative_number_matcher",
}
PASSED = [
    "import numpy as np\nv = np.__version__\nx = np.zeros(3)\n",
    "import sys\nok = 'numba' in sys.modules\nm = sys.modules.get('x')\n",
    "import gc\ngc.collect()\non = gc.isenabled()\n",
    "from vmeter.io import _mcap\nx = _mcap.thing\n",  # vmeter's own private module
    "import argparse\nclass P(argparse.ArgumentParser):\n    def f(self):\n"
    "        self._mine = 1\n        return self._mine\n",
    "import dataclasses\ndef f(c):\n    d = dataclasses.replace(c)\n    return d._own\n",
    "import os\npid = os.fork()\nif pid == 0:\n    os._exit(0)\n",  # a forked child's end
]


@pytest.mark.parametrize("code,what", CAUGHT.items())
def test_each_rule_catches_its_case(tmp_path, code, what):
    p = tmp_path / "x.py"
    p.write_text(code)
    got = findings(p, "vmeter/x.py")
    assert any(what in f for f in got), got


@pytest.mark.parametrize("code", PASSED)
def test_public_use_passes(tmp_path, code):
    p = tmp_path / "x.py"
    p.write_text(code)
    assert findings(p, "vmeter/x.py") == []


def test_missing_package_idiom_only_in_tests(tmp_path):
    p = tmp_path / "x.py"
    p.write_text("import sys\ndef test(monkeypatch):\n"
                 "    monkeypatch.setitem(sys.modules, 'nptdms', None)\n")
    assert findings(p, "tests/x.py") == []
    assert findings(p, "vmeter/x.py") != []
