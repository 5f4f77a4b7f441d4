"""Library messages name parameters; the command line prints flags.

Library code (everything outside ``vmeter/cli``) writes a parameter as Python spells it, in
backquotes (`` `fs_hz` ``, `` `force=True` ``); ``vmeter.cli`` turns each into the flag that sets
it, so a script sees the name it passed and a shell user the flag they typed.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from vmeter.cli import main
from vmeter.cli._flags import COMMAND_FLAGS, FLAGS, flagged
from vmeter.errors import PARAMETER, InputDataError, VmeterError, params_in

ROOT = Path(__file__).resolve().parents[1]
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def _library_files():
    files = [p for p in (ROOT / "vmeter").rglob("*.py") if p.parent.name != "cli"]
    return sorted(files + list((ROOT / "dsp").rglob("*.py")))


def _texts(path: Path):
    """(line, text) of each string constant of ``path`` that is not a docstring and not an
    element of a list display (the argv of a child process: ``["--serve-web", ...]``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            first = node.body[0] if node.body else None
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                skip.add(id(first.value))
        if isinstance(node, ast.List):
            skip.update(id(e) for e in node.elts)
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            yield node.lineno, node.value


def _flag_texts(paths):
    return [f"{p.relative_to(ROOT)}:{line}: {text!r}"
            for p in paths for line, text in _texts(p) if FLAG.search(text)]


def test_no_library_message_names_a_flag():
    """Messages, warnings and notes of the library name parameters, not ``--flags``."""
    found = _flag_texts(_library_files())
    assert not found, ("library text names a command-line flag; write the parameter in "
                       "backquotes and give its flag in vmeter/cli/_flags.py:\n" + "\n".join(found))


def test_the_scan_sees_flags_where_they_are():
    """The same scan over vmeter/cli finds the flags the commands do name (it can fail)."""
    found = _flag_texts(sorted((ROOT / "vmeter" / "cli").glob("*.py")))
    assert any("--record" in f for f in found) and any("--force" in f for f in found)


def _library_parameter_names() -> set[str]:
    names = set()
    for p in _library_files():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                names.update(x.arg for x in [*a.posonlyargs, *a.args, *a.kwonlyargs])
            elif isinstance(node, ast.ClassDef):  # dataclass fields
                names.update(s.target.id for s in node.body
                             if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name))
    return names


def test_every_named_parameter_is_a_parameter_with_a_flag():
    """Each backquoted name in library text is a parameter (or field) of the library, and
    the command line has a flag for it."""
    named = {m.group(1): f"{p.relative_to(ROOT)}:{line}"
             for p in _library_files() for line, text in _texts(p)
             for m in PARAMETER.finditer(text)}
    assert {"fs_hz", "force", "out", "mapping", "save", "scheduler"} <= set(named)
    params = _library_parameter_names()
    flags = set(FLAGS).union(*COMMAND_FLAGS.values())
    assert not {n: w for n, w in named.items() if n not in params}
    assert not {n: w for n, w in named.items() if n not in flags}


def test_flagged_replaces_parameters_only():
    assert flagged("`fs_hz` 0: must be > 0; use `force=True`", "import") == "--fs 0: must be > 0; use --force"
    assert flagged("`out` a.txt: must end in .mcap", "import") == "--record a.txt: must end in .mcap"
    assert flagged("`out` a: not a folder", "experiment") == "--out a: not a folder"
    assert flagged("`progress=True` and out_dir and `x`", "study") == "progress=True and out_dir and x"
    assert params_in("`fs_hz` 1 and `force=True`, `fs_hz` again") == ("fs_hz", "force")


def _csv(tmp_path: Path) -> Path:
    src = tmp_path / "log.csv"
    src.write_text("time_s,ay,ax\n" + "".join(f"{i / 100},{i % 3},0\n" for i in range(50)))
    return src


def test_the_library_error_carries_the_parameter(tmp_path):
    """A script calling the importer sees its own parameter's name, as data and in the text."""
    from vmeter.io.importer import import_file

    with pytest.raises(InputDataError) as e:
        import_file(_csv(tmp_path), tmp_path / "out.txt")
    assert e.value.params == ("out",)
    assert str(e.value).startswith(f"`out` {tmp_path / 'out.txt'}: must end in .mcap")
    with pytest.raises(InputDataError) as e:
        import_file(_csv(tmp_path), tmp_path / "out.mcap", fs_hz=-1.0)
    assert e.value.params == ("fs_hz",) and "--" not in str(e.value)


@pytest.mark.parametrize("argv, line", [
    (["import", "{src}", "--record", "{tmp}/out.txt"], "--record {tmp}/out.txt: must end in .mcap"),
    (["import", "{src}", "--record", "{tmp}/o.mcap", "--fs", "-2"],
     "--fs -2.0: must be a positive number of Hz"),
    (["import", "{src}", "--record", "{tmp}/o.mcap", "--map", "ay=ay", "--map", "ax=ay"],
     "--map: channel 'ay' is mapped twice"),
    (["import", "{src}", "--record", "{tmp}/o.mcap", "--map", "ay=ay", "--unit", "ax=g"],
     "--unit ax: ax is not mapped (--map)"),
    (["import", "{src}", "--record", "{tmp}/o.mcap", "--time", "t_ms"],
     "{src}: --time t_ms: no such column; the file has: time_s, ay, ax"),
    (["import", "{src}", "--record", "{tmp}/o.mcap", "--map", "ay=ay", "--scale", "ax=2"],
     "--scale ax: ax is not mapped (--map)"),
    (["import", "{src}", "--record", "{tmp}/exists.mcap"],
     "{tmp}/exists.mcap exists; refusing to overwrite it (use --force)"),
])
def test_the_command_line_shows_flags(argv, line, tmp_path, capsys):
    src = _csv(tmp_path)
    (tmp_path / "exists.mcap").write_bytes(b"keep")
    argv = [a.format(src=src, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"vmeter {argv[0]}: error: {line.format(src=src, tmp=tmp_path)}"), err
    assert "`" not in err[0]
    assert (tmp_path / "exists.mcap").read_bytes() == b"keep"


def test_the_view_flags(tmp_path, capsys):
    """``vmeter view``'s own checks and the view module's both speak flags."""
    rec = ROOT / "recordings" / "table1-exp1.mcap"
    assert main(["view", str(rec), "--save", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"vmeter view: error: --save {tmp_path / 'x.txt'}: the file name must end in .rrd"


def test_errors_without_parameters_are_unchanged():
    assert flagged(str(VmeterError("a.csv: no such file")), "import") == "a.csv: no such file"
