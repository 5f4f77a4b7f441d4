"""No scheduler makes a command hang or print a traceback: ``--scheduler`` addresses are parsed
with Dask's own comm parsing, a connection has a deadline (``--scheduler-timeout``), a cluster
with no workers is one line after it, and nothing is written to ``--out`` before the cluster
answered.

Against real things on 127.0.0.1: a silent TCP socket that accepts and never answers, a real
HTTP server (``http.server``), a real Dask scheduler with no workers (``LocalCluster`` with
``n_workers=0``), and a real Ctrl-C (SIGINT) of ``vmeter analyze A B`` on a local cluster.
"""

from __future__ import annotations

import contextlib
import http.server
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from vmeter.cli import main

ROOT = Path(__file__).resolve().parents[1]
SPEC = """
name = "sched"
base = "default"
spectra = ["VC-C"]
[parameters."tube.window.top_width_m"]
values = [0.046]
"""


@pytest.fixture
def spec(tmp_path):
    p = tmp_path / "spec.toml"
    p.write_text(SPEC)
    return p


def _refused(capsys, argv) -> str:
    try:
        rc = main(argv)
    except SystemExit as exc:  # a usage error (argparse)
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


@contextlib.contextmanager
def silent_tcp():
    """A TCP service on 127.0.0.1 that accepts connections and never says a word."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)
    held = []
    stop = threading.Event()

    def accept():
        s.settimeout(0.1)
        while not stop.is_set():
            try:
                held.append(s.accept()[0])
            except OSError:
                pass

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{s.getsockname()[1]}"
    finally:
        stop.set()
        t.join()
        for c in held:
            c.close()
        s.close()


@contextlib.contextmanager
def http_server():
    """A real HTTP server on 127.0.0.1 (what a Dask dashboard port is)."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield srv.server_address[1]
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.mark.parametrize("address, words", [
    ("foo", "not a Dask address"),
    ("tcp://", "not a Dask address"),
    ("http://127.0.0.1:8787/status", "http:// does not reach a Dask scheduler"),
    ("inproc://x", "inproc:// does not reach a Dask scheduler"),
    ("tcp://127.0.0.1:0", "a port in 1..65535"),
])
def test_bad_addresses_are_one_line(tmp_path, capsys, spec, address, words):
    out = tmp_path / "out"
    line = _refused(capsys, ["study", str(spec), "--out", str(out), "--scheduler", address])
    assert words in line
    assert not out.exists()
    line = _refused(capsys, ["analyze", str(spec), str(spec), "--scheduler", address])
    assert words in line


def test_empty_scheduler_is_a_usage_error(tmp_path, capsys, spec):
    out = tmp_path / "out"
    line = _refused(capsys, ["study", str(spec), "--out", str(out), "--scheduler", ""])
    assert "--scheduler" in line and "empty address" in line
    assert not out.exists()
    _refused(capsys, ["analyze", str(spec), "--scheduler", " "])


def test_silent_tcp_service_times_out(tmp_path, capsys, spec):
    out = tmp_path / "out"
    with silent_tcp() as addr:
        line = _refused(capsys, ["study", str(spec), "--out", str(out), "--scheduler", addr,
                                 "--scheduler-timeout", "1.5"])
    assert "no Dask scheduler answered within 1.5 s" in line
    assert not out.exists()


def test_http_server_is_not_a_scheduler(tmp_path, capsys, spec):
    out = tmp_path / "out"
    with http_server() as port:
        line = _refused(capsys, ["study", str(spec), "--out", str(out), "--scheduler",
                                 f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "1.5"])
    assert ("not a Dask scheduler" in line or "no Dask scheduler answered" in line), line
    assert "EiB" not in line
    assert not out.exists()


def test_closed_port_cannot_connect(tmp_path, capsys, spec):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    line = _refused(capsys, ["study", str(spec), "--out", str(out), "--scheduler",
                             f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "1"])
    assert "cannot connect" in line or "no Dask scheduler answered" in line
    assert not out.exists()


def test_scheduler_without_workers_is_one_line_after_the_deadline(tmp_path, capsys, spec):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        line = _refused(capsys, ["study", str(spec), "--out", str(out), "--scheduler", addr,
                                 "--scheduler-timeout", "2"])
        assert "has no workers (none joined within 2 s" in line
        assert not out.exists()
        line = _refused(capsys, ["analyze", str(spec), str(spec), "--scheduler", addr,
                                 "--scheduler-timeout", "1"])
        assert "has no workers" in line


def test_local_cluster_leaves_port_8787_alone():
    """Another program on 8787 (Dask's default dashboard port) changes nothing: the local
    cluster starts without a warning and its HTTP server is on the loopback."""
    import warnings

    from vmeter.studies.cluster import dask_client

    other = socket.socket()
    try:
        other.bind(("", 8787))
        other.listen()
    except OSError:
        pass  # (in use already: by another program, which is the case tested)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with dask_client(workers=1) as client:
                assert client.submit(sum, [1, 2]).result(timeout=120) == 3
                http = client.scheduler_info()["services"]["dashboard"]
        assert not [w for w in caught if "8787" in str(w.message)], [str(w.message) for w in caught]
        with socket.create_connection(("127.0.0.1", 8787), timeout=5):
            pass  # (8787 is still the other program's)
        assert http != 8787
    finally:
        other.close()


@pytest.mark.slow
@pytest.mark.parametrize("after_s", [1.0, 4.0])  # while the cluster starts; while it works
def test_ctrl_c_of_analyze_on_dask_prints_only_interrupted(tmp_path, after_s):
    """Table 1's five recordings, each four times, on a local Dask cluster (work for well over
    ``after_s`` on two workers: the five alone took ~3 s there on a quick host, and a SIGINT
    after that found the command leaving), SIGINT ``after_s`` after its worker processes
    appeared: the one line ``interrupted``, exit 130, nothing from Dask's shutdown."""
    recs = [ROOT / "recordings" / f"table1-exp{k}.mcap" for k in range(1, 6)] * 4
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "vmeter.cli", "analyze", *map(str, recs),
                             "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)
    try:
        t0 = time.monotonic()
        me = os.getpid()
        while time.monotonic() - t0 < 120:  # until the cluster's worker processes exist
            kids = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True,
                                  text=True).stdout.split()
            if len(kids) >= 2 or proc.poll() is not None:
                break
            time.sleep(0.2)
        assert proc.poll() is None and me
        time.sleep(after_s)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    lines = [x for x in err.splitlines() if x.strip()]
    assert proc.returncode == 130, err
    assert lines == ["vmeter analyze: interrupted"], err
