"""Offline work on recordings: analyse what a recorded run did, and replay its casing motion
through another virtual meter.

:func:`analyze` reads a recording (never simulates): its channels and rates; the casing
acceleration PSD (Welch) and its VC class; the reading error, its RMS and cumulative RMS; the
transmissibility when the recording is a sweep (Fig 8); and the Eq 16 estimate σ_Δφ from the
*recorded* PSD with the model rebuilt from the *recorded* design, beside the measured error
(Table 1).  :func:`replay` feeds the recorded casing acceleration into a new
:class:`~vmeter.instrument.meter.VirtualMeter` (the recorded design or another one), resampled
when the rates differ, with the recorded true flow, and compares its reading with the original.

Sweep transmissibility, two estimates per window along the sweep:

* ``rms``: the paper's (§3.2): RMS of the Δφ error / RMS of the casing acceleration.  After the
  demodulation a disturbance at f appears at |f − f₃|, so near f₃ the window holds less than one
  period of it and the estimate is biased (low or high, depending on the phase); it needs windows
  ≫ 1/|f − f₃|.
* ``phasor``: a lock-in on the complex phase z = 2·Y_cor/Y_act − i·S·Φ_true (Δφ = Im z, Eq 11):
  z follows u = analytic(a)·e^{−iθ} (the acceleration shifted to baseband with the recorded
  drive phase θ, delayed by the low-pass), z ≈ T_Δφ,a0(f)·u (Eq 13-14), and
  |Σ z·ū| / Σ |u|² per window is |T|.  Both quadratures are kept, so it holds whatever the beat
  frequency, also at f = f₃, and noise away from the sweep frequency averages out (the 42 Hz
  peak stands out although the low-pass takes ~75 dB off it).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import warnings
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np
import scipy.signal as ss

from dsp.spectra import cumulative_rms, rms_from_psd, welch_psd
from dsp.transmissibility import sweep_transmissibility
from vmeter import __version__, analysis
from vmeter.errors import InputDataError, RecordingError, VmeterError
from vmeter.instrument.block import AXES

__all__ = ["SweepLaw", "RunData", "SweepAnalysis", "ReplayResult", "sweep_from_config",
           "detect_sweep", "run_data", "recorded_design", "meter_model", "analyze_sweep",
           "analyze", "write_figures", "sweep_figure", "to_json", "resample_accel", "replay", "table_rows"]

#: Translation axes (m/s²); rotations (rad/s²) are never the "dominant" axis for a VC class.
_TRANSLATIONS = AXES[:3]


# ---------------------------------------------------------------------------------------------
# sweeps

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

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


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
        except (TypeError, ValueError):
            continue
        if not (f1 > 0 and f2 > 0 and f1 != f2 and T > 0):
            continue
        amp = _first(c, "amplitude_m_s2", "amplitude", default=float("nan"))
        start = _first(c, "start_s", "t_start_s", "delay_s", "settle_s", default=0.0)
        axis = _first(c, "axis", default=run.get("axis", "ay"))
        return SweepLaw(f1, f2, T, float(amp), float(start),
                        axis if axis in AXES else "ay")
    return None


def _window_peaks(x: np.ndarray, fs_hz: float, window_s: float):
    """Per non-overlapping window: centre time, peak frequency (parabolic interpolation),
    fraction of the power within ±2 bins of the peak, and RMS."""
    n_win = max(1, int(round(window_s * fs_hz)))
    m = x.size // n_win
    if m < 1:
        return (np.empty(0),) * 4
    seg = x[:m * n_win].reshape(m, n_win)
    seg = seg - seg.mean(axis=1, keepdims=True)
    nfft = 4 * int(2 ** math.ceil(math.log2(n_win)))
    spec = np.abs(np.fft.rfft(seg * np.hanning(n_win), nfft, axis=1)) ** 2
    k = np.argmax(spec[:, 1:-1], axis=1) + 1
    rows = np.arange(m)
    a, b, c = spec[rows, k - 1], spec[rows, k], spec[rows, k + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        la, lb, lc = np.log(a + 1e-300), np.log(b + 1e-300), np.log(c + 1e-300)
        delta = np.clip(0.5 * (la - lc) / (la - 2 * lb + lc), -0.5, 0.5)
    f_peak = (k + np.nan_to_num(delta)) * fs_hz / nfft
    band = np.stack([spec[rows, np.clip(k + j, 0, spec.shape[1] - 1)]
                     for j in range(-8, 9)]).sum(axis=0)  # ±2 bins of the unpadded FFT
    frac = band / np.maximum(spec.sum(axis=1), 1e-300)
    t_c = (rows + 0.5) * n_win / fs_hz
    return t_c, f_peak, frac, np.sqrt(np.mean(seg**2, axis=1))


def detect_sweep(x, fs_hz: float, window_s: float = 1.0):
    """Detect a sine sweep in a 1-D signal (a chirp: narrow-band, frequency monotonic).

    Returns
    -------
    (t_s, f_hz) of the windows that carry the sweep (centre time, measured frequency), or
    None when the signal is not a sweep (broadband, still, or a fixed tone).
    """
    x = np.asarray(x, dtype=float)
    t_c, f_pk, frac, rms = _window_peaks(x, fs_hz, window_s)
    if t_c.size < 5 or not np.any(rms > 0):
        return None
    active = (rms > 0.05 * rms.max()) & (frac > 0.8)
    if active.sum() < 5 or active.sum() < 0.3 * np.count_nonzero(rms > 0.05 * rms.max()):
        return None
    f = f_pk[active]
    steps = np.diff(f)
    res = fs_hz / (4 * int(2 ** math.ceil(math.log2(max(1, int(round(window_s * fs_hz)))))))
    monotonic = max(np.mean(steps > -res), np.mean(steps < res)) > 0.9
    if not monotonic or (f.max() - f.min()) < 2.0:
        return None
    return t_c[active], f


# ---------------------------------------------------------------------------------------------
# what a run left behind

@dataclass
class RunData:
    """The series offline analysis needs from a run (recorded or replayed).

    Full-rate casing acceleration ``a0`` (n, 6) at ``fs_hz`` starting at ``t0_s``; output-rate
    series at ``t_out_s``; ``flow_true_kg_s`` is the true flow at the output instants.  Any
    output-rate field may be None when the recording lacks its topic.
    """

    design: object
    config: dict
    fs_hz: float | None = None
    a0: np.ndarray | None = None
    t0_s: float = 0.0
    t_out_s: np.ndarray | None = None
    dphi_rad: np.ndarray | None = None
    reading_kg_s: np.ndarray | None = None
    flow_true_kg_s: np.ndarray | None = None
    y_act: np.ndarray | None = None
    y_cor: np.ndarray | None = None
    drive_freq_hz: np.ndarray | None = None
    notes: list = field(default_factory=list)

    @property
    def output_rate_hz(self) -> float | None:
        if self.t_out_s is None or self.t_out_s.size < 2:
            return None
        return float(1.0 / np.median(np.diff(self.t_out_s)))


def recorded_design(rec):
    """The design a recording was made with: its ``design.toml`` attachment, else the design in
    its configuration.  Raises RecordingError when it has neither."""
    from vmeter.errors import DesignError  # noqa: PLC0415
    from vmeter.model.design import dumps_toml, loads_design  # noqa: PLC0415

    try:
        if rec.design_toml:
            return loads_design(rec.design_toml, source=f"{rec.path} (design.toml attachment)")
        if isinstance(rec.config.get("design"), dict):
            return loads_design(dumps_toml(rec.config["design"]),
                                source=f"{rec.path} (config design)")
    except DesignError as exc:
        raise RecordingError(str(exc)) from None
    raise RecordingError(f"{rec.path}: holds no design (no design.toml attachment, no design "
                         "in its configuration); give one with --design")


def meter_model(design):
    """The reduced model a virtual meter of ``design`` runs (modes above 0.45·fs dropped)."""
    from threadpoolctl import threadpool_limits  # noqa: PLC0415

    from vmeter.instrument.plant import check_nyquist  # noqa: PLC0415
    from vmeter.model.modal import build_model  # noqa: PLC0415

    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_nyquist(build_model(design), design.electronics.fs_hz)


def run_data(rec, design=None) -> RunData:
    """Collect a :class:`RunData` from an open recording (topics it lacks stay None)."""
    design = recorded_design(rec) if design is None else design
    data = RunData(design=design, config=rec.config)
    present = {t["stream"] for t in rec.topics().values()}
    if "accel" in present:
        try:
            t, a0, fs = rec.acceleration()
            data.a0, data.fs_hz, data.t0_s = a0, fs, float(t[0]) * 1e-9
        except RecordingError as exc:
            data.notes.append(str(exc))
    else:
        data.notes.append("no casing acceleration (/casing/accel)")
    if "reading" in present:
        r = rec.stream("reading")
        data.t_out_s = r["t_ns"] * 1e-9
        data.dphi_rad = r["dphi_rad"]
        data.reading_kg_s = r["flow_reading_kg_s"]
        t_out_ns = r["t_ns"]
        if "flow_true" in present:
            ft = rec.stream("flow_true")
            if ft["t_ns"].size:
                i = np.clip(np.searchsorted(ft["t_ns"], t_out_ns, side="right") - 1, 0,
                            ft["t_ns"].size - 1)
                data.flow_true_kg_s = ft["flow_true_kg_s"][i]
        if data.flow_true_kg_s is None:
            run = rec.config.get("run", {}) if isinstance(rec.config.get("run"), dict) else {}
            flow = float(run.get("flow_kg_s", design.flow.mass_flow_kg_s) or 0.0)
            data.flow_true_kg_s = np.full(t_out_ns.size, flow)
            data.notes.append(f"no true-flow topic: taking {flow:g} kg/s from the configuration")
        if "demod" in present:
            d = rec.stream("demod")
            if np.array_equal(d["t_ns"], t_out_ns):
                data.y_act, data.y_cor = d["y_act"], d["y_cor"]
        if "drive_status" in present:
            s = rec.stream("drive_status")
            if np.array_equal(s["t_ns"], t_out_ns):
                data.drive_freq_hz = s["drive_freq_hz"]
    else:
        data.notes.append("no reading (/meter/reading): no error statistics")
    return data


# ---------------------------------------------------------------------------------------------
# analysis pieces

def _settle_s(design) -> float:
    from vmeter.instrument.meter import settle_time_s  # noqa: PLC0415

    return settle_time_s(design)


def _lpf_delay_s(design) -> float:
    """Group delay at DC of the demodulator's low-pass (the reading lags the input by it)."""
    e = design.electronics
    b, a = ss.butter(e.lpf_order, e.lpf_cutoff_hz, fs=e.fs_hz)
    _, gd = ss.group_delay((b, a), w=[1e-3], fs=e.fs_hz)
    return float(gd[0]) / e.fs_hz


