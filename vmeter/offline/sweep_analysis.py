"""Sweeps in recordings: the law (from the configuration, or measured from the acceleration)
and the collection of what the one Fig 8 estimate (:func:`dsp.transmissibility.sweep_estimate`)
needs, block by block.

The estimate itself is the lock-in of :mod:`dsp.transmissibility` (Hann-weighted least squares
of the Δφ error against the casing acceleration shifted to baseband with the drive phase and
delayed by the low-pass group delay), with H1 from baseband cross-spectra and the paper's RMS
ratio (RMS Δφ error / RMS acceleration in windows, §3.2) beside it.  :class:`SweepCollector`
is fed the casing acceleration (full rate) and the output-rate series in blocks and keeps only
output-rate arrays (100 Hz) and one Hilbert filter length of acceleration.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from dsp.transmissibility import AnalyticSampler, WindowMoments, sweep_estimate
from vmeter.frequency.transfer import lowpass_delay_s  # noqa: F401  (re-exported)
from vmeter.instrument.block import AXES

__all__ = ["SweepLaw", "MeasuredSweep", "sweep_from_config", "WindowPeaks", "detect_sweep",
           "SweepCollector", "lowpass_delay_s"]

_TRANSLATIONS = AXES[:3]
#: Lowest frequency the acceleration's analytic signal is exact for, when the law is not known
#: before the data (a measured sweep).
F_MIN_DEFAULT_HZ = 4.0


@dataclass(frozen=True)
class SweepLaw:
    """An exponential sweep (Eq 15) on one casing axis, starting ``start_s`` into the run."""

    f1_hz: float
    f2_hz: float
    duration_s: float
    amplitude_m_s2: float = float("nan")
    start_s: float = 0.0
    axis: str = "ay"

    def frequency_hz(self, t_s) -> np.ndarray:
        """f(t) = f1·(f2/f1)^((t − start)/T) inside the sweep, NaN outside."""
        t = np.asarray(t_s, dtype=float) - self.start_s
        f = self.f1_hz * (self.f2_hz / self.f1_hz) ** (t / self.duration_s)
        return np.where((t >= 0) & (t <= self.duration_s), f, np.nan)

    def time_s(self, f_hz) -> np.ndarray:
        """The time the sweep passes ``f_hz`` (inverse of Eq 15)."""
        f = np.asarray(f_hz, dtype=float)
        return self.start_s + self.duration_s * np.log(f / self.f1_hz) / math.log(
            self.f2_hz / self.f1_hz)

    @property
    def f_lo_hz(self) -> float:
        """Lower end of the swept band, Hz."""
        return min(self.f1_hz, self.f2_hz)

    @property
    def f_hi_hz(self) -> float:
        """Upper end of the swept band, Hz."""
        return max(self.f1_hz, self.f2_hz)

    def as_dict(self) -> dict:
        """Plain-data form."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class MeasuredSweep:
    """A sweep law measured window by window (:func:`detect_sweep`): piecewise linear."""

    t_s: np.ndarray
    f_hz: np.ndarray
    axis: str = "ay"

    def frequency_hz(self, t_s) -> np.ndarray:
        """Sweep frequency at ``t_s`` (linear between the measured points), NaN outside them."""
        return np.interp(t_s, self.t_s, self.f_hz, left=np.nan, right=np.nan)

    def time_s(self, f_hz) -> np.ndarray:
        """The time the sweep passes ``f_hz`` (inverse of :meth:`frequency_hz`), s."""
        order = np.argsort(self.f_hz)
        return np.interp(f_hz, self.f_hz[order], self.t_s[order])

    @property
    def start_s(self) -> float:
        """Time of the first measured point, s."""
        return float(self.t_s[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last measured point, s."""
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def f_lo_hz(self) -> float:
        """Lowest measured frequency, Hz."""
        return float(np.min(self.f_hz))

    @property
    def f_hi_hz(self) -> float:
        """Highest measured frequency, Hz."""
        return float(np.max(self.f_hz))

    def as_dict(self) -> dict:
        """Plain-data form, marked ``measured``."""
        return {"measured": True, "t_s": self.t_s.tolist(), "f_hz": self.f_hz.tolist(),
                "axis": self.axis}


def _first(d: dict, *keys, default=None):
    for k in keys:
        if k in d and d[k] is not None:
            return d[k]
    return default


def sweep_from_config(config: dict) -> SweepLaw | None:
    """The sweep a recording's configuration describes, or None.

    Looked for in ``config["run"]["excitation"]``, ``config["run"]["sweep"]``,
    ``config["excitation"]`` and ``config["sweep"]``: a dict with ``kind``/``type`` ``"sweep"``
    (or under a ``sweep`` key) and ``f1_hz``, ``f2_hz``, ``duration_s`` (or ``T_s``), optional
    ``amplitude_m_s2`` (or ``amplitude``), ``start_s`` (or ``t_start_s``/``delay_s``/
    ``settle_s``) and ``axis``.
    """
    if not isinstance(config, dict):
        return None
    run = config.get("run") if isinstance(config.get("run"), dict) else {}
    candidates = []
    for where in (run, config):
        for key in ("excitation", "sweep", "casing"):
            v = where.get(key)
            if isinstance(v, dict):
                candidates.append((key, v))
    for key, c in candidates:
        kind = str(_first(c, "kind", "type", "excitation", default="sweep" if key == "sweep"
                          else "")).lower()
        if "sweep" not in kind:
            continue
        try:
            f1 = float(_first(c, "f1_hz", "f_start_hz", "f1"))
            f2 = float(_first(c, "f2_hz", "f_stop_hz", "f2"))
            T = float(_first(c, "duration_s", "T_s", "sweep_duration_s", "T"))
            amp = float(_first(c, "amplitude_m_s2", "amplitude", default=float("nan")))
            start = float(_first(c, "start_s", "t_start_s", "delay_s", "settle_s", default=0.0))
        except (TypeError, ValueError):
            continue
        if not (f1 > 0 and f2 > 0 and f1 != f2 and T > 0 and math.isfinite(f1 + f2 + T)
                and math.isfinite(start)):
            continue
        axis = _first(c, "axis", default=run.get("axis", "ay"))
        return SweepLaw(f1, f2, T, amp, start, axis if axis in AXES else "ay")
    return None


class WindowPeaks:
    """Per non-overlapping window of ``window_s`` on several channels, fed block by block:
    centre time, peak frequency (parabolic interpolation on the log power of a Hann FFT padded
    to the next power of two), fraction of the power within ±2 bins of the peak, and RMS."""

    def __init__(self, fs_hz: float, window_s: float = 1.0, n_channels: int = 1):
        self.fs_hz = float(fs_hz)
        self.n_win = max(1, int(round(window_s * fs_hz)))
        self.nfft = int(2 ** math.ceil(math.log2(self.n_win)))
        #: ±2 bins of the window's own length, in bins of the padded FFT
        self._half_band = max(2, int(round(2 * self.nfft / self.n_win)))
        self._hann = np.hanning(self.n_win)
        self._rest = np.zeros((n_channels, 0))
        self._m = 0
        self._parts: list[tuple] = []

    def update(self, x) -> None:
        """``x``: (n_channels, n)."""
        x = np.concatenate([self._rest, np.atleast_2d(np.asarray(x, dtype=float))], axis=1)
        m = x.shape[1] // self.n_win
        if m:
            self._parts.append(self._peaks(x[:, :m * self.n_win], m))
        self._rest = x[:, m * self.n_win:]

    def _peaks(self, x, m):
        seg = x.reshape(x.shape[0], m, self.n_win)
        seg = seg - seg.mean(axis=-1, keepdims=True)
        spec = np.abs(np.fft.rfft(seg * self._hann, self.nfft, axis=-1)) ** 2
        k = np.argmax(spec[..., 1:-1], axis=-1) + 1
        a = np.take_along_axis(spec, (k - 1)[..., None], -1)[..., 0]
        b = np.take_along_axis(spec, k[..., None], -1)[..., 0]
        c = np.take_along_axis(spec, (k + 1)[..., None], -1)[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            la, lb, lc = np.log(a + 1e-300), np.log(b + 1e-300), np.log(c + 1e-300)
            delta = np.clip(0.5 * (la - lc) / (la - 2 * lb + lc), -0.5, 0.5)
        f_peak = (k + np.nan_to_num(delta)) * self.fs_hz / self.nfft
        h = self._half_band
        band = sum(np.take_along_axis(spec, np.clip(k + j, 0, spec.shape[-1] - 1)[..., None],
                                      -1)[..., 0] for j in range(-h, h + 1))
        frac = band / np.maximum(spec.sum(axis=-1), 1e-300)
        rms = np.sqrt(np.mean(seg**2, axis=-1))
        t_c = (self._m + np.arange(m) + 0.5) * self.n_win / self.fs_hz
        self._m += m
        return t_c, f_peak, frac, rms

    def result(self, channel: int = 0):
        """(t_c, f_peak, frac, rms) of one channel over all complete windows."""
        if not self._parts:
            return (np.empty(0),) * 4
        t = np.concatenate([p[0] for p in self._parts])
        return (t,) + tuple(np.concatenate([p[i][channel] for p in self._parts])
                            for i in (1, 2, 3))

    def detect(self, channel: int = 0):
        """:func:`detect_sweep` on the windows of one channel."""
        t_c, f_pk, frac, rms = self.result(channel)
        if t_c.size < 5 or not np.any(rms > 0):
            return None
        active = (rms > 0.05 * rms.max()) & (frac > 0.8)
        if active.sum() < 5 or active.sum() < 0.3 * np.count_nonzero(rms > 0.05 * rms.max()):
            return None
        f = f_pk[active]
        steps = np.diff(f)
        res = self.fs_hz / self.nfft
        monotonic = max(np.mean(steps > -res), np.mean(steps < res)) > 0.9
        if not monotonic or (f.max() - f.min()) < 2.0:
            return None
        return t_c[active], f


def detect_sweep(x, fs_hz: float, window_s: float = 1.0):
    """Detect a sine sweep in a 1-D signal (a chirp: narrow-band, frequency monotonic).

    Returns
    -------
    (t_s, f_hz) of the windows that carry the sweep (centre time, measured frequency), or
    None when the signal is not a sweep (broadband, still, or a fixed tone).
    """
    w = WindowPeaks(fs_hz, window_s)
    w.update(np.asarray(x, dtype=float)[None, :])
    return w.detect()


class SweepCollector:
    """What the sweep estimate needs, gathered block by block from a run or a recording.

    Parameters
    ----------
    fs_hz : float
        Rate of the casing acceleration.
    first_out_index : int
        Full-rate sample index (counted from the acceleration's first sample) of the first
        output instant minus the low-pass delay.
    step : int
        Full-rate samples per output sample.
    window_s : float
        Window of the RMS-ratio estimate and of the chirp detection.
    f_min_hz : float
        Lowest frequency the sweep may reach (the Hilbert filter's band edge).
    axes : sequence of str
        The axes to collect (the sweep axis is chosen at the end, when not known).
    t_start_y_s : float
        Start of the output on the acceleration's time axis, minus the delay (RMS windows).
    """

    def __init__(self, fs_hz: float, first_out_index: int, step: int, *, window_s: float = 1.0,
                 f_min_hz: float = F_MIN_DEFAULT_HZ, axes=_TRANSLATIONS,
                 t_start_y_s: float = 0.0):
        self.fs_hz = float(fs_hz)
        self.axes = tuple(axes)
        f_min = min(max(f_min_hz, 0.5), 0.24 * self.fs_hz)
        self._cols = [AXES.index(a) for a in self.axes]
        self._samplers = [AnalyticSampler(fs_hz, f_min, first_out_index, step)
                          for _ in self.axes]
        self._u = [[] for _ in self.axes]
        self._moments = [WindowMoments(fs_hz, window_s, max(0.0, t_start_y_s))
                         for _ in self.axes]
        self.peaks = WindowPeaks(fs_hz, window_s, len(self.axes))
        self._sq = np.zeros(len(self.axes))
        self.window_s = float(window_s)

    def add_accel(self, a0: np.ndarray) -> None:
        """The next block of casing acceleration, shape (n, 6)."""
        x = np.asarray(a0, dtype=float)[:, self._cols].T
        for i in range(len(self.axes)):
            self._u[i].append(self._samplers[i].update(x[i]))
            self._moments[i].update(x[i])
        self.peaks.update(x)
        self._sq += np.sum(x * x, axis=1)

    def dominant_axis(self) -> str | None:
        """The collected axis with the most energy (the sweep axis), or None if all were still."""
        if not np.any(self._sq > 0):
            return None
        return self.axes[int(np.argmax(self._sq))]

    def law(self, config_law) -> tuple[object | None, str]:
        """The sweep law: ``config_law`` if given, else one measured on the dominant axis."""
        if config_law is not None:
            return config_law, "config"
        axis = self.dominant_axis()
        if axis is None:
            return None, ""
        found = self.peaks.detect(self.axes.index(axis))
        if found is None:
            return None, ""
        return MeasuredSweep(found[0], found[1], axis), "measured"

    def estimate(self, law, source: str, *, t_out_s, y, theta, n_out: int, fs_out_hz: float,
                 f_centre_hz: float, delay_s: float, t0_s: float = 0.0, z=None,
                 model_of_f=None, settle_s: float = 0.0, noise_psd=None):
        """The Fig 8 estimate along ``law`` (times of ``law`` are ``t0_s`` + the
        acceleration's time axis; ``t_out_s`` is on the acceleration's time axis)."""
        if law.axis not in self.axes:
            return None
        i = self.axes.index(law.axis)
        u = np.concatenate(self._u[i] + [self._samplers[i].finish(n_out)])[:n_out]

        def f_of_t(t):
            return law.frequency_hz(np.asarray(t) + t0_s)

        def t_of_f(f):
            return np.asarray(law.time_s(f)) - t0_s

        rms = self._moments[i].ratio(y, fs_out_hz, float(t_out_s[0]) - delay_s, f_of_t)
        keep = (np.isfinite(rms.freq_hz) & (rms.t_s >= settle_s) & (rms.rms_in > 0))
        rms = type(rms)(*(getattr(rms, k)[keep] for k in ("freq_hz", "magnitude", "t_s",
                                                           "rms_in", "rms_out")))
        start = float(law.start_s) - t0_s
        meta = {"axis": law.axis, "frequency_source": source, "window_s": self.window_s,
                "law": law.as_dict()}
        return sweep_estimate(
            t_out_s, y, theta, u, fs_out_hz=fs_out_hz, f_of_t=f_of_t, t_of_f=t_of_f,
            f1_hz=law.f_lo_hz, f2_hz=law.f_hi_hz, t_start_s=start,
            duration_s=float(law.duration_s), f_centre_hz=f_centre_hz, delay_s=delay_s, z=z,
            model_of_f=model_of_f, noise_psd=noise_psd, rms=rms, settle_s=settle_s, meta=meta)
