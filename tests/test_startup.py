"""The start-up pause of the garbage collector (vmeter._startup): only a process the command line
owns pauses it, ``vmeter run`` ends it after its first chunk, and it changes no result."""

import gc
import json
import os
import subprocess
import sys

from vmeter import _startup
from vmeter.cli import main

# A `vmeter run` in its own process, recording whether the collector was on when the run loop
# ended the pause and how things stand when main() returns.
_SPY = """
import gc, json, sys
from vmeter.cli import main
from vmeter.instrument import simulation as R
seen = []
end = R.end_pause
def spy():
    seen.append(gc.isenabled())
    end()
R.end_pause = spy
sys.argv = ["vmeter", "run", "--duration", "0.3", "--no-record", "--json"] + sys.argv[1:]
rc = main()
print("SPY " + json.dumps(dict(rc=rc, seen=seen, enabled=gc.isenabled(),
                              frozen=gc.get_freeze_count())))
"""


def _spy(*args):
    r = subprocess.run([sys.executable, "-c", _SPY, *args], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    summary, spy = r.stdout.split("SPY ")
    return json.loads(summary), json.loads(spy)


def test_a_run_process_collects_again_after_its_first_chunk():
    summary, d = _spy()
    assert d["rc"] == 0
    # paused up to the first chunk, collecting again afterwards (the start-up heap frozen)
    assert d["seen"][0] is False
    assert d["enabled"] and d["frozen"] > 0
    assert "reading_mean_kg_s" in summary


def test_the_pause_changes_no_result():
    paused, _ = _spy("--seed", "4")
    gc.collect()
    # the same run in this process, which main(argv) does not pause
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["run", "--duration", "0.3", "--no-record", "--json", "--seed", "4"]) == 0
    here = json.loads(buf.getvalue())
    for key in ("reading_mean_kg_s", "reading_rms_error_kg_s", "dphi_rms_rad"):
        assert paused[key] == here[key]


def test_main_with_argv_leaves_the_collector_alone(capsys):
    frozen = gc.get_freeze_count()
    assert main(["run", "--duration", "0.2", "--no-record"]) == 0
    assert gc.isenabled() and not _startup.is_paused()
    assert gc.get_freeze_count() == frozen


def test_pause_is_a_no_op_when_collection_is_off():
    gc.disable()
    try:
        _startup.pause()
        assert not _startup.is_paused()
        _startup.end_pause()
        assert not gc.isenabled()
    finally:
        gc.enable()
    _startup.end_pause()  # nothing paused: nothing happens
    assert gc.isenabled()


# The script's end (vmeter._startup.leave): exit handlers and flushed output, no teardown.  The
# witness is a file written and never flushed: only the interpreter's teardown writes it out.
_LEAVE = """
import atexit, sys, threading, time
witness = open(sys.argv.pop(1), "w")
witness.write("torn down")
atexit.register(lambda: print("handler ran"))
if "--thread" in sys.argv:
    sys.argv.remove("--thread")
    threading.Thread(target=lambda: (time.sleep(3), print("thread done"))).start()
from vmeter.cli import entry
sys.argv = ["vmeter"] + sys.argv[1:]
entry()
"""


def _leave(tmp_path, *args):
    w = tmp_path / "witness.txt"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # block-buffered
    r = subprocess.run([sys.executable, "-c", _LEAVE, str(w), *args], capture_output=True,
                       text=True, timeout=300, env=env)
    return r, w.read_text()


def test_the_script_leaves_without_teardown_after_exit_handlers(tmp_path):
    r, witness = _leave(tmp_path, "run", "--duration", "0.3", "--no-record", "--json")
    assert r.returncode == 0, r.stderr
    body, _, tail = r.stdout.rpartition("}")
    assert json.loads(body + "}")["duration_s"] == 0.3  # all of it, flushed
    assert tail.strip() == "handler ran"  # atexit ran
    assert witness == ""  # no teardown


def test_the_script_keeps_exit_codes(tmp_path):
    r, witness = _leave(tmp_path, "run", "--duration", "-1", "--no-record")  # main returns 2
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stdout.strip() == "handler ran" and witness == ""
    r, witness = _leave(tmp_path, "run", "--no-such-option")  # argparse's SystemExit(2)
    assert r.returncode == 2 and witness == "torn down"  # Python's own exit


def test_the_script_exits_as_usual_while_a_thread_runs(tmp_path):
    r, witness = _leave(tmp_path, "--thread", "run", "--duration", "0.3", "--no-record")
    assert r.returncode == 0, r.stderr
    assert "thread done" in r.stdout and witness == "torn down"  # waited for, as Python does
