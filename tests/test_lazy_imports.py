"""vmeter.io and vmeter.instrument load their heavy names on first use (lazy_loader), and every
name they export resolves."""

import subprocess
import sys

import pytest


def _loaded_after(statement: str, modules: tuple[str, ...]) -> dict:
    code = (f"import sys; {statement}; "
            f"print(repr({{m: m in sys.modules for m in {modules!r}}}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return eval(out.stdout)


def test_the_run_path_does_not_load_the_recording_reader_and_writer():
    loaded = _loaded_after("import vmeter.io.record_run",
                           ("vmeter.io.reader", "vmeter.io.writer", "mcap", "google.protobuf"))
    assert not any(loaded.values()), loaded


def test_an_unrecorded_run_does_not_load_the_recording_libraries(tmp_path):
    """``vmeter run --no-record`` writes no file: neither MCAP nor protobuf is imported."""
    code = ("import sys; sys.argv = ['vmeter', 'run', '--duration', '0.2', '--no-record']\n"
            "from vmeter.cli import main\n"
            "assert main(sys.argv[1:]) == 0\n"
            "print(sorted(m for m in ('vmeter.io.reader', 'vmeter.io.writer', 'mcap', "
            "'google.protobuf') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_the_meter_block_contract_does_not_load_numba():
    loaded = _loaded_after("import vmeter.instrument.block",
                           ("numba", "vmeter.instrument.meter", "vmeter.instrument.simulation"))
    assert not any(loaded.values()), loaded


@pytest.mark.parametrize("package", ["vmeter.io", "vmeter.instrument"])
def test_every_exported_name_resolves(package):
    import importlib

    mod = importlib.import_module(package)
    assert mod.__all__
    for name in mod.__all__:
        obj = getattr(mod, name)
        assert getattr(obj, "__name__", name) == name, (package, name)
        assert name in dir(mod)
    with pytest.raises(AttributeError):
        mod.no_such_name  # noqa: B018
