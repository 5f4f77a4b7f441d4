"""NI TDMS files (LabVIEW), read with npTDMS in streaming mode (``TdmsFile.open``).

Channels are named ``group/channel``.  The sample interval is the channel property
``wf_increment`` (seconds), the start ``wf_start_offset``, the unit ``unit_string``.  A channel
without ``wf_increment`` needs ``--fs``.  Data are read in blocks by slicing the channel (npTDMS
reads only the segments a slice needs).  A file whose last segment holds less data than its
header says (a killed logger) is refused as truncated: npTDMS only logs a warning for it.
"""

from __future__ import annotations

import contextlib
import logging

import numpy as np

from vmeter.io.foreign import ChannelInfo, Source, require


def open(path, *, time_column=None):  # noqa: A001
    """Open an NI TDMS file (``time_column`` is not used: rates come from properties)."""
    return TdmsSource(path)


@contextlib.contextmanager
def _captured_warnings():
    """npTDMS's log warnings during the block, kept (not printed)."""
    from nptdms.log import log_manager

    got: list[str] = []

    def keep(record: logging.LogRecord) -> bool:
        got.append(record.getMessage())
        return False

    log_manager.console_handler.addFilter(keep)
    try:
        yield got
    finally:
        log_manager.console_handler.removeFilter(keep)


class TdmsSource(Source):
    """NI TDMS file (npTDMS): channels ``group/channel``, rate from ``wf_increment``."""

    format = "tdms"

    def __init__(self, path, **_):
        super().__init__(path)
        nptdms = require("nptdms", "TDMS files")
        self._raw = self.path.open("rb")  # ours, so it is closed whatever npTDMS raises
        self._f = None
        with _captured_warnings() as warned:
            try:
                self._f = nptdms.TdmsFile.open(self._raw)
            except Exception as exc:  # noqa: BLE001 - garbage raises many kinds
                self.close()
                raise self.error(f"not a readable TDMS file ({_first_line(exc)})") from None
        self._check(warned)
        self._ch = {}
        try:
            for g in self._f.groups():
                for c in g.channels():
                    self._ch[f"{g.name}/{c.name}"] = c
        except Exception as exc:  # noqa: BLE001
            self.close()
            raise self.error(f"damaged TDMS metadata ({_first_line(exc)})") from None
        if not self._ch:
            self.close()
            raise self.error("no channels (not a TDMS file, or truncated before any data)")

    def _check(self, warned):
        bad = [w for w in warned if "less data than expected" in w or "not a multiple" in w]
        if bad:
            self.close()
            raise self.error(f"truncated TDMS file ({bad[0]})")

    def close(self):
        """Close the TDMS file and the raw file under it."""
        f = getattr(self, "_f", None)
        if f is not None:
            f.close()
            self._f = None
        raw = getattr(self, "_raw", None)
        if raw is not None:
            raw.close()
            self._raw = None

    def _props(self, c):
        p = c.properties
        inc = p.get("wf_increment")
        try:
            fs = 1.0 / float(inc) if inc is not None and float(inc) > 0 else None
        except (TypeError, ValueError):
            fs = None
        try:
            start = float(p.get("wf_start_offset", 0.0) or 0.0)
        except (TypeError, ValueError):
            start = 0.0
        unit = p.get("unit_string", "")
        return fs, start, unit if isinstance(unit, str) else ""

    def channels(self):
        """Every channel, with rate, unit and a note for a non-numeric one."""
        out = []
        for name, c in self._ch.items():
            fs, _, unit = self._props(c)
            numeric = np.issubdtype(np.dtype(c.dtype), np.number) if c.dtype is not None else False
            out.append(ChannelInfo(name, len(c), fs, unit,
                                   "" if numeric else f"not numeric ({c.dtype})"))
        return out

    def blocks(self, names, block_samples):
        """Stream the channels ``names`` in blocks (see :meth:`Source.blocks`)."""
        chans = []
        for n in names:
            c = self._ch.get(n)
            if c is None:
                raise self.unknown_channel(n)
            if c.dtype is None or not np.issubdtype(np.dtype(c.dtype), np.number):
                raise self.error(f"channel {n!r} is not numeric ({c.dtype})")
            chans.append((n, c, *self._props(c), len(c)))
        longest = max(length for *_, length in chans)
        for a in range(0, longest, block_samples):
            out = []
            for n, c, fs, start, unit, length in chans:
                if a >= length:
                    continue
                with _captured_warnings() as warned:
                    try:
                        x = np.asarray(c[a:min(a + block_samples, length)], dtype=np.float64)
                    except Exception as exc:  # noqa: BLE001
                        raise self.error(f"channel {n!r}: cannot read samples {a}... "
                                         f"({_first_line(exc)})") from None
                self._check(warned)
                d = {"name": n, "data": x, "unit_str": unit, "fs": fs}
                if fs is not None:
                    d["start_s"] = start + a / fs
                out.append(d)
            yield out


def _first_line(exc) -> str:
    s = str(exc).strip().splitlines()
    return s[0] if s else type(exc).__name__
