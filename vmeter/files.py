"""Writing output files whole or not at all, one writer per file, no temporary file left over.

One owner for the rules of every file vmeter writes (recordings, imports, ``.rrd`` files, CSV,
JSON, markdown, PNG and ``.npz`` outputs).  Errors become one-line
:class:`vmeter.errors.VmeterError`.

One writer per file.  A writer first takes the file's :class:`Claim` (:func:`claim`): an
exclusive advisory lock (``fcntl.flock``) on a lock file beside it, ``.NAME.vmeter-lock``,
which holds the writer's pid.  A second writer of the same path -- another process or this
one -- is refused in one line; ``force`` replaces only a file that no writer holds.  The lock
is released, and its lock file removed, when the writer is done; a killed writer's lock goes
with its process (the kernel drops it), and its lock file is removed by the next claim in that
folder.

Whole or not at all.  A file written in one go (:func:`write_text_atomic`, ...) is written to a
temporary file beside it and renamed over it (:meth:`Claim.replace`), which refuses when the
file changed since it was claimed (a program that takes no lock wrote it).

No temporary file left over.  Temporary files are named
``.NAME.part-<pid>-<host>-<8 hex>[.suffix]``: the pid and host name of the process that writes
them.  The command line turns SIGTERM (as Python does SIGINT) into an exception, so the writers'
cleanup runs; the temporary files of a writer that was killed outright (SIGKILL) are found by
:func:`stale_temps` (their pid is no live process of this host) and removed by the next claim in
that folder, which says so in one line.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from vmeter.errors import VmeterError, require

#: Free space an output that grows with its run (a recording, a ``.rrd``) leaves on its disk by
#: default: this, or half of what is free when it starts if that is less.
DISK_RESERVE_BYTES = 64 << 20


def free_bytes(path) -> int | None:
    """Free bytes for this user on the file system of ``path`` (or of its nearest existing
    folder); None when that cannot be told."""
    p = Path(path)
    while not p.exists() and p.parent != p:
        p = p.parent
    try:
        return shutil.disk_usage(p).free
    except OSError:
        return None


def mib(n: float) -> str:
    """``n`` bytes as ``"12.3 MiB"`` (the disk-space messages)."""
    return f"{n / 2**20:.1f} MiB"


def disk_reserve_bytes(path, cap: int = DISK_RESERVE_BYTES) -> int:
    """The free space a growing output at ``path`` keeps: ``cap``, or half of what is free now
    if that is less (a nearly full disk can still take a small file); 0 (no reserve) when the
    free space cannot be told."""
    free = free_bytes(path)
    return 0 if free is None else min(int(cap), free // 2)


def _mode() -> int:
    um = os.umask(0)
    os.umask(um)
    return 0o666 & ~um


# -- one writer per file ------------------------------------------------------------------------

#: A temporary file of a vmeter writer: ``.NAME.part-<pid>-<host>-<8 hex>`` and a suffix.
_TEMP_RE = re.compile(r"^\.(?P<name>.+)\.part-(?P<pid>[0-9]+)-(?P<host>[A-Za-z0-9]+)-"
                      r"[0-9a-f]{8}(?:\.[A-Za-z0-9]+)?$")


def _host_tag() -> str:
    """The host name as it goes into temporary file names (letters and digits only)."""
    tag = "".join(c for c in socket.gethostname().split(".")[0] if c.isascii() and c.isalnum())
    return tag[:24] or "host"


def lock_path(path) -> Path:
    """The lock file of ``path``: ``.NAME.vmeter-lock`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}.vmeter-lock")


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` is a live process of this host (a zombie, killed and not yet reaped by
    its parent, is not; a process of another user is)."""
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # (PermissionError: another user's process)
        return True
    try:  # Linux: the state after the command name in /proc/PID/stat
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in (b"Z", b"X")


@dataclass(frozen=True)
class StaleTemp:
    """A temporary file whose writer is gone (see :func:`stale_temps`)."""

    path: Path
    pid: int
    size_bytes: int


def stale_temps(folder) -> list[StaleTemp]:
    """The temporary files in ``folder`` whose writer, a process of this host, is no longer
    alive (killed with SIGKILL, or the machine stopped); sorted by name."""
    host = _host_tag()
    found = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    for e in entries:
        m = _TEMP_RE.match(e.name)
        if m is None or m["host"] != host or pid_alive(int(m["pid"])):
            continue
        try:
            if not e.is_file(follow_symlinks=False):
                continue
            size = e.stat(follow_symlinks=False).st_size
        except OSError:
            continue
        found.append(StaleTemp(Path(e.path), int(m["pid"]), size))
    return sorted(found, key=lambda t: t.path.name)


def remove_stale_temps(folder) -> list[StaleTemp]:
    """Remove :func:`stale_temps` of ``folder``, and the lock files that killed writers left
    there (no writer holds them, and the pid they name is gone); returns the temporary files
    removed."""
    removed = []
    for t in stale_temps(folder):
        try:
            t.path.unlink()
        except OSError:
            continue
        removed.append(t)
    try:
        locks = [e.path for e in os.scandir(folder) if _LOCK_RE.match(e.name)]
    except OSError:
        locks = []
    for p in locks:
        _remove_stale_lock(Path(p))
    return removed


#: A lock file of :func:`claim`.
_LOCK_RE = re.compile(r"^\..+\.vmeter-lock$")


def _try_lock(fd: int) -> bool:
    """Take the exclusive advisory lock (``flock``) of ``fd`` without waiting; False when
    another open file holds it.  Where there are no such locks (no ``fcntl``: Windows; a file
    system that refuses them) it is granted: writers are then not kept apart."""
    try:
        import fcntl
    except ImportError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError:
        return True
    return True


def _recorded_pid(fd: int) -> int | None:
    """The pid a lock file holds, or None."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 32).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _remove_stale_lock(path: Path) -> None:
    """Remove the lock file ``path`` when its writer is gone: the pid it names is not alive
    and no one holds its lock (taken here for the moment of the removal, as a writer that
    releases it does)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return
    try:
        pid = _recorded_pid(fd)
        if pid is None or pid_alive(pid) or not _try_lock(fd):
            return
        if same_file(fd, path) and _recorded_pid(fd) == pid:
            with contextlib.suppress(OSError):
                os.unlink(path)
    finally:
        os.close(fd)


def stale_note(temps: list[StaleTemp], removed: bool) -> str:
    """One line about stale temporary files: removed, or found (and removed by the next
    writer to their folder)."""
    n = len(temps)
    pids = sorted({t.pid for t in temps})
    whose = (f"a killed vmeter writer (pid {pids[0]})" if len(pids) == 1 else
             "killed vmeter writers (pids " + ", ".join(map(str, pids)) + ")")
    names = ", ".join(t.path.name for t in temps[:3]) + (", ..." if n > 3 else "")
    folder = temps[0].path.parent.absolute()
    what = (f"{n} temporary file{'s' if n != 1 else ''} of {whose} in {folder}: "
            f"{names} ({mib(sum(t.size_bytes for t in temps))})")
    return (f"removed {what}" if removed
            else f"found {what}; the next vmeter writer to that folder removes "
                 f"{'them' if n != 1 else 'it'}")


def _say_on_stderr(text: str) -> None:
    print(f"vmeter: note: {text}", file=sys.stderr, flush=True)


def _identity(path: Path):
    """What tells whether ``path`` changed: None when nothing is there."""
    try:
        st = os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def same_file(fd: int, path) -> bool:
    """Whether the open file ``fd`` is still the file at ``path`` (not removed, not replaced)."""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class Claim:
    """The exclusive claim of one file path by this process (made by :func:`claim`); a context
    manager that releases it.

    Attributes
    ----------
    path : Path
        The file claimed.
    removed : list of StaleTemp
        The stale temporary files the claim removed from the file's folder.
    """

    def __init__(self, path: Path, fd: int, removed: list[StaleTemp]):
        self.path = path
        self._fd: int | None = fd
        self._pid = os.getpid()  # (a forked child's copy never removes the lock file)
        self._before = _identity(path)
        self.removed = removed

    @property
    def held(self) -> bool:
        """Whether the claim is still held."""
        return self._fd is not None

    def temp_path(self, suffix: str = "") -> Path:
        """A new temporary file name beside the file (see the module notes); not created."""
        tag = f"part-{os.getpid()}-{_host_tag()}-{secrets.token_hex(4)}"
        return self.path.with_name(f".{self.path.name}.{tag}{suffix}")

    def create_temp(self, suffix: str = "") -> tuple[int, Path]:
        """Create a new temporary file beside the file (``O_EXCL``, mode 0600 until
        :meth:`replace`); returns its descriptor, open for writing, and its path."""
        while True:
            tmp = self.temp_path(suffix)
            try:
                return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC,
                               0o600), tmp
            except FileExistsError:
                continue
            except OSError as exc:
                raise VmeterError(f"{self.path}: cannot write ({exc.strerror})") from None

    def replace(self, tmp) -> Path:
        """Rename the finished temporary file ``tmp`` over the file, with the permissions
        the umask gives a new file.

        Raises
        ------
        VmeterError
            When the file changed since it was claimed (a program that takes no vmeter lock
            wrote it): it is left as it is and ``tmp`` is removed.
        """
        tmp = Path(tmp)
        try:
            if _identity(self.path) != self._before:
                with contextlib.suppress(OSError):
                    tmp.unlink()
                raise VmeterError(f"{self.path}: changed by another program while this "
                                  "command wrote it; left as it is, nothing written")
            os.chmod(tmp, _mode())
            os.replace(tmp, self.path)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise VmeterError(f"{self.path}: cannot write ({exc.strerror})") from None
        self._before = _identity(self.path)
        return self.path

    def release(self) -> None:
        """Give the file up: remove the lock file (while still holding its lock, so that a
        writer waiting on it sees it gone) and unlock.  Idempotent."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if os.getpid() == self._pid and same_file(fd, lock_path(self.path)):
                os.unlink(lock_path(self.path))
        except OSError:
            pass
        finally:
            os.close(fd)

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):  # (a claim dropped unreleased by an error path)
        with contextlib.suppress(Exception):
            self.release()


