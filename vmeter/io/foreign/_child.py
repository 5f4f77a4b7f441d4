"""Format libraries that may block, run in a child process under a deadline.

A C library reading a damaged file (h5py's HDF5) can loop for ever, or allocate gigabytes, in
a call that Ctrl-C does not reach.  Such a reader runs in a child process, and this process
waits for each of its answers with a deadline: :class:`Child` is one reader, killed by
:meth:`Child.close` (on any exit path of the source that holds it, Ctrl-C and SIGTERM
included) and when an answer is late.

The children are forked by one *zygote* per process: a fresh interpreter
(:mod:`subprocess`, so nothing of the calling program is re-run in it, unlike
:mod:`multiprocessing`'s "spawn" and "forkserver", which re-import the caller's main script),
single-threaded, that imports the libraries once and forks a new reader for each file
(milliseconds), handing it one end of a socket pair (:func:`socket.send_fds`).  The zygote is
the readers' parent: it kills one when asked and reaps it, so a process id is never signalled
after it was reused.  It and its readers ignore SIGINT (the caller handles Ctrl-C), write
nothing to the terminal (stdout and stderr are ``/dev/null``; warnings come back as messages),
and end when the caller's end of their socket closes -- a reader busy in the library ends by
its alarm (:class:`Alarm`) -- so nothing outlives a killed caller for long.

Messages are length-prefixed pickles (both ends are this module's code).  On a platform without
``fork`` and ``socket.send_fds``, :func:`available` is false and readers run in-process.
"""

from __future__ import annotations

import atexit
import io
import math
import os
import pickle
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

__all__ = ["CHILD_MEMORY_BYTES", "START_TIMEOUT_S", "Alarm", "Child", "ChildDied",
           "ChildTimeout", "available", "recv", "send"]

#: Seconds the zygote may take to start (a new interpreter importing numpy and the format
#: library; no foreign byte is read yet).
START_TIMEOUT_S = 120.0
#: Address space a reader may add to what it was forked with (Linux ``RLIMIT_AS``): reading
#: blocks of 65536 samples needs a few MB; a damaged length field may ask for gigabytes.
CHILD_MEMORY_BYTES = 2 << 30

_LEN = struct.Struct("<Q")


class ChildTimeout(Exception):
    """A reader gave no answer within its deadline (it has been killed)."""


class ChildDied(Exception):
    """A reader ended without an answer (``how``: its exit code or signal, when known)."""


def available() -> bool:
    """Whether readers can run in child processes here (POSIX: fork and fd passing)."""
    return hasattr(os, "fork") and hasattr(socket, "send_fds") and bool(sys.executable)


# --- framing --------------------------------------------------------------------------------

def send(sock: socket.socket, obj) -> None:
    """Send one message: a pickle whose arrays travel as raw buffers (pickle protocol 5)."""
    bufs: list = []
    head = pickle.dumps(obj, protocol=5, buffer_callback=bufs.append)
    views = [b.raw() for b in bufs]
    sock.sendall(struct.pack(f"<{2 + len(views)}Q", len(head), len(views),
                             *(v.nbytes for v in views)) + head)
    for v in views:
        sock.sendall(v)


def _recv_into(sock: socket.socket, buf, deadline: float | None) -> None:
    view = memoryview(buf).cast("B")
    n, got = view.nbytes, 0
    while got < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ChildTimeout
            sock.settimeout(left)
        try:
            k = sock.recv_into(view[got:], n - got)
        except TimeoutError:
            raise ChildTimeout from None
        except OSError:
            raise ChildDied from None
        if k == 0:
            raise ChildDied
        got += k


def _recv_exact(sock: socket.socket, n: int, deadline: float | None) -> bytearray:
    buf = bytearray(n)
    _recv_into(sock, buf, deadline)
    return buf