@dataclass(frozen=True)
class SweepAnalysis:
    """Transmissibility from a sweep (Fig 8) beside the model, per window along the sweep.

    ``phasor`` and ``rms`` are the two estimates of |T_Δφ,a0| (rad per m/s²; see the module
    notes), ``model`` the Eq 14 magnitude with the demodulation and ``model_raw`` without.
    """

    freq_hz: np.ndarray
    t_s: np.ndarray
    phasor: np.ndarray
    rms: np.ndarray
    model: np.ndarray
    model_raw: np.ndarray
    accel_rms_m_s2: np.ndarray
    axis: str
    f_drive_hz: float
    window_s: float
    frequency_source: str  # "config" (the recorded sweep law) or "measured" (chirp detection)
    law: SweepLaw | None = None

    def deviation_db(self, f_lo_hz: float, f_hi_hz: float, estimate: str = "phasor",
                     exclude_hz: float = 0.0) -> float:
        """Largest |20·log10(estimate / model)| over windows in [f_lo, f_hi] (NaN if none),
        leaving out |f − f_drive| < ``exclude_hz``."""
        est = getattr(self, estimate)
        sel = ((self.freq_hz >= f_lo_hz) & (self.freq_hz <= f_hi_hz)
               & (np.abs(self.freq_hz - self.f_drive_hz) >= exclude_hz) & np.isfinite(est))
        if not np.any(sel):
            return float("nan")
        return float(np.max(np.abs(20 * np.log10(est[sel] / self.model[sel]))))

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in ("axis", "f_drive_hz", "window_s",
                                             "frequency_source")}
        out["law"] = None if self.law is None else self.law.as_dict()
        for k in ("freq_hz", "t_s", "phasor", "rms", "model", "model_raw", "accel_rms_m_s2"):
            out[k] = np.asarray(getattr(self, k)).tolist()
        out["max_deviation_db_83_93_hz"] = {
            "phasor": self.deviation_db(83, 93, "phasor"),
            "rms": self.deviation_db(83, 93, "rms"),
            "rms_beyond_1hz_of_f_drive": self.deviation_db(83, 93, "rms", exclude_hz=1.0)}
        return out


