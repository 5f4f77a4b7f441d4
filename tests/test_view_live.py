"""Live destinations: the web server binds where asked; a viewer going away never stops a run."""

from __future__ import annotations

import socket
import time

import pytest

from vmeter.instrument.block import synthetic_blocks
from vmeter.view import open_view

pytestmark = pytest.mark.slow


def _listening(host, port) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def test_live_server_dies_mid_run_warns_once_and_run_goes_on(tmp_path):
    warnings = []
    out = tmp_path / "run.rrd"
    sink = open_view(live=True, save=out, quiet=True)
    sink._warn = warnings.append
    srv = sink.servers[0]
    assert _listening("127.0.0.1", srv.grpc_port) and _listening("127.0.0.1", srv.web_port)
    blocks = synthetic_blocks(n_blocks=6, n=1000)
    for b in blocks[:3]:
        sink.log_block(b)
    srv.stop()                                     # the viewer server goes away
    sink.poll()
    for b in blocks[3:]:
        sink.log_block(b)
    sink.poll()
    sink.close()
    assert len(warnings) == 1 and "live viewer" in warnings[0], warnings
    assert out.exists() and out.stat().st_size > 0   # the file got everything regardless


def test_viewer_gone_after_connect_warns_once(tmp_path):
    """A viewer that goes away once connected costs one warning, not one per block (a URL where
    nothing listens at all is refused up front: test_view_cli)."""
    warnings = []
    viewer = open_view(live=True, quiet=True)  # a real viewer to connect to, then stopped
    sink = open_view(connect=f"rerun+http://127.0.0.1:{viewer.servers[0].grpc_port}/proxy")
    viewer.close()
    sink._warn = warnings.append
    for b in synthetic_blocks(n_blocks=3, n=1000):
        sink.log_block(b)
    t0 = time.monotonic()
    sink.close()
    assert time.monotonic() - t0 < 20
    assert len(warnings) == 1 and "viewer at" in warnings[0], warnings


def test_close_stops_the_servers():
    sink = open_view(live=True, quiet=True)
    srv = sink.servers[0]
    assert sink.urls[0].startswith(f"http://127.0.0.1:{srv.web_port}/?url=rerun%2Bhttp")
    sink.close()
    assert srv.proc.poll() is not None
    assert not _listening("127.0.0.1", srv.grpc_port) and not _listening("127.0.0.1", srv.web_port)