def recv(sock: socket.socket, timeout_s: float | None = None):
    """Receive one message, within ``timeout_s`` (:class:`ChildTimeout`; :class:`ChildDied` when
    the other end closed)."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    n_head, n_bufs = struct.unpack("<2Q", _recv_exact(sock, 16, deadline))
    if n_bufs > 1 << 20:
        raise ChildDied
    sizes = struct.unpack(f"<{n_bufs}Q", _recv_exact(sock, 8 * n_bufs, deadline))
    head = _recv_exact(sock, n_head, deadline)
    bufs = [_recv_exact(sock, k, deadline) for k in sizes]
    return pickle.loads(head, buffers=bufs)


def _pair() -> tuple[socket.socket, socket.socket]:
    """A connected socket pair with buffers for blocks of samples (fewer switches between the
    processes)."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    for s in (a, b):
        for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            try:
                s.setsockopt(socket.SOL_SOCKET, opt, 4 << 20)
            except OSError:
                pass
    return a, b


# --- the zygote (a process of its own) -------------------------------------------------------

def _zygote_main(ctl_fd: int, preload: list[str]) -> None:
    """Import ``preload``, say ready, then fork a reader for each socket handed over."""
    import importlib

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ctl = socket.socket(fileno=ctl_fd)
    for m in preload:
        try:
            importlib.import_module(m)
        except Exception:  # noqa: BLE001, S112 - the reader reports a missing library itself
            continue
    live: set[int] = set()
    ctl.sendall(b"R")
    while True:
        try:
            msg, fds, _, _ = socket.recv_fds(ctl, 64, 4)
        except OSError:
            msg, fds = b"", []
        if not msg:
            break
        for pid in list(live):  # reap the readers that ended
            try:
                if os.waitpid(pid, os.WNOHANG)[0]:
                    live.discard(pid)
            except ChildProcessError:
                live.discard(pid)
        if msg[:1] == b"F" and fds:
            pid = os.fork()
            if pid == 0:  # the reader
                ctl.close()
                code = 0
                try:
                    _reader_main(socket.socket(fileno=fds[0]))
                except BaseException:  # noqa: BLE001 - its parent hears EOF
                    code = 1
                # The reader ends as this interpreter would: SystemExit unwinds out of the
                # zygote's loop (nothing of the caller lives here; _Zygote.stop does nothing in
                # a zygote), and an alarm ends a library's exit handler that hangs.
                signal.signal(signal.SIGALRM, signal.SIG_DFL)
                signal.alarm(5)
                sys.exit(code)
            for fd in fds:
                os.close(fd)
            live.add(pid)
            ctl.sendall(_LEN.pack(pid))
        elif msg[:1] == b"K" and len(msg) >= 9:
            (pid,) = _LEN.unpack(msg[1:9])
            if pid in live:  # not reaped yet: the id is still this reader's
                try:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                except (ProcessLookupError, ChildProcessError):
                    pass
                live.discard(pid)
            ctl.sendall(b"k")
        else:
            for fd in fds:
                os.close(fd)
    for pid in live:  # the caller is gone: so are its readers
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _cap_memory() -> None:
    try:
        import resource

        with io.open("/proc/self/statm") as f:
            vm_bytes = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        cap = vm_bytes + CHILD_MEMORY_BYTES
        _, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard == resource.RLIM_INFINITY or cap < hard:
            resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    except (ImportError, OSError, ValueError):
        pass


def _reader_main(sock: socket.socket) -> None:
    """A forked reader: its first message names the function to run and its arguments."""
    import importlib

    _cap_memory()
    module, function, args = recv(sock)
    getattr(importlib.import_module(module), function)(sock, *args)


class Alarm:
    """Context manager: SIGALRM's default action (the process ends) ``seconds`` after entry
    unless the block ends first, so a reader stuck in a library call ends even when its caller
    is gone."""

    def __init__(self, timeout_s: float):
        self.seconds = int(math.ceil(timeout_s)) + 5
        self.on = hasattr(signal, "alarm")
        if self.on:
            signal.signal(signal.SIGALRM, signal.SIG_DFL)

    def __enter__(self):
        if self.on:
            signal.alarm(self.seconds)
        return self

    def __exit__(self, *exc):
        if self.on:
            signal.alarm(0)