def analyze_sweep(data: RunData, model=None, law: SweepLaw | None = None,
                  window_s: float = 1.0) -> SweepAnalysis | None:
    """Fig 8 from a recorded or replayed sweep; None when ``data`` holds no sweep.

    The sweep law comes from ``law``, else the configuration (:func:`sweep_from_config`), else
    the frequency is measured window by window (:func:`detect_sweep`).  Windows before the
    meter has settled, or where the sweep is off, are left out.
    """
    if data.a0 is None or data.dphi_rad is None or data.t_out_s is None:
        return None
    law = law or sweep_from_config(data.config)
    axis = law.axis if law is not None else _dominant_axis(data.a0)
    if axis is None:
        return None
    x = data.a0[:, AXES.index(axis)]
    fs = data.fs_hz
    if law is not None:
        source = "config"

        def freq_of_t(t):
            return law.frequency_hz(np.asarray(t) + data.t0_s)
    else:
        found = detect_sweep(x, fs, window_s)
        if found is None:
            return None
        source = "measured"
        tk, fk = found

        def freq_of_t(t):
            return np.interp(t, tk, fk, left=np.nan, right=np.nan)
    design = data.design
    model = meter_model(design) if model is None else model
    S = analysis.sensitivity(model)
    settle = _settle_s(design)
    delay = _lpf_delay_s(design)
    fs_out = data.output_rate_hz
    t_out = data.t_out_s - data.t0_s - delay  # on the acceleration's time axis
    flow = data.flow_true_kg_s if data.flow_true_kg_s is not None else 0.0
    err = data.dphi_rad - S * flow
    res = sweep_transmissibility(x, fs, err, fs_out, freq_of_t, t0_y_s=float(t_out[0]),
                                 window_s=window_s)
    keep = np.isfinite(res.freq_hz) & (res.t_s >= settle) & (res.rms_in > 0)
    phasor = np.full(res.t_s.size, np.nan)
    if data.y_act is not None and data.y_cor is not None and data.drive_freq_hz is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            z = 2 * data.y_cor / data.y_act - 1j * S * flow  # Δφ = Im(z) (Eq 11)
        # lock-in: the acceleration's analytic signal, delayed like the reading and shifted to
        # baseband with the drive (reference) phase θ, is what z follows: z ≈ T(f)·u (Eq 13-14)
        theta = 2 * np.pi * np.cumsum(data.drive_freq_hz) / fs_out
        k = np.clip(np.round(t_out * fs).astype(np.int64), 0, x.size - 1)
        u = ss.hilbert(x)[k] * np.exp(-1j * theta)
        ok = np.isfinite(z)
        for i, tc in enumerate(res.t_s):
            sel = ok & (np.abs(t_out - tc) < window_s / 2)
            den = float(np.sum(np.abs(u[sel]) ** 2))
            if den > 0:
                phasor[i] = abs(np.sum(z[sel] * np.conj(u[sel]))) / den
    f_drive = (float(np.median(data.drive_freq_hz[data.t_out_s >= settle]))
               if data.drive_freq_hz is not None and np.any(data.t_out_s >= settle)
               else analysis.actuation_frequency_hz(model))
    f = res.freq_hz[keep]
    if f.size == 0:
        return None
    mdl = np.abs(analysis.transmissibility(model, f, axis, True, f_drive_hz=f_drive))
    raw = np.abs(analysis.transmissibility(model, f, axis, False))
    return SweepAnalysis(freq_hz=f, t_s=res.t_s[keep], phasor=phasor[keep],
                         rms=res.magnitude[keep], model=mdl, model_raw=raw,
                         accel_rms_m_s2=res.rms_in[keep], axis=axis, f_drive_hz=f_drive,
                         window_s=float(window_s), frequency_source=source, law=law)


