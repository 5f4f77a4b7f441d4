"""The ``vmeter`` script ends with the interpreter's own shutdown: exit handlers run, files
left open are flushed and closed by their own code, and the exit code is the command's."""

import json
import os
import subprocess
import sys

# The witness is a file written and never flushed nor closed: only the interpreter's shutdown
# writes it out.
_ENTRY = """
import atexit, sys
witness = open(sys.argv.pop(1), "w")
witness.write("closed at shutdown")
atexit.register(lambda: print("handler ran"))
from vmeter.cli import entry
sys.argv = ["vmeter"] + sys.argv[1:]
entry()
"""


def _entry(tmp_path, *args):
    w = tmp_path / "witness.txt"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # block-buffered
    r = subprocess.run([sys.executable, "-c", _ENTRY, str(w), *args], capture_output=True,
                       text=True, timeout=600, env=env)
    return r, w.read_text()


def test_the_script_ends_with_the_interpreters_shutdown(tmp_path):
    r, witness = _entry(tmp_path, "run", "--duration", "0.3", "--no-record", "--json")
    assert r.returncode == 0, r.stderr
    body, _, tail = r.stdout.rpartition("}")
    assert json.loads(body + "}")["duration_s"] == 0.3  # all of it, flushed
    assert tail.strip() == "handler ran"  # atexit ran
    assert witness == "closed at shutdown"


def test_the_script_keeps_exit_codes(tmp_path):
    r, witness = _entry(tmp_path, "run", "--duration", "-1", "--no-record")  # main returns 2
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stdout.strip() == "handler ran" and witness == "closed at shutdown"
    r, witness = _entry(tmp_path, "run", "--no-such-option")  # argparse's SystemExit(2)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert witness == "closed at shutdown"


def test_a_reader_that_leaves_early_is_no_error(tmp_path):
    """``vmeter run | head -c 0``: the output ends, the command does not fail, nothing is
    printed about the closed pipe."""
    from pathlib import Path

    vmeter = Path(sys.executable).parent / "vmeter"
    proc = subprocess.Popen([str(vmeter), "run", "--duration", "0.3", "--no-record"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader has gone before anything is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=600) == 0, err
    assert err == "", err