#: How long :func:`claim` waits for a lock held only for a moment (see there).
_BUSY_S = 1.0


def claim(path, *, say=None) -> Claim:
    """Claim ``path`` for writing: the one writer of that file until :meth:`Claim.release`.

    The claim also removes the :func:`stale_temps` of the file's folder (its parent is created
    if missing) and tells ``say`` so in one line.

    Parameters
    ----------
    path : path-like
        The file to write.
    say : callable, optional
        Called with the one-line note about removed stale temporary files (default: a
        ``vmeter: note:`` line on stderr).

    Returns
    -------
    Claim

    Raises
    ------
    VmeterError
        When another writer holds ``path``, ``path`` is a folder, or the lock file cannot be
        made (no such folder, no permission).
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise VmeterError(f"{path}: is a folder")
    lock = lock_path(path)
    busy_until = None
    while True:
        try:
            parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0),
                         0o666)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise VmeterError(f"{path}: its lock file {lock.name} is a symbolic link; "
                                  "refusing to write") from None
            raise VmeterError(f"{path}: cannot write ({exc.strerror})") from None
        if not _try_lock(fd):
            pid = _recorded_pid(fd)
            os.close(fd)
            if pid is None or not pid_alive(pid):
                # held, but not by the writer it names: a writer that has just taken it (its
                # pid not yet written) or one tidying a killed writer's lock file, each for
                # a moment
                busy_until = busy_until or time.monotonic() + _BUSY_S
                if time.monotonic() < busy_until:
                    time.sleep(0.005)
                    continue
            who = "" if pid is None else f" (pid {pid})"
            raise VmeterError(f"{path}: another vmeter writer{who} is writing it; refusing "
                              "to write it too (`force=True` does not replace a file being "
                              "written)")
        if same_file(fd, lock):
            break
        os.close(fd)  # the writer before released it (and removed the lock file): again
    try:
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
    except OSError:
        pass  # (the pid is for the message of a second writer only)
    removed = remove_stale_temps(parent)
    if removed:
        (say or _say_on_stderr)(stale_note(removed, removed=True))
    return Claim(path, fd, removed)


def _atomic(path: Path, write, suffix: str = "") -> Path:
    path = Path(path)
    with claim(path) as c:
        fd, tmp = c.create_temp(suffix)
        try:
            write(fd, tmp)
            return c.replace(tmp)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise VmeterError(f"{path}: cannot write ({exc.strerror})") from None
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise


def make_dirs(path, what: str = "`out_dir`") -> Path:
    """Create the folder ``path`` (and its parents) if it is missing; one line naming ``what``
    (as in :func:`vmeter.errors.check_duration_s`) when it cannot be (a file in the way, no
    permission, a read-only file system)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise VmeterError(f"{what} {path}: exists and is not a folder") from None
    except OSError as exc:
        raise VmeterError(f"{what} {path}: cannot create the folder ({exc.strerror})") from None
    return path


