"""Where a meter's view goes: a live web viewer, an existing viewer, a native viewer, a file.

:func:`open_view` builds a :class:`ViewSink`; the run loop then calls ``log_model`` once,
``log_block`` per chunk and ``close`` at the end.  Each destination is its own recording
stream (same recording id): files get every sample, viewers a thinned stream.  A viewer that is
missing or goes away never stops the run: the sink warns once on stderr and drops it.
"""

from __future__ import annotations

import atexit
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
import uuid
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import rerun as rr

from vmeter.errors import DiskSpaceError, VmeterError
from vmeter.files import DISK_RESERVE_BYTES, claim, disk_reserve_bytes, free_bytes, mib
from vmeter.instrument.block import MeterBlock
from vmeter.model.geometry import TubeGeometry
from vmeter.view.layout import default_blueprint
from vmeter.view.meter_view import MeterView, merge_blocks

#: Live streams: at most this many full-rate samples per second (s1, s2, a0) ...
LIVE_RAW_MAX_HZ = 1000.0
#: ... output-rate samples per second, and 3D tube updates per second.
LIVE_OUT_MAX_HZ = 100.0
LIVE_TUBE_MAX_HZ = 25.0
#: ... casing acceleration samples per second (six series over the whole run: the heaviest plot).
LIVE_CASING_MAX_HZ = 250.0
#: Live streams go out in batches of about this much simulated time: a web viewer ingests a
#: few large chunks far faster than many small ones (a software-rendered web viewer fell
#: 60 s behind a 60 s run sent in 0.05 s chunks, 40 s behind with 0.25 s batches).
LIVE_BATCH_S = 1.0
#: How often (wall clock) a live destination's health is checked.
_HEALTH_PERIOD_S = 2.0


class ViewError(VmeterError):
    """A view destination that cannot be opened (bad file path, bad URL)."""


