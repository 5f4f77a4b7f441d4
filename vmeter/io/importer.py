"""Turn a foreign measurement file into a vmeter recording (``vmeter import``).

A reader of :mod:`vmeter.io.foreign` yields channel blocks (SEP005 shape); this module maps them
to the recording's quantities, converts units, checks them, brings them onto one uniform time
grid and writes them block by block with :meth:`vmeter.io.Recorder.write_stream`, so any length
converts in bounded memory and the recording has the same topics and schemas as a simulated
run (only the topics that were mapped).

Names (``--map NAME=CHANNEL``) and their streams:

=========================== ============== ==========================================
NAME                        stream/field    units accepted (SI first)
=========================== ============== ==========================================
``ax ay az``                accel           m/s2, g (9.80665 m/s²), mm/s2
``rx ry rz``                accel           rad/s2
``s1 s2`` (both)            sensors         m, mm, um
``drive``                   drive           N*m
``flow_true``               flow_true       kg/s, kg/h, g/h
``reading``                 reading         kg/s, kg/h, g/h (Δφ = S·Φ is recorded beside it,
                                            S from the design)
=========================== ============== ==========================================

Unmapped casing axes are recorded as 0.  A value in the recording is ``raw × unit × scale``:
the unit from ``--unit``, else the unit the file records (said), else SI (said); a unit the
file records that is not one of these needs ``--unit`` or ``--scale`` (e.g. volts to metres).
A ``--unit`` that contradicts a unit of the same quantity the file records (``--unit ay=g`` on
a channel stored in m/s²) is refused, naming both, unless ``unit_override``; then the recording's
``source.unit_overrides[NAME]`` says so in one line, which every figure of ``site`` and
``analyze`` on that axis carries as a ``unit_override`` warning.  ``source.file_units`` holds
the unit the file records for each NAME ("" when none).

Time grid.  Channels timed by a rate (``fs``) are used sample for sample.  Channels timed per
sample (a CSV time column, MCAP log times) whose intervals stay within 1 % of their mean are
taken as uniform at that mean rate, sample for sample; otherwise they are resampled by linear
interpolation (:func:`numpy.interp`) onto a uniform grid at the mean rate of their first
block rounded to 3 significant digits (or ``--fs``).  Channels at different rates are all brought to the highest rate by linear
interpolation (an upsampled channel has nothing above its own Nyquist frequency, and linear
interpolation attenuates it near there).  The recording starts at 0 s at the latest first sample
of the mapped channels and ends at the earliest last sample; a channel longer or starting
earlier than the others is trimmed with a warning.  A time that does not increase, an interval
longer than 1.5 sample intervals (a gap; 3 for resampled channels) and NaN or infinite values
are refused with the time where they occur.

Output.  ``OUT`` is claimed first (:func:`vmeter.files.claim`: a second writer of it, an import
or a run, is refused; ``force`` replaces only a file no writer holds), the recording is written
to a hidden temporary file next to it and renamed at the end, so a failed, interrupted or
terminated import leaves nothing behind; an existing ``OUT`` needs ``force``.  The
recorded configuration holds ``design`` and ``source`` (file, SHA-256, format, size, mapping,
units, scales, rates, resampling, trimming).
"""

from __future__ import annotations

import hashlib
import math
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vmeter import __version__
from vmeter.errors import MAX_DURATION_S, DiskSpaceError, InputDataError, RecordingError
from vmeter.files import claim, mib
from vmeter.io.foreign import ChannelInfo, detect_format, open_source

__all__ = ["NAMES", "UNITS", "ImportResult", "import_file", "list_channels", "parse_pairs"]