class _Zygote:
    """The zygote of the calling process (started on first use, restarted if it died)."""

    _lock = threading.Lock()
    _proc: subprocess.Popen | None = None
    _ctl: socket.socket | None = None
    _preload: tuple[str, ...] = ()
    _owner = 0  # the pid that started it (a forked copy of the caller starts its own)

    @classmethod
    def _start(cls, preload):
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        root = str(Path(__file__).resolve().parents[3])  # the folder holding vmeter/
        code = ("import sys; sys.path.insert(0, sys.argv[1]); "
                "from vmeter.io.foreign._child import _zygote_main; "
                "_zygote_main(int(sys.argv[2]), sys.argv[3:])")
        try:
            proc = subprocess.Popen(
                [sys.executable, "-c", code, root, str(theirs.fileno()), *preload],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                pass_fds=(theirs.fileno(),), close_fds=True)
        finally:
            theirs.close()
        try:
            ours.settimeout(START_TIMEOUT_S)
            if ours.recv(1) != b"R":
                raise ChildDied("the reader process did not start")
        except (OSError, ChildDied):
            ours.close()
            proc.kill()
            proc.wait()
            raise ChildDied("the reader process did not start") from None
        ours.settimeout(None)
        cls._proc, cls._ctl, cls._preload = proc, ours, tuple(preload)
        cls._owner = os.getpid()

    @classmethod
    def fork(cls, preload) -> tuple[int, socket.socket]:
        """A new reader: its pid and this end of its socket."""
        with cls._lock:
            if cls._owner != os.getpid():  # inherited through a fork: not this process's
                cls._proc = cls._ctl = None
            for attempt in (0, 1):
                if cls._proc is None or cls._proc.poll() is not None or not set(
                        preload) <= set(cls._preload):
                    cls._stop()
                    cls._start(preload)
                ours, theirs = _pair()
                try:
                    socket.send_fds(cls._ctl, [b"F"], [theirs.fileno()])
                    cls._ctl.settimeout(START_TIMEOUT_S)
                    (pid,) = _LEN.unpack(bytes(_recv_exact(cls._ctl, _LEN.size, None)))
                    cls._ctl.settimeout(None)
                    return pid, ours
                except (OSError, ChildDied, ChildTimeout):
                    ours.close()
                    cls._stop()
                    if attempt:
                        raise ChildDied("the reader process did not start") from None
                finally:
                    theirs.close()
        raise ChildDied("the reader process did not start")  # pragma: no cover

    @classmethod
    def kill(cls, pid: int) -> None:
        """Kill and reap reader ``pid`` (if it is still the zygote's)."""
        with cls._lock:
            if cls._ctl is None or cls._owner != os.getpid():
                return
            try:
                cls._ctl.settimeout(10.0)
                cls._ctl.sendall(b"K" + _LEN.pack(pid))
                cls._ctl.recv(1)
            except OSError:
                cls._stop()
            else:
                cls._ctl.settimeout(None)

    @classmethod
    def _stop(cls) -> None:
        ctl, proc = cls._ctl, cls._proc
        cls._ctl = cls._proc = None
        if ctl is not None:
            ctl.close()  # the zygote ends on EOF, and kills its readers
        if proc is not None:
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    @classmethod
    def stop(cls) -> None:
        """End the zygote (at exit; in a forked copy of the caller, only forget it)."""
        with cls._lock:
            if cls._owner == os.getpid():
                cls._stop()
            cls._proc = cls._ctl = None


atexit.register(_Zygote.stop)


class Child:
    """One reader process running ``module.function(sock, *args)`` (see the module notes).

    Parameters
    ----------
    module, function : str
        The function the reader runs; it talks over the socket with :func:`send`/:func:`recv`.
    args : tuple
        Its arguments (picklable).
    preload : list of str
        Modules the zygote imports once (the format library).
    """

    def __init__(self, module: str, function: str, args: tuple, preload: list[str]):
        self.pid, self.sock = _Zygote.fork(preload)
        try:
            send(self.sock, (module, function, args))
        except OSError:
            self.close()
            raise ChildDied from None

    def send(self, obj) -> None:
        """Send the reader a message."""
        try:
            send(self.sock, obj)
        except OSError:
            raise ChildDied from None

    def recv(self, timeout_s: float):
        """The reader's next message within ``timeout_s``; a late reader is killed
        (:class:`ChildTimeout`)."""
        try:
            return recv(self.sock, timeout_s)
        except ChildTimeout:
            self.close()
            raise

    def close(self) -> None:
        """Kill the reader (it only reads) and close the socket."""
        sock, self.sock = self.sock, None
        if sock is not None:
            sock.close()
            _Zygote.kill(self.pid)