def free_port(bind: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``bind`` right now."""
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET,
                       socket.SOCK_STREAM) as s:
        s.bind((bind, 0))
        return int(s.getsockname()[1])


def _check_listening(url: str, timeout_s: float = 3.0) -> None:
    """Refuse a ``--connect`` URL where nothing listens (Rerun would connect lazily, log its
    failures on the console, and the run would end as if it had been shown)."""
    from urllib.parse import urlsplit

    u = urlsplit(url.replace("rerun+", "", 1).replace("rerun://", "http://", 1))
    try:
        host, port = u.hostname, u.port or (443 if u.scheme == "https" else 80)
    except ValueError:  # a port that is not a number
        raise ViewError(f"`connect` {url}: not a valid URL") from None
    if not host:
        raise ViewError(f"`connect` {url}: no host in the URL")
    try:
        conn = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise ViewError(f"`connect` {url}: no viewer listens at {host}:{port} "
                        f"({exc.strerror or exc}); start one (rerun), or use `live=True`") from None
    with conn:
        if u.scheme == "https":  # TLS: the HTTP/2 greeting below is not spoken in clear
            return
        # a Rerun viewer's gRPC server speaks HTTP/2: given the client preface and an empty
        # SETTINGS frame it answers with its own SETTINGS frame (type 4).  Anything else there
        # (another service) would leave rerun's connect_grpc waiting for ever.
        try:
            conn.sendall(_H2_PREFACE)
            head = conn.recv(9)
        except OSError:
            head = b""
        if len(head) < 4 or head[3] != 4:
            raise ViewError(f"`connect` {url}: something listens at {host}:{port} but it is "
                            f"not a Rerun viewer (no gRPC answer in {timeout_s:g} s)")


#: HTTP/2 client connection preface and an empty SETTINGS frame (RFC 9113, 3.4 and 6.5).
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def _wait_listening(host: str, port: int, proc: subprocess.Popen, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            return False
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def rerun_cli() -> list[str]:
    """The ``rerun`` binary shipped with rerun-sdk (run directly: ``python -m rerun_cli`` is a
    wrapper whose child would outlive a terminate)."""
    env_path = os.environ.get("RERUN_CLI_PATH")
    if env_path:
        return [env_path]
    try:
        import rerun_cli
    except ImportError as exc:
        raise ViewError("the rerun CLI (rerun-sdk's rerun_cli) is not installed") from exc
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.exists():
        raise ViewError(f"the rerun CLI is missing: {exe}")
    return [str(exe)]


#: Bind addresses that mean every interface of the host.
_ANY_ADDRESS = ("0.0.0.0", "::", "")


def _local_host(bind: str) -> str:
    """The address this process connects to for a server bound to ``bind``."""
    return {"0.0.0.0": "127.0.0.1", "": "127.0.0.1", "::": "::1"}.get(bind, bind)


def host_address() -> str:
    """A name or address of this host that other machines can reach: its host name when that
    resolves to an address other than a loopback one, else the address of the interface that
    routes outwards (no packet is sent), else the host name."""
    import ipaddress

    name = socket.gethostname()
    try:
        found = {a[4][0] for a in socket.getaddrinfo(name, None)}
    except OSError:
        found = set()
    if any(not ipaddress.ip_address(a.split("%")[0]).is_loopback for a in found):
        return name
    for family, probe in ((socket.AF_INET, "192.0.2.1"), (socket.AF_INET6, "2001:db8::1")):
        try:
            with socket.socket(family, socket.SOCK_DGRAM) as s:
                s.connect((probe, 9))  # (UDP: only picks the route)
                addr = s.getsockname()[0]
        except OSError:
            continue
        if not ipaddress.ip_address(addr.split("%")[0]).is_loopback:
            return addr
    return name


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


@dataclass
class WebServer:
    """A ``rerun --serve-web`` child process: gRPC proxy + web viewer, both bound to ``bind``."""

    bind: str
    grpc_port: int
    web_port: int
    proc: subprocess.Popen

    @property
    def grpc_url(self) -> str:
        """The gRPC URL a recording stream of this process connects to."""
        return f"rerun+http://{_url_host(_local_host(self.bind))}:{self.grpc_port}/proxy"

    @property
    def viewer_url(self) -> str:
        """The web-viewer URL to open, pointing at the gRPC server; for a server on every
        interface (``0.0.0.0``, ``::``) with a name or address of this host
        (:func:`host_address`) that a browser elsewhere can open."""
        host = _url_host(host_address() if self.bind in _ANY_ADDRESS else self.bind)
        grpc = f"rerun+http://{host}:{self.grpc_port}/proxy"
        return f"http://{host}:{self.web_port}/?url={urllib.parse.quote(grpc, safe='')}"

    def alive(self) -> bool:
        """Whether the server process still runs."""
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> None:
        """Terminate the server (kill it after ``timeout_s``)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _die_with_parent(cmd: list[str]) -> list[str]:
    """On Linux, have the child get SIGTERM when this process dies (even by SIGKILL), so a
    killed run leaves no server behind (``setpriv --pdeathsig``; exec, so the pid is kept)."""
    setpriv = shutil.which("setpriv") if sys.platform.startswith("linux") else None
    return [setpriv, "--pdeathsig", "TERM", "--", *cmd] if setpriv else cmd


def serve_web(bind: str = "127.0.0.1", grpc_port: int | None = None, web_port: int | None = None,
              memory_limit: str = "1GiB", timeout_s: float = 20.0) -> WebServer:
    """Start a gRPC server (a Rerun Relay) and a web viewer on ``bind`` (a ``rerun
    --serve-web`` child process).

    A child process rather than ``rr.serve_relay`` + ``rr.serve_web_viewer`` in this one: the
    relay's buffer (up to ``memory_limit``) and the serving work stay out of the meter's
    process, the sink sees the server exit (:meth:`WebServer.alive`) and stops it, and it does
    not end with one recording stream (an in-process relay shuts down when the stream it
    serves disconnects).
    """
    try:
        grpc_port = grpc_port or free_port(bind)
        web_port = web_port or free_port(bind)
    except OSError as exc:  # a name that does not resolve, an address not on this machine
        raise ViewError(f"`bind` {bind}: cannot listen there ({exc.strerror or exc})") from None
    cmd = rerun_cli() + ["--serve-web", "--bind", bind, "--port", str(grpc_port),
                         "--web-viewer-port", str(web_port),
                         "--server-memory-limit", memory_limit]
    env = dict(os.environ, RERUN_ANALYTICS="off")
    proc = subprocess.Popen(_die_with_parent(cmd), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=env, start_new_session=True)
    ok = (_wait_listening(_local_host(bind), grpc_port, proc, timeout_s)
          and _wait_listening(_local_host(bind), web_port, proc, timeout_s))
    if not ok:
        err = ""
        if proc.poll() is not None:
            err = (proc.stderr.read() or b"").decode(errors="replace").strip().splitlines()
            err = err[-1] if err else ""
        srv = WebServer(bind, grpc_port, web_port, proc)
        srv.stop()
        raise ViewError(f"could not start the Rerun web viewer on {bind} "
                        f"(ports {grpc_port}, {web_port}){': ' + err if err else ''}")
    # Nothing reads its stderr from now on: do not let a full pipe block it.
    proc.stderr.close()
    return WebServer(bind, grpc_port, web_port, proc)


@dataclass
class _Target:
    name: str
    rec: rr.RecordingStream
    view: MeterView
    is_viewer: bool
    server: WebServer | None = None
    alive: bool = True
    last_check: float = field(default_factory=time.monotonic)
    batch_s: float = 0.0
    pending: list = field(default_factory=list)

    def add(self, block: MeterBlock) -> None:
        """Log ``block`` now, or (with ``batch_s``) once a batch's worth has come in."""
        if self.batch_s <= 0:
            self.view.log_block(block)
            return
        self.pending.append(block)
        if sum(b.n_samples * b.dt_ns for b in self.pending) >= self.batch_s * 1e9:
            self.send_pending()

    def send_pending(self) -> None:
        if self.pending:
            blocks, self.pending = self.pending, []
            self.view.log_block(merge_blocks(blocks))


#: Live sinks whose run has ended but whose viewer still serves it (see :func:`serve_held`).
_HELD: list["ViewSink"] = []


class ViewSink:
    """The destinations of one run's view; see :func:`open_view`."""

    def __init__(self, targets: list[_Target], *, final_paths: dict[str, tuple[Path, Path]] | None = None,
                 warn=None, hold: bool = False, claims: dict | None = None, blueprint=None):
        self._targets = targets
        #: The layout the destinations were opened with.
        self.blueprint = blueprint
        self._final_paths = final_paths or {}
        self._claims = claims or {}  # each file's vmeter.files.claim, by final path
        self._warn = warn or (lambda msg: print(f"vmeter view: warning: {msg}", file=sys.stderr))
        self._closed = False
        self._hold = hold
        # each file's disk keeps a reserve free (as a recording's: vmeter.io.writer); by target
        # (and never less than RRD_FLOOR_BYTES: Rerun's file writer is never let fill it)
        self._room = {f"file {final}": (tmp, final, max(
            disk_reserve_bytes(final, cap=RRD_RESERVE_BYTES), RRD_FLOOR_BYTES))
                      for tmp, final in self._final_paths.values()}
        self._t0_ns = None  # data time: of the first block logged, of the last one's end
        self._t_end_ns = 0

    @property
    def urls(self) -> list[str]:
        """Web-viewer URLs of the live destinations."""
        return [t.server.viewer_url for t in self._targets if t.server is not None]

    @property
    def servers(self) -> list[WebServer]:
        """The web servers of the live destinations."""
        return [t.server for t in self._targets if t.server is not None]

    def has_live_viewer(self) -> bool:
        """Whether a viewer destination is still connected."""
        return any(t.alive and t.is_viewer for t in self._targets)

    def _drop(self, t: _Target, why: str) -> None:
        if not t.alive:
            return
        t.alive = False
        # Stop sending to it; its stream is not flushed again (that would block on a dead peer).
        self._warn(f"{t.name}: {why}; the run goes on without it")

    def _each(self, fn) -> None:
        for t in self._targets:
            if not t.alive:
                continue
            try:
                fn(t)
            except Exception as exc:  # a viewer that went away must not stop the run
                if not t.is_viewer:
                    raise ViewError(f"{t.name}: {exc}") from exc
                self._drop(t, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
                continue
            if t.is_viewer and time.monotonic() - t.last_check > _HEALTH_PERIOD_S:
                t.last_check = time.monotonic()
                self._check(t)

    def _check(self, t: _Target, timeout_s: float = 1.0) -> None:
        if t.server is not None and not t.server.alive():
            self._drop(t, "the viewer server exited")
            return
        try:
            t.rec.flush(timeout_sec=timeout_s)
        except Exception as exc:
            self._drop(t, str(exc).splitlines()[0] if str(exc) else "viewer not reachable")

    def log_model(self, geometry: TubeGeometry | None, freq_hz=None, t_abs=None, t_demod_abs=None,
                  psd_freq_hz=None, psd=None, cum_rms=None, *, axis: str = "ay",
                  raw_amplitude_m: float | None = None, compensation: bool = False) -> None:
        """Static model data to every destination; see :meth:`MeterView.log_model`.

        With ``raw_amplitude_m`` (the drive amplitude |y_act|) or a ``geometry`` the blueprint
        is sent again with the raw panel's y range set from it
        (:func:`vmeter.view.layout.raw_range_um`) and the 3D view framed on the tube, seen from
        the front (:func:`vmeter.view.layout.tube_eye`). With ``compensation``
        it has the compensation panel.
        """
        nodes = None if geometry is None else geometry.node_xyz_m

        def one(t: _Target) -> None:
            if raw_amplitude_m is not None or nodes is not None or compensation:
                t.rec.send_blueprint(default_blueprint(raw_amplitude_m, nodes, compensation),
                                     make_active=True,
                                     make_default=True)
            t.view.log_model(geometry, freq_hz, t_abs, t_demod_abs, psd_freq_hz, psd, cum_rms,
                             axis=axis)

        self._each(one)

    def use_blueprint(self, blueprint) -> None:
        """Make ``blueprint`` every destination's active and default layout (a recording that
        is not a simulated run: :func:`vmeter.view.layout.floor_blueprint`,
        :func:`~vmeter.view.layout.meter_log_blueprint`)."""
        self._each(lambda t: t.rec.send_blueprint(blueprint, make_active=True,
                                                  make_default=True))

    def each_view(self, fn: Callable[[MeterView], None], data_s: float = 0.0,
                  t0_ns: int | None = None) -> None:
        """Call ``fn(view)`` with every destination's :class:`MeterView` (each thins what it
        logs as its destination needs): for an imported log's streams, ``data_s`` seconds of
        data from ``t0_ns`` on (its disk reserve is checked as for :meth:`log_block`).
        """
        if data_s > 0:
            self._check_room(data_s)
        self._each(lambda t: fn(t.view))
        if t0_ns is not None and data_s > 0:
            if self._t0_ns is None:
                self._t0_ns = t0_ns
            self._t_end_ns = max(self._t_end_ns, t0_ns + int(round(data_s * 1e9)))

    def log_block(self, block: MeterBlock) -> None:
        """One block to every destination (thinned and batched for viewers).

        Raises
        ------
        DiskSpaceError
            When a file's disk is down to its reserve: the file is finished first (complete
            up to the blocks before this one) and stays.
        """
        self._check_room(block.n_samples * block.dt_ns / 1e9)
        self._each(lambda t: t.add(block))
        if self._t0_ns is None:
            self._t0_ns = block.t0_ns
        self._t_end_ns = max(self._t_end_ns, block.t0_ns + block.n_samples * block.dt_ns)

    def _check_room(self, block_s: float) -> None:
        """Finish any file whose next block would take its disk below the reserve, and raise."""
        logged_s = (self._t_end_ns - self._t0_ns) / 1e9 if self._t0_ns is not None else 0.0
        for t in self._targets:
            room = self._room.get(t.name)
            if room is None or not t.alive:
                continue
            tmp, final, reserve = room
            free = free_bytes(final.parent)
            if free is None or free - 4 * _RRD_BYTES_PER_S_GUESS * block_s >= reserve:
                continue  # far from it (a .rrd takes ~1 MB per second of data)
            self._flush_file(t)  # near it: what is on the disk, and at what rate
            size = tmp.stat().st_size if tmp.exists() else 0
            rate = size / logged_s if logged_s > 0 and size else _RRD_BYTES_PER_S_GUESS
            free = free_bytes(final.parent)
            if free is None or free - 1.5 * rate * block_s >= reserve:
                continue
            t.rec.disconnect()  # (the footer)
            t.alive = False
            self._finish_file(str(final))
            raise DiskSpaceError(
                f"{final}: the .rrd stopped after {logged_s:.3f} s of data: its next block "
                f"would leave less than the {mib(reserve)} vmeter keeps free on its disk "
                f"({mib(free)} free); the file is complete up to there", data_s=logged_s,
                free_bytes=free, reserve_bytes=reserve)

    def send_chunks(self, chunks) -> None:
        """Forward already-logged chunks (e.g. from an .rrd file) to every destination."""
        chunks = list(chunks)
        self._each(lambda t: t.rec.send_chunks(chunks))

    def _send_pending(self) -> None:
        self._each(lambda t: t.send_pending())

    def flush(self) -> None:
        """Wait until every live destination has received what was logged."""
        self._send_pending()
        for t in self._targets:
            if t.alive and t.is_viewer:
                self._check(t, timeout_s=30.0)

    def poll(self) -> None:
        """Check the viewers' health now (drops, with one warning, those that went away)."""
        for t in self._targets:
            if t.alive and t.server is not None and not t.server.alive():
                self._drop(t, "the viewer server exited")

    def serve(self, serve_s: float | None = None, file=None) -> None:
        """Keep the live viewers serving what was logged until Ctrl-C (or ``serve_s`` seconds).

        Returns early when every viewer went away.  The caller closes the sink afterwards.
        """
        if not self.servers:
            return
        file = file or sys.stderr
        self.flush()
        urls = ", ".join(self.urls)
        print(f"vmeter: serving the finished run at {urls}; Ctrl-C to stop", file=file, flush=True)
        t_end = None if serve_s is None else time.monotonic() + serve_s
        try:
            while (t_end is None or time.monotonic() < t_end) and self.has_live_viewer():
                time.sleep(0.2)
                self.poll()
        except KeyboardInterrupt:
            pass

    def close(self, *, stop_servers: bool = True, discard: bool = False) -> None:
        """Flush everything, finish the files, and stop the web servers.

        With ``discard`` (an aborted run) the ``.part`` files are removed and no file is
        replaced.  A sink opened with ``hold`` (a live run) finishes its files but keeps its
        viewers serving the finished run until :func:`serve_held` (the command's last step).
        """
        if self._closed:
            return
        if self._hold and not discard and self.servers:
            self._hold = False
            self._send_pending()
            for t in self._targets:  # the files are complete: finish them now
                if not t.is_viewer and t.alive:
                    self._flush_file(t)
                    t.rec.disconnect()
                    t.alive = False
            self._rename_files()
            _HELD.append(self)
            return
        self._closed = True
        if not discard:
            self._send_pending()
        failed = None  # a file that could not be finished (e.g. the disk is full)
        for t in self._targets:
            if (discard or failed) and not t.is_viewer:
                t.rec.disconnect()
                continue
            if t.alive:
                try:
                    if t.is_viewer:
                        t.rec.flush(timeout_sec=3.0)
                    else:
                        self._flush_file(t)
                except Exception as exc:
                    if not t.is_viewer:
                        failed = (f"{t.name}: {str(exc).splitlines()[0]}"
                                  f"{_disk_note(self._final_paths)}; nothing was saved")
                    else:
                        self._drop(t, str(exc).splitlines()[0])
            if not t.is_viewer or t.alive:
                t.rec.disconnect()
        self._rename_files(discard or failed is not None)  # (no half-written file stays)
        if stop_servers:
            for srv in self.servers:
                srv.stop()
        if failed is not None:
            raise ViewError(failed)

    def _part_bytes(self) -> int:
        """Bytes written so far to the ``.part`` files."""
        total = 0
        for tmp, _final in self._final_paths.values():
            try:
                total += tmp.stat().st_size
            except OSError:
                pass
        return total

    def _flush_file(self, t: _Target) -> None:
        """Flush a file target for as long as its files grow.

        Rerun's file writer that stops on a full disk can leave ``flush`` waiting for ever; the
        flush is asked in slices of :data:`FLUSH_SLICE_S` and given up (``RuntimeError``) once
        the ``.part`` files have not grown for :data:`FILE_STALL_S`.  A flush that fails at
        once (not by its timeout) raises its own error.
        """
        size, since = self._part_bytes(), time.monotonic()
        while True:
            t0 = time.monotonic()
            try:
                t.rec.flush(timeout_sec=FLUSH_SLICE_S)
                return
            except Exception:
                if time.monotonic() - t0 < 0.9 * FLUSH_SLICE_S:
                    raise  # a failure, not the slice's end
            now_size = self._part_bytes()
            if now_size != size:
                size, since = now_size, time.monotonic()
            elif time.monotonic() - since >= FILE_STALL_S:
                raise RuntimeError(f"Rerun's file writer stopped: the file did not grow for "
                                   f"{FILE_STALL_S:g} s")

    def _rename_files(self, discard: bool = False) -> None:
        for key in list(self._final_paths):
            self._finish_file(key, discard)

    def _finish_file(self, key: str, discard: bool = False) -> None:
        """Rename a file's ``.part`` over it (or remove it) and release the file's claim."""
        tmp, final = self._final_paths.pop(key)
        owner = self._claims.pop(key, None)
        try:
            if tmp.exists():
                if discard:
                    tmp.unlink()
                elif owner is not None:
                    owner.replace(tmp)
                else:
                    os.replace(tmp, final)
        finally:
            if owner is not None:
                owner.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


#: Free space a ``.rrd`` file needs on its disk before Rerun's file sink is started: once its
#: writes fail, Rerun's file sink never finishes (its flush times out, and the process then
#: waits for it at exit).
RRD_MIN_FREE_BYTES = 4 << 20
#: Free space a ``.rrd`` leaves on its disk (at most half of what was free at its start;
#: :func:`vmeter.files.disk_reserve_bytes`): a file that would go below it is finished and the
#: run stops (a 60 s run's .rrd is ~60 MB).
RRD_RESERVE_BYTES = DISK_RESERVE_BYTES
#: Free space a ``.rrd`` always leaves on its disk, whatever its reserve: Rerun's file writer
#: that meets a full disk can stop without finishing its flush (the run would then wait for it),
#: so vmeter's own writes never take the disk there.
RRD_FLOOR_BYTES = 2 << 20
_RRD_BYTES_PER_S_GUESS = 2e6  # above what a default run's .rrd takes (~1 MB/s)


#: A file target's flush waits in slices of this many seconds (s).
FLUSH_SLICE_S = 2.0
#: ... and gives up once its files have not grown for this long (s).
FILE_STALL_S = 30.0


def _disk_note(final_paths: dict) -> str:
    """`` (its disk had N MiB free)`` for the first file of ``final_paths`` whose disk is below
    the reserve (why Rerun's file sink fails without saying so), else ``""``."""
    for _tmp, final in final_paths.values():
        free = free_bytes(final.parent)
        if free is not None and free < DISK_RESERVE_BYTES:
            return f" (its disk had {mib(free)} free)"
    return ""


def serve_held(serve_s: float | None = None, file=None) -> None:
    """Serve the finished live runs (sinks opened with ``hold``) until Ctrl-C, then close them.

    A command that ran with ``--live`` calls this as its last step, after printing its results,
    so the web viewer keeps showing the whole run instead of losing its data source.
    """
    try:
        for sink in list(_HELD):
            sink.serve(serve_s, file=file)
    finally:
        _close_held()


@atexit.register
def _close_held() -> None:
    # a command that ended another way (an error, Ctrl-C during the run) stops them here
    while _HELD:
        _HELD.pop().close()


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in (
        "darwin", "win32")


def open_view(*, live: bool = False, connect: str | None = None, spawn: bool = False,
              save: Path | str | None = None, bind: str = "127.0.0.1", app_id: str = "vmeter",
              recording_id: str | None = None, grpc_port: int | None = None,
              web_port: int | None = None, quiet: bool = False, force: bool = False,
              hold: bool = False, warn: Callable[[str], None] | None = None,
              blueprint=None) -> ViewSink:
    """Open the view destinations of a run.

    Parameters
    ----------
    live : bool
        Serve gRPC + a web viewer on ``bind`` and print the URL to open (stderr).
    connect : str, optional
        Stream to an existing viewer or server, e.g. ``rerun+http://127.0.0.1:9876/proxy``.
    spawn : bool
        Start the native viewer (needs a display; without one: a warning, no viewer).
    save : path, optional
        Write an ``.rrd`` file with every sample (claimed, :func:`vmeter.files.claim`, and
        written to a temporary file beside it that is renamed on close).
    bind : str
        Address the live servers listen on.
    app_id, recording_id : str
        Rerun application and recording ids (one recording id for all destinations).
    grpc_port, web_port : int, optional
        Ports for ``live`` (default: free ports).
    quiet : bool
        Do not print the live URL.
    force : bool
        Replace an existing ``save`` file (otherwise that is an error).
    hold : bool
        With ``live``: :meth:`ViewSink.close` keeps the viewer serving the finished run until
        :func:`serve_held` (instead of stopping the server, which leaves the page with "Data
        source failed").
    warn : callable, optional
        Called with each warning, one line that names parameters as :mod:`vmeter.errors`
        says (default: :func:`warnings.warn`).
    blueprint : rerun.blueprint.Blueprint, optional
        The layout every destination starts with (default:
        :func:`vmeter.view.layout.default_blueprint`, a simulated run's).

    Returns
    -------
    ViewSink
        With no destination at all it logs nothing (a run without a view).
    """
    if warn is None:
        def warn(msg):
            warnings.warn(msg, stacklevel=3)

    rid = recording_id or str(uuid.uuid4())
    bp = default_blueprint() if blueprint is None else blueprint
    targets: list[_Target] = []
    finals: dict[str, tuple[Path, Path]] = {}
    claims: dict = {}

    def stream() -> rr.RecordingStream:
        return rr.RecordingStream(app_id, recording_id=rid, send_properties=False)

    def viewer_view(rec):
        return MeterView(rec, raw_max_hz=LIVE_RAW_MAX_HZ, out_max_hz=LIVE_OUT_MAX_HZ,
                         tube_max_hz=LIVE_TUBE_MAX_HZ, casing_max_hz=LIVE_CASING_MAX_HZ)

    if connect is not None:  # (refused before a file or a server is started)
        if not connect.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ViewError(f"`connect` {connect}: expected a URL like "
                            "rerun+http://127.0.0.1:9876/proxy")
        _check_listening(connect)
    if save is not None:
        final = Path(save)
        if final.suffix != ".rrd":
            raise ViewError(f"`save` {final}: the file name must end in .rrd")
        if final.is_dir():
            raise ViewError(f"`save` {final}: is a directory")
        if final.exists() and not force:
            raise ViewError(f"`save` {final}: exists; refusing to overwrite it (use `force=True`)")
        if not final.parent.exists():
            raise ViewError(f"`save` {final}: directory {final.parent} does not exist")
        owner = claim(final)  # (one writer of the file: another one is refused)
        tmp = None
        try:
            if final.exists() and not force:
                raise ViewError(f"`save` {final}: exists; refusing to overwrite it (use "
                                "`force=True`)")
            # before any Rerun stream exists (one that fails to save warns as it is dropped)
            fd, tmp = owner.create_temp(".rrd")
            os.close(fd)
            free = free_bytes(final.parent)
            if free is not None and free < RRD_MIN_FREE_BYTES:  # Rerun's save() waits for
                # ever when its first write fails
                raise ViewError(f"{final}: its disk has only {mib(free)} free (a .rrd needs "
                                f"{mib(RRD_MIN_FREE_BYTES)} to start)")
            rec = stream()
            try:
                rec.save(tmp, default_blueprint=bp)
            except Exception as exc:
                raise ViewError(f"`save` {final}: {exc}") from exc
        except BaseException:
            if tmp is not None:
                tmp.unlink(missing_ok=True)
            owner.release()
            raise
        targets.append(_Target(f"file {final}", rec, MeterView(rec), is_viewer=False))
        finals[str(final)] = (tmp, final)
        claims[str(final)] = owner
    if live:
        try:
            server = serve_web(bind, grpc_port, web_port)
        except ViewError:
            ViewSink(targets, final_paths=finals, claims=claims).close(discard=True)
            raise
        rec = stream()
        rec.connect_grpc(server.grpc_url, default_blueprint=bp)
        targets.append(_Target("live viewer", rec, viewer_view(rec), is_viewer=True,
                               server=server, batch_s=LIVE_BATCH_S))
        if not quiet:
            print(f"vmeter: live view at {server.viewer_url}", file=sys.stderr)
    if connect is not None:
        rec = stream()
        try:
            rec.connect_grpc(connect, default_blueprint=bp)
        except Exception as exc:
            ViewSink(targets, final_paths=finals, claims=claims).close(discard=True)
            raise ViewError(f"`connect` {connect}: {exc}") from exc
        targets.append(_Target(f"viewer at {connect}", rec, viewer_view(rec), is_viewer=True,
                               batch_s=LIVE_BATCH_S))
    if spawn:
        if not _has_display():
            warn("`spawn=True` needs a display (no DISPLAY/WAYLAND_DISPLAY); no native viewer, "
                 "use `live=True` for the web viewer")
        else:
            rec = stream()
            try:
                rec.spawn(port=free_port("127.0.0.1"), default_blueprint=bp)
                targets.append(_Target("native viewer", rec, viewer_view(rec), is_viewer=True,
                                       batch_s=LIVE_BATCH_S))
            except Exception as exc:
                warn(f"`spawn=True`: could not start the native viewer ({exc})")
    return ViewSink(targets, final_paths=finals, hold=hold and live, claims=claims, blueprint=bp)