G0_M_S2 = 9.80665
#: Quantity of each NAME.
NAMES: dict[str, str] = {
    "ax": "acceleration", "ay": "acceleration", "az": "acceleration",
    "rx": "angular acceleration", "ry": "angular acceleration", "rz": "angular acceleration",
    "s1": "displacement", "s2": "displacement", "drive": "moment",
    "flow_true": "mass flow", "reading": "mass flow",
}
#: Units accepted per quantity: canonical spelling -> factor to SI.
UNITS: dict[str, dict[str, float]] = {
    "acceleration": {"m/s2": 1.0, "g": G0_M_S2, "mm/s2": 1e-3},
    "angular acceleration": {"rad/s2": 1.0},
    "displacement": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
    "moment": {"N*m": 1.0},
    "mass flow": {"kg/s": 1.0, "kg/h": 1 / 3600, "g/h": 1e-3 / 3600},
}
_ACCEL = ("ax_m_s2", "ay_m_s2", "az_m_s2", "rx_rad_s2", "ry_rad_s2", "rz_rad_s2")
#: Channel names that map themselves when no --map is given (names of the recording's fields).
_AUTO = {"ax_m_s2": "ax", "ay_m_s2": "ay", "az_m_s2": "az", "rx_rad_s2": "rx",
         "ry_rad_s2": "ry", "rz_rad_s2": "rz", "s1_m": "s1", "s2_m": "s2", "m_act_nm": "drive",
         "flow_true_kg_s": "flow_true", "flow_reading_kg_s": "reading"}
UNIFORM_TOL = 0.01
GAP_UNIFORM = 1.5
GAP_RESAMPLED = 3.0
#: Samples per channel per reader block.
READ_BLOCK = 65536
#: The highest rate a recording holds: its time stamps are whole nanoseconds.
MAX_RATE_HZ = 1e9
#: The lowest: one sample interval within the int64-nanosecond clock
#: (:data:`vmeter.errors.MAX_DURATION_S`).
MIN_RATE_HZ = 1.0 / MAX_DURATION_S


def _norm_unit(u: str) -> str:
    s = u.strip().replace(" ", "").replace("²", "2").replace("^", "").replace("**", "")
    s = s.replace("µ", "u").replace("μ", "u").replace("·", "*").lower()
    return {"nm": "n*m", "n.m": "n*m", "m/s/s": "m/s2", "metre": "m", "meter": "m",
            "micron": "um", "kg/sec": "kg/s"}.get(s, s)


def unit_factor(name: str, unit: str) -> float | None:
    """SI factor of ``unit`` for NAME, or None when it is not a unit of NAME's quantity."""
    table = UNITS[NAMES[name]]
    want = _norm_unit(unit)
    for canon, f in table.items():
        if _norm_unit(canon) == want:
            return f
    return None


def parse_pairs(items, what: str, *, numbers: bool = False) -> dict:
    """``["ay=/imu:linear_acceleration.y", ...]`` -> ``{"ay": "..."}`` (checked NAMEs)."""
    out: dict = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not value.strip():
            raise InputDataError(f"--{what} {item}: expected NAME=VALUE")
        if name not in NAMES:
            raise InputDataError(f"--{what} {item}: unknown name {name!r} (one of "
                                 f"{', '.join(NAMES)})")
        if name in out:
            raise InputDataError(f"--{what}: {name} given twice")
        value = value.strip()
        if numbers:
            try:
                v = float(value)
            except ValueError:
                raise InputDataError(f"--{what} {item}: {value!r} is not a number") from None
            if not (math.isfinite(v) and v != 0):
                raise InputDataError(f"--{what} {item}: must be a finite non-zero number")
            out[name] = v
        else:
            out[name] = value
    return out


