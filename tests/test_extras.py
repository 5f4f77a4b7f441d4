"""The core runs without the optional extras; what needs one says which in one line."""

import subprocess
import sys

BLOCK = "import sys; sys.modules.update(matplotlib=None, dask=None, distributed=None); "


def _run(code, tmp_path):
    return subprocess.run([sys.executable, "-c", BLOCK + code], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)


def test_model_commands_without_plots_or_dask(tmp_path):
    out = _run("from vmeter.cli import main; sys.exit(main(['modes']))", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "sensitivity" in out.stdout.lower()


def test_png_without_matplotlib_names_the_extra(tmp_path):
    png = tmp_path / "t.png"
    out = _run(f"from vmeter.cli import main; sys.exit(main(['response', '--png', {str(png)!r}]))",
               tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "vmeter[plots]" in lines[0] and "Traceback" not in out.stderr
    assert not png.exists()


def test_dask_client_without_distributed_names_the_extra(tmp_path):
    out = _run("from vmeter.studies.runner import dask_client\n"
               "from vmeter.errors import VmeterError\n"
               "try:\n    dask_client().__enter__()\n"
               "except VmeterError as e:\n    print(e)\n", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "vmeter[dask]" in out.stdout