def _dominant_axis(a0: np.ndarray) -> str | None:
    rms = np.sqrt(np.mean(a0[:, :3] ** 2, axis=0))
    if not np.any(rms > 0):
        return None
    return _TRANSLATIONS[int(np.argmax(rms))]


def _psd_nperseg(fs_hz: float, n: int) -> int:
    return int(min(n, 2 ** math.ceil(math.log2(max(fs_hz, 2.0)))))  # ≈ 1 Hz resolution


def analyze(rec, *, window_s: float = 1.0) -> dict:
    """Everything ``vmeter analyze`` reports about one recording, JSON-ready.

    Parameters
    ----------
    rec : Recording or path-like
    window_s : float
        Window of the sweep transmissibility estimates.

    Returns
    -------
    dict
        ``path``, ``complete``, ``channels`` (per topic: samples, rate), ``design``,
        ``sensitivity_rad_s_kg``, ``settle_s``, ``accel`` (per axis RMS; dominant axis, its VC
        class and margin), ``error`` (RMS reading error in kg/s and g/h, Δφ RMS in rad, and
        the measured cumulative RMS), ``estimate`` (Eq 16 per axis and in all, rad; ratio
        measured/estimate), ``sweep`` (or None), ``notes``, and ``_arrays`` (for figures; not
        JSON).
    """
    from vmeter.floor import classify_psd  # noqa: PLC0415
    from vmeter.io import open_recording  # noqa: PLC0415

    if not hasattr(rec, "topics"):
        rec = open_recording(rec)
    data = run_data(rec)
    design = data.design
    model = meter_model(design)
    S = analysis.sensitivity(model)
    settle = _settle_s(design)
    out: dict = {
        "path": str(rec.path), "complete": rec.complete, "recovered_note": rec.recovered_note,
        "duration_s": rec.duration_s(), "design": design.name,
        "fs_hz": data.fs_hz, "output_rate_hz": data.output_rate_hz,
        "sensitivity_rad_s_kg": S, "settle_s": settle,
        "channels": {topic: {"stream": t["stream"], "messages": t["messages"],
                             "samples": t["samples"], "rate_hz": t["rate_hz"]}
                     for topic, t in rec.topics().items()},
        "accel": None, "error": None, "estimate": None, "sweep": None,
        "notes": list(data.notes),
    }
    arrays: dict = {"design": design}
    # -- acceleration PSD and its VC class (the settled span, the one the error is taken over)
    if data.a0 is not None:
        fs = data.fs_hz
        k0 = int(max(0.0, settle - data.t0_s) * fs)
        a = data.a0[k0:] if data.a0.shape[0] - k0 >= 2 * fs else data.a0
        if k0 and a is data.a0:
            out["notes"].append("recording shorter than settling + 2 s: PSD over all of it")
        rms = np.sqrt(np.mean(a**2, axis=0))
        nonzero = [ax for ax, r in zip(AXES, rms) if r > 0]
        acc = {"rms": dict(zip(AXES, map(float, rms))), "axes_excited": nonzero,
               "dominant_axis": None, "vc_class": None, "vc_margin": None,
               "psd_rms_m_s2": None}
        if nonzero:
            f, p = welch_psd(a.T, fs, nperseg=_psd_nperseg(fs, a.shape[0]))
            arrays["psd_f_hz"], arrays["psd"] = f, p
            dom = _dominant_axis(a)
            if dom is not None:
                pd = p[AXES.index(dom)]
                acc["dominant_axis"] = dom
                acc["psd_rms_m_s2"] = float(rms_from_psd(f, pd))
                try:
                    acc["vc_class"], margin = classify_psd(f, pd)
                    acc["vc_margin"] = None if not math.isfinite(margin) else margin
                except VmeterError as exc:
                    out["notes"].append(str(exc))
            # -- Eq 16 from the recorded PSD, per excited axis; axes taken as uncorrelated
            per = {}
            cum = {}
            for ax in nonzero:
                c = analysis.cumulative_rms(model, f, p[AXES.index(ax)], ax, demod=True)
                per[ax] = float(c[-1])
                cum[ax] = c
            arrays["eq16_cum"] = cum
            total = math.sqrt(sum(v**2 for v in per.values()))
            out["estimate"] = {"sigma_dphi_rad": total, "per_axis_rad": per,
                               "sigma_flow_kg_s": total / S}
        out["accel"] = acc
    # -- the reading error
    if data.dphi_rad is not None and data.t_out_s.size:
        t = data.t_out_s
        sel = t >= settle
        if not np.any(sel):
            sel = np.ones(t.shape, bool)
            out["notes"].append("recording shorter than the settling time: error over all of it")
        err_kg_s = data.reading_kg_s - data.flow_true_kg_s
        dphi_err = data.dphi_rad - S * data.flow_true_kg_s
        e = dphi_err[sel]
        er = {"rms_error_kg_s": float(np.sqrt(np.mean(err_kg_s[sel] ** 2))),
              "mean_error_kg_s": float(np.mean(err_kg_s[sel])),
              "dphi_rms_rad": float(np.std(e)),
              "samples": int(sel.sum()), "from_s": float(t[sel][0])}
        er["rms_error_g_h"] = er["rms_error_kg_s"] * 3.6e6
        fo = data.output_rate_hz
        if fo and e.size >= 16:
            fe, pe = welch_psd(e, fo, nperseg=min(e.size, int(8 * fo)))
            ce = cumulative_rms(fe, pe)
            arrays["err_f_hz"], arrays["err_cum"] = fe, ce
            er["cumulative_rms_rad_at_hz"] = {f"{x:g}": float(np.interp(x, fe, ce))
                                              for x in (0.5, 1, 2, 5, 10) if x <= fe[-1]}
        arrays["t_out_s"], arrays["dphi_err"], arrays["settle_s"] = t, dphi_err, settle
        out["error"] = er
        if out["estimate"] is not None and out["estimate"]["sigma_dphi_rad"] > 0:
            out["estimate"]["measured_over_estimate"] = (
                er["dphi_rms_rad"] / out["estimate"]["sigma_dphi_rad"])
    # -- sweep
    sw = analyze_sweep(data, model, window_s=window_s)
    if sw is not None:
        out["sweep"] = sw.as_dict()
        arrays["sweep"] = sw
    out["_arrays"] = arrays
    return out


