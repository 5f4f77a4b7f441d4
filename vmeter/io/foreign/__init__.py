"""Readers of foreign measurement files: CSV/TSV, WAV, NI TDMS, UFF 58/58b, HDF5 and other tools'
MCAP files.

Every reader is a small class with the same shape (:class:`Source`):

* ``channels()`` lists what the file holds (:class:`ChannelInfo`: name, samples, rate, unit),
  reading headers only where the format allows;
* ``blocks(names, block_samples)`` yields lists of channel blocks in the SDyPy SEP005 shape, one
  dict per channel with ``name``, ``data`` (float64), ``unit_str`` and either ``fs`` (uniform
  samples, with ``start_s``: the time of the block's first sample) or ``time`` (seconds, one per
  sample).  Blocks of one channel follow each other; a yield may hold any subset of the
  channels asked for.  Readers stream: a block never needs more of the file than itself (UFF 58
  is the exception: one record is one whole channel).

Every byte read is untrusted: a reader raises :class:`vmeter.errors.InputDataError` with one
line naming the file and what is wrong, never another exception.  The format libraries are an
optional extra (``pip install 'vmeter[formats]'``); a missing one is one line saying so.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from vmeter.errors import InputDataError

__all__ = ["FORMATS", "ChannelInfo", "ForeignFileWarning", "Source", "detect_format",
           "open_source", "require"]

#: Format name -> (module, file extensions).
FORMATS: dict[str, tuple[str, tuple[str, ...]]] = {
    "csv": ("text", (".csv", ".tsv", ".txt", ".dat")),
    "wav": ("wav", (".wav", ".wave")),
    "tdms": ("tdms", (".tdms",)),
    "uff": ("uff", (".uff", ".unv")),
    "hdf5": ("hdf5", (".h5", ".hdf5", ".hdf", ".he5")),
    "mcap": ("mcapfile", (".mcap",)),
}

#: The pip package of each optional library (all in the ``formats`` extra).
_PACKAGES = {"nptdms": "npTDMS", "pyuff": "pyuff", "soundfile": "soundfile", "h5py": "h5py",
             "mcap_ros2": "mcap-ros2-support"}


def require(module: str, what: str):
    """Import an optional format library, or raise one line naming the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputDataError(
            f"reading {what} needs {_PACKAGES.get(module, module)}: install the formats extra "
            "(pip install 'vmeter[formats]')") from None
    except OSError as exc:  # e.g. soundfile without its libsndfile
        raise InputDataError(f"reading {what}: {module} cannot load ({exc}); reinstall "
                             "'vmeter[formats]'") from None


class ForeignFileWarning(UserWarning):
    """Something a format library said about a file it could still read (one line; the
    command line shows it as ``vmeter import: warning: ...``)."""


@dataclass(frozen=True)
class ChannelInfo:
    """One channel of a foreign file, as ``vmeter import --list`` shows it."""

    name: str
    samples: int | None
    fs_hz: float | None  # None: non-uniform (timed per sample) or not given by the file
    unit_str: str = ""
    note: str = ""

    def as_dict(self) -> dict:
        """Plain-data form, as ``vmeter import --list --json`` prints it."""
        return {"name": self.name, "samples": self.samples, "fs_hz": self.fs_hz,
                "unit": self.unit_str, "note": self.note}


class Source:
    """Base class of the readers: a context manager over one open file."""

    format = ""

    def __init__(self, path: Path, *, time_column: str | None = None):
        self.path = Path(path)
        self.time_column = time_column

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Release the file."""

    def channels(self) -> list[ChannelInfo]:
        """What the file holds, one :class:`ChannelInfo` per channel."""
        raise NotImplementedError

    def blocks(self, names: list[str], block_samples: int) -> Iterator[list[dict]]:
        """Stream the channels ``names`` in blocks of about ``block_samples`` samples.

        Yields
        ------
        list of dict
            Channel blocks in the SEP005 shape described in the module docstring.
        """
        raise NotImplementedError

    def canonical(self, name: str) -> str:
        """The listed name of a channel as a user may write it (e.g. without a leading /)."""
        return name

    # -- helpers -----------------------------------------------------------------------------
    def error(self, what: str) -> InputDataError:
        """An :class:`~vmeter.errors.InputDataError` whose line names this file and ``what``."""
        return InputDataError(f"{self.path}: {what}")

    def unknown_channel(self, name: str) -> InputDataError:
        """The error for an unknown channel ``name``, listing the channels the file has."""
        names = [c.name for c in self.channels()]
        shown = ", ".join(names[:40]) + (f", ... ({len(names)} in all)" if len(names) > 40
                                         else "")
        return self.error(f"no channel {name!r}; the file has: {shown or '(none)'}")


def detect_format(path: Path, fmt: str | None = None) -> str:
    """The format of a file: ``fmt`` if given, else from its extension."""
    if fmt:
        f = fmt.lower()
        if f in ("tsv", "txt"):
            f = "csv"
        if f in ("h5", "hdf"):
            f = "hdf5"
        if f in ("unv", "uff58", "58"):
            f = "uff"
        if f not in FORMATS:
            raise InputDataError(f"`fmt` {fmt}: unknown format (one of {', '.join(FORMATS)})")
        return f
    suffix = Path(path).suffix.lower()
    for name, (_, exts) in FORMATS.items():
        if suffix in exts:
            return name
    raise InputDataError(f"{path}: cannot tell the format from the extension {suffix!r}; give "
                         f"`fmt` ({', '.join(FORMATS)})")


def open_source(path, fmt: str | None = None, *, time_column: str | None = None,
                read_timeout_s: float | None = None) -> Source:
    """Open a foreign file with the reader of its format (checked: exists, regular, not empty).

    ``read_timeout_s``: seconds each answer of a reader whose library may block may take (HDF5:
    :data:`vmeter.io.foreign.hdf5.READ_TIMEOUT_S` when not given).
    """
    p = Path(path)
    if not p.exists():
        raise InputDataError(f"{p}: no such file")
    if not p.is_file():
        raise InputDataError(f"{p}: not a regular file")
    if p.stat().st_size == 0:
        raise InputDataError(f"{p}: empty file")
    name = detect_format(p, fmt)
    if time_column is not None and name not in ("csv", "mcap"):
        raise InputDataError(f"`time_column` {time_column}: only CSV/TSV files (a time column) and "
                             "MCAP files (a message field) are timed by one")
    module = importlib.import_module(f"{__name__}.{FORMATS[name][0]}")
    if read_timeout_s is not None and not (read_timeout_s > 0 and math.isfinite(read_timeout_s)):
        raise InputDataError(f"`read_timeout_s` {read_timeout_s}: must be a positive number of "
                             "seconds")
    if read_timeout_s is not None and name == "hdf5":
        return module.open(p, time_column=time_column, read_timeout_s=read_timeout_s)
    return module.open(p, time_column=time_column)