def write_npz_atomic(path, **arrays) -> Path:
    """Write ``arrays`` to ``path`` as a compressed ``.npz``, whole or not at all."""

    def write(fd, _tmp):
        import numpy as np

        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    return _atomic(path, write)


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` whole or not at all."""

    def write(fd, _tmp):
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    return _atomic(path, write)


def pyplot(what: str = "figures"):
    """``matplotlib.pyplot`` on the non-interactive Agg backend (the ``plots`` extra).

    Parameters
    ----------
    what : str
        What needs the figures, for the one-line error when matplotlib is missing.
    """
    matplotlib = require("matplotlib", "plots", what)
    matplotlib.use("Agg")
    return require("matplotlib.pyplot", "plots", what)


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG to ``path`` whole or not at all, and close it."""
    plt = pyplot()

    def write(fd, tmp):
        os.close(fd)
        fig.savefig(tmp, dpi=dpi, format="png")

    try:
        return _atomic(path, write, suffix=".png")
    finally:
        plt.close(fig)


def _plain(x):
    """JSON-ready plain data: numpy scalars and arrays unpacked, non-finite floats as None,
    objects with an ``as_dict()`` as that dict."""
    import math

    import numpy as np

    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return _plain(x.item())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, (str, int, bool)) or x is None:
        return x
    if callable(getattr(x, "as_dict", None)):  # e.g. a finding: {"code", "message"}
        return _plain(x.as_dict())
    return str(x)


def dumps_json(obj, indent: int | None = 2) -> str:
    """Strict JSON for scripts (``--json``): NaN and ±Inf become null, numpy types plain."""
    import json

    return json.dumps(_plain(obj), indent=indent, allow_nan=False)