def table_rows(results: list[dict]) -> tuple[list[list], list[str]]:
    """Table 1 of several analysed recordings: disturbance RMS, measured Δφ RMS and the Eq 16
    estimate (mrad), as (rows, headers)."""
    headers = ["recording", "axis", "disturbance RMS [m/s2]", "VC class", "measured RMS [mrad]",
               "Eq 16 [mrad]", "measured/Eq16"]
    rows = []
    for r in results:
        acc, er, est = r.get("accel") or {}, r.get("error") or {}, r.get("estimate") or {}
        ratio = est.get("measured_over_estimate")
        rows.append([
            Path(r["path"]).name, acc.get("dominant_axis") or "-",
            _g(acc.get("psd_rms_m_s2"), 4), acc.get("vc_class") or "-",
            _g(None if not er else er["dphi_rms_rad"] * 1e3, 4),
            _g(None if not est else est["sigma_dphi_rad"] * 1e3, 4),
            _g(ratio, 3),
        ])
    return rows, headers


def _g(x, digits: int) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}"


def to_json(result: dict) -> dict:
    """``result`` without the figure arrays, NaN/inf as None."""
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if k != "_arrays"}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, (np.floating, float)):
            return float(v) if math.isfinite(v) else None
        if isinstance(v, np.integer):
            return int(v)
        return v
    return clean(result)


# ---------------------------------------------------------------------------------------------
# figures

