"""Writing output files whole or not at all: a temporary file in the same folder, then a rename.

One owner for the "never a half-written or clobbered file" rule of every command that writes
CSV, JSON, markdown or PNG output.  Errors become one-line :class:`vmeter.errors.VmeterError`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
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


def _atomic(path: Path, write, suffix: str = ".tmp") -> Path:
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=parent)
    except OSError as exc:
        raise VmeterError(f"{path}: cannot write ({exc.strerror})") from None
    try:
        write(fd, tmp)
        os.chmod(tmp, _mode())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise VmeterError(f"{path}: cannot write ({exc.strerror})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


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