def sha256_file(path: Path, stop: threading.Event | None = None) -> str | None:
    """Hex sha256 of a file's bytes (None when ``stop`` is set before the end)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        while stop is None or not stop.is_set():
            b = f.read(1 << 22)
            if not b:
                return h.hexdigest()
            h.update(b)
    return None


def list_channels(path, fmt: str | None = None, *, time_column: str | None = None,
                  read_timeout_s: float | None = None) -> tuple[str, list[ChannelInfo]]:
    """The format and channels of a foreign file (``vmeter import --list``; ``read_timeout_s``
    as in :func:`import_file`)."""
    with open_source(path, fmt, time_column=time_column, read_timeout_s=read_timeout_s) as src:
        return src.format, src.channels()


# ---------------------------------------------------------------------------------------------
# one channel's samples on their way to the common grid

class _Chan:
    """Buffered samples of one mapped channel: uniform (``fs``) or timed per sample."""

    def __init__(self, name: str, channel: str, factor: float, fs_option: float | None):
        self.name, self.channel, self.factor = name, channel, factor
        self.fs_option = fs_option
        self.mode: str | None = None  # "uniform" or "resampled"
        self.fs: float | None = None
        self.t0 = 0.0  # time of sample 0 (uniform) -- file time, s
        self.n_in = 0  # samples received
        self.x = np.empty(0)  # uniform: samples from index self.base on
        self.base = 0
        self.t = np.empty(0)  # resampled: times of self.x
        self.t_last = -math.inf  # last received time
        self.t_first: float | None = None
        self.source_fs: float | None = None  # rate stated by the file
        self.resampled_why = ""

    # -- input -------------------------------------------------------------------------------
    def add(self, blk: dict, err) -> None:
        try:
            x = np.asarray(blk["data"], dtype=np.float64)
        except (TypeError, ValueError):
            raise err(f"channel {self.channel!r}: not numeric data") from None
        if x.ndim != 1:
            raise err(f"channel {self.channel!r}: data of shape {x.shape}, expected 1-D")
        if not x.size:
            return
        with np.errstate(over="ignore"):
            x = x * self.factor  # SI; a value that overflows here is refused as infinite
        if "time" in blk and blk["time"] is not None:
            t = np.asarray(blk["time"], dtype=np.float64)
            if t.shape != x.shape:
                raise err(f"channel {self.channel!r}: {t.size} times for {x.size} values")
            self._check_finite(x, t, err)
            self._add_timed(t, x, err)
        else:
            fs = blk.get("fs")
            if fs is None:
                fs = self.fs_option
                if fs is None:
                    raise err(f"channel {self.channel!r}: the file gives no sample rate; give "
                              "`fs_hz`")
            elif self.fs_option is not None and abs(fs - self.fs_option) > 1e-9 * fs:
                raise err(f"`fs_hz` {self.fs_option:g}: the file gives {fs:g} Hz for "
                          f"{self.channel!r}")
            fs = float(fs)
            if not (math.isfinite(fs) and fs > 0):
                raise err(f"channel {self.channel!r}: sample rate {fs} Hz")
            if self.mode is None:
                self.mode, self.fs, self.source_fs = "uniform", fs, blk.get("fs")
                self.t0 = float(blk.get("start_s", 0.0) or 0.0)
                if not math.isfinite(self.t0):
                    raise err(f"channel {self.channel!r}: start time {self.t0} s")
                self.t_first = self.t0
            elif self.mode != "uniform" or abs(fs - self.fs) > 1e-12 * fs:
                raise err(f"channel {self.channel!r}: sample rate changes within the file")
            t_at = lambda i: self.t0 + (self.n_in + i) / fs  # noqa: E731
            self._check_finite(x, None, err, t_at)
            self.x = np.concatenate((self.x, x)) if self.x.size else x
            self.n_in += x.size
            self.t_last = t_at(-1)

    def _check_finite(self, x, t, err, t_at=None):
        bad = ~np.isfinite(x)
        if bad.any():
            i = int(np.argmax(bad))
            when = t[i] if t is not None else t_at(i)
            raise err(f"channel {self.channel!r}: {x[i]} at t = {when:.6g} s (sample "
                      f"{self.n_in + i}); NaN and gaps are not imported")
        if t is not None and not np.isfinite(t).all():
            i = int(np.argmax(~np.isfinite(t)))
            raise err(f"channel {self.channel!r}: time {t[i]} at sample {self.n_in + i}")

    def _add_timed(self, t, x, err):
        prev = np.concatenate(([self.t_last], t)) if self.n_in else t
        d = np.diff(prev)
        if d.size and not (d > 0).all():
            i = int(np.argmax(~(d > 0)))
            raise err(f"channel {self.channel!r}: time goes backwards or repeats at t = "
                      f"{prev[i + 1]:.9g} s (after {prev[i]:.9g} s)")
        if self.mode is None:
            if t.size < 2:
                raise err(f"channel {self.channel!r}: one sample; cannot tell its rate")
            self.t_first = float(t[0])
            dt = (t[-1] - t[0]) / (t.size - 1)
            dev = np.abs(t - t[0] - dt * np.arange(t.size)).max()
            if dev <= UNIFORM_TOL * dt and (self.fs_option is None
                                            or abs(1 / dt - self.fs_option) <= 1e-6 / dt):
                self.mode, self.fs, self.t0 = "uniform", _snap(1.0 / dt), float(t[0])
                self.nominal_dt = 1.0 / self.fs
            else:
                self.mode = "resampled"
                self.nominal_dt = float(np.median(np.diff(t)))
                # the mean rate of the first block to 3 significant digits (a logger's nominal
                # rate under jitter: 200.4 Hz -> 200 Hz), or --fs
                self.fs = self.fs_option or _snap(float(f"{1.0 / dt:.3g}"))
                self.resampled_why = (f"its times stray from a uniform grid by up to "
                                      f"{dev / dt:.3g} intervals" if dev > UNIFORM_TOL * dt
                                      else f"`fs_hz` {self.fs_option:g}")
                self.t0 = float(t[0])
        dt = 1.0 / self.fs
        if d.size:
            limit = (GAP_UNIFORM if self.mode == "uniform" else GAP_RESAMPLED) * self.nominal_dt
            big = d > limit
            if big.any():
                i = int(np.argmax(big))
                raise err(f"channel {self.channel!r}: gap of {d[i]:.6g} s at t = "
                          f"{prev[i]:.9g} s (sample interval {self.nominal_dt:.6g} s); NaN and gaps are not "
                          "imported")
        if self.mode == "uniform":
            k = self.n_in + np.arange(t.size)
            dev = np.abs(t - self.t0 - k * dt)
            if dev.max() > 0.5 * dt:
                i = int(np.argmax(dev > 0.5 * dt))
                raise err(f"channel {self.channel!r}: its time drifts from the uniform rate "
                          f"{self.fs:g} Hz by {dev[i]:.3g} s at t = {t[i]:.9g} s; give `fs_hz` to "
                          "resample it")
            self.x = np.concatenate((self.x, x)) if self.x.size else x
        else:
            self.t = np.concatenate((self.t, t)) if self.t.size else t.copy()
            self.x = np.concatenate((self.x, x)) if self.x.size else x
        self.n_in += t.size
        self.t_last = float(t[-1])

    # -- output on the common grid -----------------------------------------------------------
    def direct(self, fs_out: float, t0_out: float) -> int | None:
        """Sample offset when this channel is the grid itself (same rate, on the grid)."""
        if self.mode != "uniform" or abs(self.fs - fs_out) > 1e-9 * fs_out:
            return None
        off = (t0_out - self.t0) * fs_out
        k = round(off)
        return int(k) if abs(off - k) < 1e-6 else None

    def values(self, grid_t: np.ndarray, k0: int, k1: int, off: int | None) -> np.ndarray:
        """Samples k0..k1 of the grid (``grid_t`` their file times), then drop what is used."""
        if off is not None:
            a, b = k0 + off - self.base, k1 + off - self.base
            out = self.x[a:b]
            self.x = self.x[b:]
            self.base += b
            return out
        if self.mode == "uniform":
            tt = self.t0 + (self.base + np.arange(self.x.size)) / self.fs
        else:
            tt = self.t
        out = np.interp(grid_t, tt, self.x)
        keep = max(int(np.searchsorted(tt, grid_t[-1], side="right")) - 1, 0)
        self.x = self.x[keep:]
        if self.mode == "uniform":
            self.base += keep
        else:
            self.t = self.t[keep:]
        return out


def _check_rate(fs_hz: float, err) -> None:
    """Refuse a rate the recording's nanosecond clock cannot hold (``err(what)`` makes the
    error)."""
    if fs_hz > MAX_RATE_HZ:
        raise err("above 1 GHz: the recording's time stamps are whole "
                  "nanoseconds")
    if fs_hz < MIN_RATE_HZ:
        raise err(f"below {MIN_RATE_HZ:.3g} Hz: one sample interval outlasts the recording's "
                  f"clock ({MAX_DURATION_S:.3g} s in int64 nanoseconds)")


def _snap(fs: float) -> float:
    """A rate whose interval is a whole number of nanoseconds when it is within 1e-6 of one."""
    dt_ns = 1e9 / fs
    r = round(dt_ns)
    return 1e9 / r if r > 0 and abs(dt_ns - r) <= 1e-6 * dt_ns else fs


# ---------------------------------------------------------------------------------------------

@dataclass
class ImportResult:
    """What an import did (``vmeter import --json``)."""

    out: Path
    source: dict
    fs_hz: float
    samples: int
    duration_s: float
    streams: list[str]
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        """Plain-data form, as ``vmeter import --json`` prints it."""
        return {"out": str(self.out), "fs_hz": self.fs_hz, "samples": self.samples,
                "duration_s": self.duration_s, "streams": self.streams, "source": self.source,
                "notes": self.notes}


def _auto_map(channels: list[ChannelInfo]) -> dict[str, str]:
    out = {}
    for c in channels:
        base = c.name.rsplit("/", 1)[-1].rsplit(":", 1)[-1]
        name = base if base in NAMES else _AUTO.get(base)
        if name is None and base.lower() in NAMES:
            name = base.lower()
        if name is not None and name not in out:
            out[name] = c.name
    return out


def import_file(src, out, *, mapping: dict[str, str] | None = None,
                units: dict[str, str] | None = None, scales: dict[str, float] | None = None,
                fs_hz: float | None = None, fmt: str | None = None,
                time_column: str | None = None, design_path=None, force: bool = False,
                block_s: float = 1.0, command: str = "", say=None,
                read_timeout_s: float | None = None,
                unit_override: bool = False) -> ImportResult:
    """Import a foreign file into a new recording ``out`` (see the module notes).

    Parameters
    ----------
    src, out : path-like
        The foreign file and the recording to create.
    mapping : dict, optional
        NAME -> channel name (``--map``); default: the channels named like a NAME (``ax``,
        ``s1``, ...) or like a recording field (``ay_m_s2``, ``s1_m``, ...).
    units, scales : dict, optional
        NAME -> unit (``--unit``) and NAME -> factor (``--scale``).
    fs_hz : float, optional
        Sample rate of channels the file gives none for; resampling rate of non-uniform ones.
    unit_override : bool
        Use ``units`` even where they contradict the unit the file records (recorded as
        ``source.unit_overrides``); without it such a unit is refused.
    fmt, time_column : str, optional
        Format (default: from the extension) and CSV time column (default: found by name) or
        MCAP message field that times the messages (``header.stamp``; default: log time).
    design_path : path-like, optional
        Design TOML recorded with the data (default: the default design).
    force : bool
        Replace an existing ``out``.
    block_s : float
        Seconds of data per recording message.
    say : callable, optional
        Called with each note (a unit taken from the file, a trimmed channel, ...) as it is made.
    read_timeout_s : float, optional
        Seconds each answer of a format library that may block (h5py, read in a child process)
        may take before the file is refused (default
        :data:`vmeter.io.foreign.hdf5.READ_TIMEOUT_S`).

    Raises
    ------
    InputDataError, RecordingError, DesignError
        Bad input; nothing is left at ``out``.
    """
    src, out = Path(src), Path(out)
    notes: list[str] = []

    def note(s: str) -> None:
        notes.append(s)
        if say is not None:
            say(s)

    if fs_hz is not None and not (math.isfinite(fs_hz) and fs_hz > 0):
        raise InputDataError(f"`fs_hz` {fs_hz}: must be a positive number of Hz")
    if fs_hz is not None:
        _check_rate(fs_hz, lambda what: InputDataError(f"`fs_hz` {fs_hz:g}: {what}"))
    if out.suffix.lower() != ".mcap":
        raise InputDataError(f"`out` {out}: must end in .mcap")
    if out.is_dir():
        raise InputDataError(f"`out` {out}: is a folder")
    if (out.exists() or out.is_symlink()) and not force:
        raise RecordingError(f"{out} exists; refusing to overwrite it (use `force=True`)")
    try:
        if out.resolve() == src.resolve():
            raise InputDataError(f"`out` {out}: is the source file")
    except OSError:
        pass
    with claim(out, say=note) as owner:  # before anything is read: one writer of OUT
        if (out.exists() or out.is_symlink()) and not force:
            raise RecordingError(f"{out} exists; refusing to overwrite it (use `force=True`)")
        res, source_cfg = _import_claimed(src, owner, notes, note, mapping, units, scales, fs_hz,
                                          fmt, time_column, design_path, block_s, command,
                                          read_timeout_s=read_timeout_s,
                                          unit_override=unit_override)
    source_cfg.update(res.pop("source"))
    return ImportResult(out=out, source=source_cfg, notes=notes, **res)


def _import_claimed(src: Path, owner, notes, note, mapping, units, scales, fs_hz, fmt,
                    time_column, design_path, block_s, command, *, read_timeout_s=None,
                    unit_override=False):
    """:func:`import_file` once its output is claimed (``owner``)."""
    from vmeter.io import Recorder
    from vmeter.model.design import load_design

    out = owner.path
    units, scales = dict(units or {}), dict(scales or {})
    for name, u in units.items():
        if unit_factor(name, u) is None:
            raise InputDataError(
                f"`units` {name}={u}: unknown unit for {NAMES[name]} (use one of "
                f"{', '.join(UNITS[NAMES[name]])}, or `scales` for anything else)")
    design = load_design(design_path)
    fmt_name = detect_format(src, fmt)
    with open_source(src, fmt_name, time_column=time_column,
                     read_timeout_s=read_timeout_s) as source:
        channels = source.channels()
        if getattr(source, "time_note", ""):
            note(source.time_note)  # an epoch or date-time clock, recognised
        mapping = dict(mapping or {})
        if not mapping:
            mapping = _auto_map(channels)
            if mapping:
                note("mapped by name: " + ", ".join(f"{k}={v}" for k, v in mapping.items()))
        if not mapping:
            shown = ", ".join(c.name for c in channels[:20]) or "(none)"
            raise InputDataError(f"{src}: nothing to import; map channels with `mapping` "
                                 f"NAME=CHANNEL (the file has: {shown})")
        for what, d in (("units", units), ("scales", scales)):
            extra = sorted(set(d) - set(mapping))
            if extra:
                raise InputDataError(f"`{what}` {extra[0]}: {extra[0]} is not mapped (`mapping`)")
        if ("s1" in mapping) != ("s2" in mapping):
            raise InputDataError("s1 and s2 go together: map both sensor signals")
        if len(set(mapping.values())) != len(mapping):
            dup = [v for v in mapping.values() if list(mapping.values()).count(v) > 1][0]
            raise InputDataError(f"`mapping`: channel {dup!r} is mapped twice")
        info = {c.name: c for c in channels}
        for name, ch in list(mapping.items()):
            canon = source.canonical(ch)
            if canon not in info:
                raise source.unknown_channel(ch)
            mapping[name] = canon
        # units: --unit, else the file's, else SI
        factors, unit_used, file_units, overrides = {}, {}, {}, {}
        for name, ch in mapping.items():
            scale = scales.get(name, 1.0)
            file_unit = info[ch].unit_str.strip()
            file_units[name] = file_unit
            si = next(iter(UNITS[NAMES[name]]))
            if name in units:
                u, f = units[name], unit_factor(name, units[name])
                stored = unit_factor(name, file_unit) if file_unit else None
                if stored is not None and not math.isclose(stored, f, rel_tol=1e-12):
                    if not unit_override:
                        raise InputDataError(
                            f"`units` {name}={u}: the file stores {ch!r} in {file_unit} "
                            f"({f / stored:.6g}× the values if taken as {u}); give "
                            "`unit_override=True` to use it anyway")
                    overrides[name] = f"unit {u} given overrides the file's {file_unit}"
                    note(f"{name}: {overrides[name]} (values ×{f / stored:.6g})")
                elif file_unit and stored is None:
                    note(f"{name}: unit {u} given for the file's {file_unit!r}")
            elif file_unit:
                f = unit_factor(name, file_unit)
                if f is None:
                    if name not in scales:
                        raise InputDataError(
                            f"{name}: the file's unit {file_unit!r} of {ch!r} is not a unit of "
                            f"{NAMES[name]} ({', '.join(UNITS[NAMES[name]])}); give `units` "
                            f"{name}=UNIT or `scales` {name}=FACTOR")
                    u, f = f"{file_unit} (by scale)", 1.0
                    note(f"{name}: file unit {file_unit!r} converted by `scales` {scale:g}")
                else:
                    u = file_unit
                    note(f"{name}: unit {file_unit!r} from the file")
            else:
                u, f = si, 1.0
                if name not in scales:
                    note(f"{name}: no unit in the file or `units`; taken as {si}")
            factors[name] = f * scale
            unit_used[name] = u
        S = None
        if "reading" in mapping:
            from vmeter.frequency.transfer import sensitivity
            from vmeter.model.cache import cached_model

            S = float(sensitivity(cached_model(design)))  # (bit for bit a fresh build)
        chans = {n: _Chan(n, ch, factors[n], fs_hz) for n, ch in mapping.items()}
        by_channel = {ch: chans[n] for n, ch in mapping.items()}
        source_cfg = {
            "file": str(src), "name": src.name, "sha256": None, "format": source.format,
            "size_bytes": src.stat().st_size, "mapping": dict(mapping), "units": unit_used,
            "file_units": file_units, "unit_overrides": overrides,
            "scales": {n: scales.get(n, 1.0) for n in mapping}, "fs_option_hz": fs_hz,
            "time_column": (source.names[source.time_index]
                            if getattr(source, "time_index", None) is not None
                            else getattr(source, "time_field", None)),
            "time_origin": getattr(source, "time_origin", None),
        }
        config = {"design": design.to_dict(), "source": source_cfg, "version": __version__,
                  "meter": {"sensitivity_rad_s_kg": S}}
        tmp = owner.temp_path()
        rec = None

        def start(grid_facts: dict):
            """The recorder, made once the grid is known (its facts go into the metadata)."""
            nonlocal rec
            source_cfg.update(grid_facts)
            rec = Recorder(tmp, config=config, design_toml=design.to_toml(), seed=None,
                           command=command, streams=(), lock=False, metadata_at_close=True)
            return rec

        # the source's digest, on a thread of its own while the file converts (hashlib
        # releases the GIL); it goes into the metadata record, written at the close
        hashing, stop_hashing = ThreadPoolExecutor(1, thread_name_prefix="vmeter-sha256"), \
            threading.Event()
        digest = hashing.submit(sha256_file, src, stop_hashing)
        try:
            try:
                res = _convert(source, chans, by_channel, start, block_s, S, note)
                source_cfg["sha256"] = digest.result()
                rec.update_config(config)
                rec.close()
            except DiskSpaceError as exc:  # the part file goes (below): nothing is written
                raise DiskSpaceError(
                    f"{out}: not enough disk space: the import stopped after {exc.data_s:.3f} s "
                    f"of the log with {mib(exc.free_bytes)} free on the disk, of which vmeter "
                    f"keeps {mib(exc.reserve_bytes)}; nothing was written", data_s=exc.data_s,
                    free_bytes=exc.free_bytes, reserve_bytes=exc.reserve_bytes) from None
            rec = None
            owner.replace(tmp)  # (refused when another program wrote OUT meanwhile)
        finally:
            stop_hashing.set()
            hashing.shutdown(wait=True)
            if rec is not None:
                try:
                    rec.close()
                except Exception:  # noqa: BLE001 - the first error is the one reported
                    pass
            if tmp.exists():
                tmp.unlink()
    return res, source_cfg


def _convert(source, chans, by_channel, start, block_s, S, note) -> dict:
    """Stream the mapped channels through their buffers onto one grid and into the recorder
    that ``start(facts about the grid)`` makes once the grid is known."""
    names = list(by_channel)
    grid = None  # (fs_out, t0_out, offsets)
    emitted = 0
    seq = 0
    block = None
    t_ns0 = 0
    rec = None

    def write(k0: int, k1: int):
        nonlocal seq
        fs_out, t0_out, offs = grid
        tt = t0_out + np.arange(k0, k1) / fs_out
        vals = {n: c.values(tt, k0, k1, offs[n]) for n, c in chans.items()}
        t0_ns = t_ns0 + round(k0 * 1e9 / fs_out)
        dt_ns = round(1e9 / fs_out)
        n = k1 - k0
        if any(a in vals for a in ("ax", "ay", "az", "rx", "ry", "rz")):
            acc = {f: vals.get(a, np.zeros(n)) for a, f in zip(
                ("ax", "ay", "az", "rx", "ry", "rz"), _ACCEL)}
            rec.write_stream("accel", seq=seq, t0_ns=t0_ns, dt_ns=dt_ns, **acc)
        if "s1" in vals:
            rec.write_stream("sensors", seq=seq, t0_ns=t0_ns, dt_ns=dt_ns,
                             s1_m=vals["s1"], s2_m=vals["s2"])
        if "drive" in vals:
            rec.write_stream("drive", seq=seq, t0_ns=t0_ns, dt_ns=dt_ns, m_act_nm=vals["drive"])
        if "flow_true" in vals:
            rec.write_stream("flow_true", seq=seq, t0_ns=t0_ns, dt_ns=dt_ns,
                             flow_true_kg_s=vals["flow_true"])
        if "reading" in vals:
            rec.write_stream("reading", seq=seq, t0_ns=t0_ns, dt_ns=dt_ns,
                             dphi_rad=vals["reading"] * S, flow_reading_kg_s=vals["reading"])
        seq += 1

    def ready() -> int:
        """Grid samples all channels cover."""
        fs_out, t0_out, _ = grid
        t_end = min(c.t_last for c in chans.values())
        return max(0, int(math.floor((t_end - t0_out) * fs_out + 1e-6)) + 1)

    for blocks in source.blocks(names, READ_BLOCK):
        for blk in blocks:
            c = by_channel.get(blk["name"])
            if c is not None:
                c.add(blk, source.error)
        if grid is None:
            if any(c.mode is None for c in chans.values()):
                continue
            fs_out = max(c.fs for c in chans.values())
            t0_out = max(c.t_first for c in chans.values())
            _check_rate(fs_out, lambda what, fs=fs_out: source.error(
                f"sample rate {fs:.6g} Hz (interval {1 / fs:.3g} s): {what}"))
            offs = {n: c.direct(fs_out, t0_out) for n, c in chans.items()}
            grid = (fs_out, t0_out, offs)
            block = max(1, round(block_s * fs_out))
            dt_ns = 1e9 / fs_out
            if abs(dt_ns - round(dt_ns)) > 1e-6 * dt_ns:
                note(f"{fs_out:.9g} Hz has no whole-nanosecond sample interval: the recording "
                     f"says {1e9 / round(dt_ns):.9g} Hz within a message (each message's start "
                     "time is exact)")
            for n, c in chans.items():
                if offs[n] is None:
                    why = c.resampled_why or f"its rate {c.fs:g} Hz differs from {fs_out:g} Hz"
                    note(f"{n}: resampled by linear interpolation onto {fs_out:g} Hz ({why})")
            late = [n for n, c in chans.items() if t0_out - c.t_first > 0.5 / fs_out]
            if late:
                note("channels start at different times: " + ", ".join(
                    f"{n} at {chans[n].t_first:.6g} s" for n in chans) +
                    f"; the recording starts at {t0_out:.6g} s of the file (trimmed: "
                    f"{', '.join(late)})")
            for n, c in chans.items():  # drop samples before the common start
                if offs[n] is not None and offs[n] > 0:
                    c.x, c.base = c.x[offs[n]:], offs[n]
            resampled = {n: offs[n] is None for n in chans}
            rec = start({
                "fs_hz": fs_out, "t0_s": t0_out, "channel_fs_hz": {n: c.fs for n, c in chans.items()},
                "resampled": resampled,
                "resampling": ("linear interpolation (numpy.interp) onto the uniform grid"
                               if any(resampled.values()) else None)})
        avail = ready()
        if avail / grid[0] > MAX_DURATION_S:
            raise source.error(f"longer than {MAX_DURATION_S:.3g} s at {grid[0]:g} Hz: the "
                               "recording's clock is int64 nanoseconds")
        while avail - emitted >= block:
            write(emitted, emitted + block)
            emitted += block
    if grid is None:
        missing = [c.channel for c in chans.values() if c.mode is None]
        raise source.error(f"no samples in {', '.join(repr(m) for m in missing)}")
    avail = ready()
    if avail > emitted:
        write(emitted, avail)
        emitted = avail
    fs_out, t0_out, offs = grid
    if emitted == 0:
        raise source.error("the mapped channels do not overlap in time")
    t_end = t0_out + (emitted - 1) / fs_out
    long = [n for n, c in chans.items() if c.t_last - t_end > 0.5 / fs_out]
    if long:
        note("channels end at different times: " + ", ".join(
            f"{n} at {chans[n].t_last:.6g} s" for n in chans) +
            f"; trimmed to the shortest ({', '.join(long)} cut at {t_end:.6g} s)")
    streams = [s for s, names_ in (("accel", ("ax", "ay", "az", "rx", "ry", "rz")),
                                   ("sensors", ("s1",)), ("drive", ("drive",)),
                                   ("flow_true", ("flow_true",)), ("reading", ("reading",)))
               if any(n in chans for n in names_)]
    return {"fs_hz": fs_out, "samples": emitted, "duration_s": emitted / fs_out,
            "streams": streams, "source": {"samples_in": {n: c.n_in for n, c in chans.items()},
                                           "trimmed": long}}