def write_figures(result: dict, out_dir, stem: str | None = None, force: bool = False) -> list:
    """PNG figures of :func:`analyze`'s result into ``out_dir``: ``<stem>-psd.png`` (PSD and
    VC curves), ``<stem>-error.png`` (Δφ error in time, measured and Eq 16 cumulative RMS) and,
    for a sweep, ``<stem>-transmissibility.png`` (Fig 8).  Returns the paths written."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from vmeter.floor import CURVES, floor_curve  # noqa: PLC0415

    out_dir = Path(out_dir)
    stem = stem or Path(result["path"]).stem
    a = result["_arrays"]
    planned = []
    if "psd" in a:
        planned.append("psd")
    if "dphi_err" in a:
        planned.append("error")
    if "sweep" in a:
        planned.append("transmissibility")
    paths = [out_dir / f"{stem}-{p}.png" for p in planned]
    clash = [p for p in paths if p.exists()]
    if clash and not force:
        raise VmeterError(f"{clash[0]} exists; refusing to overwrite it (use --force)")
    if out_dir.exists() and not out_dir.is_dir():
        raise VmeterError(f"--out {out_dir}: not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    title = Path(result["path"]).name
    if "psd" in a:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        f, p = a["psd_f_hz"], a["psd"]
        for i, name in enumerate(AXES):
            if np.any(p[i][1:] > 0) and name in result["accel"]["axes_excited"]:
                ax.loglog(f[1:], p[i][1:], lw=1.2, label=f"$a_{{{name[1]}}}$ ({name})")
        for c in CURVES:
            if c.startswith("VC-"):
                fc, pc = floor_curve(c, f_min_hz=1.0, f_max_hz=1000.0)
                ax.loglog(fc, pc, lw=0.7, color="0.6", ls="--")
                ax.text(fc[-1], pc[-1], c, fontsize=6, color="0.4", va="center")
        acc = result["accel"]
        ax.set(xlabel="frequency [Hz]", ylabel="acceleration PSD [(m/s²)²/Hz]",
               title=f"{title}: casing acceleration, class {acc['vc_class']}",
               xlim=(1, max(f[-1], 10)))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        written.append(_save(fig, paths[planned.index("psd")]))
    if "dphi_err" in a:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6.5))
        t, e = a["t_out_s"], a["dphi_err"]
        ax1.plot(t, e * 1e3, lw=0.6)
        ax1.axvline(a["settle_s"], color="0.5", ls=":", lw=1)
        er = result["error"]
        ax1.set(xlabel="time [s]", ylabel="Δφ error [mrad]",
                title=f"{title}: reading error, RMS {er['dphi_rms_rad'] * 1e3:.4g} mrad "
                      f"({er['rms_error_g_h']:.3g} g/h) after {a['settle_s']:g} s")
        ax1.grid(True, alpha=0.3)
        if "err_cum" in a:
            ax2.semilogx(a["err_f_hz"][1:], a["err_cum"][1:] * 1e3,
                         label="measured, vs reading frequency |f − f₃|")
        if "eq16_cum" in a:
            f = a["psd_f_hz"]
            for ax_name, c in a["eq16_cum"].items():
                ax2.semilogx(f[1:], c[1:] * 1e3, ls="--",
                             label=f"Eq 16 from the recorded PSD ({ax_name}), vs disturbance f")
        ax2.set(xlabel="frequency [Hz]", ylabel="cumulative RMS Δφ [mrad]")
        ax2.grid(True, which="both", alpha=0.3)
        ax2.legend(fontsize=8)
        written.append(_save(fig, paths[planned.index("error")]))
    if "sweep" in a:
        written.append(sweep_figure(a["sweep"], a["design"], paths[planned.index("transmissibility")],
                                    title=title))
    return written


def sweep_figure(sw: SweepAnalysis, design, path, title: str = "") -> Path:
    """Fig 8: the two sweep estimates of |T_Δφ,a0| beside the model with and without the
    demodulation; written to ``path`` (PNG)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(7, 4.5))
    fm = np.geomspace(max(1.0, sw.freq_hz.min() * 0.8), sw.freq_hz.max() * 1.25, 800)
    model = meter_model(design)
    ax.semilogy(fm, np.abs(analysis.transmissibility(model, fm, sw.axis, True,
                                                     f_drive_hz=sw.f_drive_hz)),
                color="k", lw=1.5, label="model, with demodulation (Eq 14)")
    ax.semilogy(fm, np.abs(analysis.transmissibility(model, fm, sw.axis, False)),
                color="0.6", lw=0.8, ls="--", label="model, without demodulation")
    ax.semilogy(sw.freq_hz, sw.rms, ".", ms=3, alpha=0.7,
                label=f"sweep: RMS Δφ / RMS a ({sw.window_s:g} s windows)")
    ax.semilogy(sw.freq_hz, sw.phasor, ".", ms=3, alpha=0.7,
                label="sweep: lock-in of 2·Y_cor/Y_act on the acceleration")
    ax.axvspan(83, 93, color="C2", alpha=0.08)
    ax.set(xlabel=f"disturbance frequency [Hz] ({sw.axis})",
           ylabel=f"|T_Δφ,{sw.axis}| [rad/(m/s²)]",
           title=f"{title}: transmissibility from the sweep (Fig 8)".lstrip(": "))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, Path(path))


def _save(fig, path: Path) -> Path:
    from vmeter.files import save_figure  # noqa: PLC0415

    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


# ---------------------------------------------------------------------------------------------
# replay

@dataclass
class ReplayResult:
    """What :func:`replay` did and how the new reading compares with the recorded one."""

    source: str
    written: Path | None
    design_name: str
    design_source: str
    fs_source_hz: float
    fs_hz: float
    resampled: bool
    duration_s: float
    settle_s: float
    original: dict
    replay: dict
    difference: dict
    sweep: SweepAnalysis | None
    data: RunData
    realtime_factor: float

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in (
            "source", "design_name", "design_source", "fs_source_hz", "fs_hz", "resampled",
            "duration_s", "settle_s", "original", "replay", "difference", "realtime_factor")}
        out["written"] = None if self.written is None else str(self.written)
        out["sweep"] = None if self.sweep is None else self.sweep.as_dict()
        return to_json(out)


def _drive_config(config: dict):
    from vmeter.instrument.meter import DriveConfig  # noqa: PLC0415

    raw = (config.get("meter") or {}).get("drive") if isinstance(config.get("meter"),
                                                                  dict) else None
    if not isinstance(raw, dict):
        return DriveConfig()
    names = {f.name for f in dataclasses.fields(DriveConfig)}
    try:
        return DriveConfig(**{k: v for k, v in raw.items() if k in names})
    except TypeError:
        return DriveConfig()


def resample_accel(a0: np.ndarray, fs_from_hz: float, fs_to_hz: float) -> np.ndarray:
    """Resample casing acceleration (n, 6) by a rational factor (scipy.signal.resample_poly)."""
    if abs(fs_from_hz - fs_to_hz) <= 1e-9 * fs_to_hz:
        return a0
    ratio = Fraction(fs_to_hz / fs_from_hz).limit_denominator(10_000)
    if abs(float(ratio) - fs_to_hz / fs_from_hz) > 1e-9 * fs_to_hz / fs_from_hz:
        raise InputDataError(f"cannot resample {fs_from_hz:g} Hz to {fs_to_hz:g} Hz by a "
                             "rational factor with a denominator ≤ 10000")
    return ss.resample_poly(a0, ratio.numerator, ratio.denominator, axis=0)


def _error_stats(t_s, reading, flow, dphi, S, settle) -> dict:
    sel = t_s >= settle
    if not np.any(sel):
        sel = np.ones(t_s.shape, bool)
    e = reading[sel] - flow[sel]
    return {"rms_error_kg_s": float(np.sqrt(np.mean(e**2))),
            "rms_error_g_h": float(np.sqrt(np.mean(e**2)) * 3.6e6),
            "dphi_rms_rad": float(np.std(dphi[sel] - S * flow[sel])),
            "mean_reading_kg_s": float(np.mean(reading[sel]))}


def replay(source, *, design=None, design_source: str | None = None, realtime: bool = False,
           record=None, force: bool = False, command: str = "", progress: bool | None = None,
           window_s: float = 1.0) -> ReplayResult:
    """Feed a recording's casing acceleration into a new virtual meter.

    Parameters
    ----------
    source : path-like or Recording
    design : Design, optional
        The meter to replay through (default: the recorded design).
    design_source : str, optional
        Where ``design`` came from (for the report and the new recording's configuration).
    realtime : bool
        Pace the replay to the wall clock.
    record : path-like, None or False
        The new recording: a path, None for a new file under recordings/runs/, False for none.
    force : bool
        Overwrite ``record`` if it exists.

    Returns
    -------
    ReplayResult
        With the RMS reading error of the original and of the replay (after settling), the RMS
        of their difference over the common output instants, and for a sweep the Fig 8 analysis
        of the replay.

    Raises
    ------
    RecordingError
        The recording holds no casing acceleration (or no usable design when none is given).
    """
    from vmeter.instrument.meter import MeterConfig, VirtualMeter  # noqa: PLC0415
    from vmeter.instrument.run import SignalCasing, run_meter  # noqa: PLC0415
    from vmeter.io import Recorder, default_recording_path, open_recording  # noqa: PLC0415

    rec = source if hasattr(source, "topics") else open_recording(source)
    streams = {t["stream"] for t in rec.topics().values()}
    if "accel" not in streams:
        raise RecordingError(f"{rec.path}: has no casing acceleration (topic /casing/accel): "
                             "nothing to replay")
    t_ns, a0, fs_src = rec.acceleration()
    rec_design = None
    if design is None:
        design = rec_design = recorded_design(rec)
        design_source = "recorded"
    design_source = design_source or "given"
    cfg = rec.config
    run_cfg = cfg.get("run") if isinstance(cfg.get("run"), dict) else {}
    seed = rec.seed if rec.seed is not None else int(run_cfg.get("seed", 0) or 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # modes above Nyquist: said by the meter's own model
        meter = VirtualMeter(design, MeterConfig(drive=_drive_config(cfg), seed=seed),
                             model=meter_model(design))
    fs = meter.fs_hz
    a_in = resample_accel(a0, fs_src, fs)
    resampled = a_in is not a0
    duration = a_in.shape[0] / fs
    t0_s = float(t_ns[0]) * 1e-9
    # the recorded true flow, at the replay's sample times (recording time = t0 + t)
    flow: float | object = float(run_cfg.get("flow_kg_s", 0.0) or 0.0)
    if "flow_true" in streams:
        ft = rec.stream("flow_true")
        if ft["t_ns"].size:
            v = ft["flow_true_kg_s"]
            if np.all(v == v[0]):
                flow = float(v[0])
            else:
                tf = ft["t_ns"] * 1e-9

                def flow(t, tf=tf, v=v):  # noqa: F811 - the time-varying case
                    return np.interp(np.asarray(t) + t0_s, tf, v)
    if not callable(flow) and flow != 0 and meter.model.fe.fluid_mass_per_m <= 0:
        raise InputDataError(f"the recorded flow {flow:g} kg/s needs a fluid in the tube; the "
                             f"design {design.name!r} has {design.fluid.name}")
    changes = tuple((float(t) - t0_s, str(f)) for t, f in run_cfg.get("fluid_changes", ())
                    if float(t) - t0_s >= 0)
    # the new recording's configuration: the original's, with this meter and a replay note
    new_cfg = copy.deepcopy(cfg) if isinstance(cfg, dict) else {}
    new_cfg["design"] = design.to_dict()
    new_cfg["meter"] = {"sensitivity_rad_s_kg": meter.sensitivity_rad_s_kg,
                        "drive_frequency_hz": meter.f_drive0_hz,
                        "drive": dataclasses.asdict(meter.config.drive)}
    new_cfg["run"] = {**run_cfg, "duration_s": duration, "seed": seed, "realtime": realtime}
    new_cfg["version"] = __version__
    new_cfg["replay"] = {"source": str(rec.path), "source_complete": rec.complete,
                         "source_fs_hz": fs_src, "fs_hz": fs, "resampled": resampled,
                         "design": design_source, "source_t0_s": t0_s}
    json.dumps(new_cfg, default=str)  # fail before creating a file
    collected: dict[str, list] = {k: [] for k in ("t", "d", "r", "ya", "yc", "fd", "ft")}

    def on_block(b):
        collected["t"].append(b.out_t_ns())
        collected["d"].append(b.dphi_rad)
        collected["r"].append(b.flow_reading_kg_s)
        collected["ya"].append(b.y_act)
        collected["yc"].append(b.y_cor)
        collected["fd"].append(b.drive_freq_hz)
        idx = np.minimum((b.out_t_ns() - b.t0_ns) // b.dt_ns, b.n_samples - 1).astype(int)
        collected["ft"].append(b.flow_true_kg_s[idx])

    sinks = []
    written = None
    recorder = None
    if record is not False:
        path = default_recording_path("replay") if record in (None, True) else Path(record)
        if path.resolve() == Path(rec.path).resolve():
            raise RecordingError(f"{path}: is the recording being replayed; refusing to "
                                 "overwrite it")
        recorder = Recorder(path, config=new_cfg, design_toml=design.to_toml(), seed=seed,
                            command=command, force=force)
        sinks.append(recorder)
        written = path
    try:
        result = run_meter(meter, duration, flow_kg_s=flow, casing=SignalCasing(a_in, axis=None),
                           sinks=tuple(sinks), realtime=realtime, progress=progress,
                           on_block=on_block, fluid_changes=changes)
    finally:
        if recorder is not None:
            recorder.close()
    cat = {k: (np.concatenate(v) if v else np.empty(0)) for k, v in collected.items()}
    data = RunData(design=design, config=new_cfg, fs_hz=fs, a0=a_in, t0_s=0.0,
                   t_out_s=cat["t"] * 1e-9, dphi_rad=cat["d"], reading_kg_s=cat["r"],
                   flow_true_kg_s=cat["ft"], y_act=cat["ya"], y_cor=cat["yc"],
                   drive_freq_hz=cat["fd"])
    S_new = meter.sensitivity_rad_s_kg
    settle = max(_settle_s(design), _settle_s(rec_design) if rec_design else 0.0)
    rep = _error_stats(data.t_out_s, data.reading_kg_s, data.flow_true_kg_s, data.dphi_rad,
                       S_new, settle)
    # the original reading, on the recording's own time axis shifted to start at 0
    orig, diff = {}, {}
    if "reading" in streams:
        od = run_data(rec, design=rec_design or recorded_design_or(rec, design))
        S_old = float((cfg.get("meter") or {}).get("sensitivity_rad_s_kg")
                      or analysis.sensitivity(meter_model(od.design)))
        t_o = od.t_out_s - t0_s
        orig = _error_stats(t_o, od.reading_kg_s, od.flow_true_kg_s, od.dphi_rad, S_old, settle)
        diff = _difference(t_o, od.reading_kg_s, od.dphi_rad, data.t_out_s,
                           data.reading_kg_s, data.dphi_rad, settle)
    sweep = analyze_sweep(data, meter.model, window_s=window_s)
    return ReplayResult(
        source=str(rec.path), written=written, design_name=design.name,
        design_source=design_source, fs_source_hz=fs_src, fs_hz=fs, resampled=resampled,
        duration_s=duration, settle_s=settle, original=orig, replay=rep, difference=diff,
        sweep=sweep, data=data, realtime_factor=result.summary.realtime_factor)


def _difference(t_o, r_o, d_o, t_r, r_r, d_r, settle) -> dict:
    """Replay minus original over the common output instants after ``settle`` (the original
    linearly interpolated to the replay's instants when the output clocks differ)."""
    ns_o = np.round(t_o * 1e9).astype(np.int64)
    ns_r = np.round(t_r * 1e9).astype(np.int64)
    common = np.intersect1d(ns_o, ns_r)
    common = common[common >= settle * 1e9]
    if common.size:
        io, ir = np.searchsorted(ns_o, common), np.searchsorted(ns_r, common)
        dr, dd = r_r[ir] - r_o[io], d_r[ir] - d_o[io]
        out = {"interpolated": False, "identical": bool(np.array_equal(r_r[ir], r_o[io]))}
    else:
        sel = (t_r >= settle) & (t_r >= t_o[0]) & (t_r <= t_o[-1]) if t_o.size else t_r < 0
        if not np.any(sel):
            return {"samples": 0}
        dr = r_r[sel] - np.interp(t_r[sel], t_o, r_o)
        dd = d_r[sel] - np.interp(t_r[sel], t_o, d_o)
        out = {"interpolated": True, "identical": False}
    out.update(samples=int(dr.size), rms_kg_s=float(np.sqrt(np.mean(dr**2))),
               rms_g_h=float(np.sqrt(np.mean(dr**2)) * 3.6e6),
               dphi_rms_rad=float(np.sqrt(np.mean(dd**2))),
               max_abs_kg_s=float(np.max(np.abs(dr))))
    return out


def recorded_design_or(rec, fallback):
    """The recorded design, or ``fallback`` when the recording holds none."""
    try:
        return recorded_design(rec)
    except RecordingError:
        return fallback
