"""Offline analysis of one recording, streamed block by block (nothing is simulated again).

:func:`analyze` reads the casing acceleration, the meter's output and, for a real meter's log,
its two sensor signals, in blocks; it holds only output-rate series (100 Hz) and fixed-size
accumulators, so an hour-long file costs what a minute does.  It reports

* the channels and their rates;
* the casing acceleration: RMS per axis, Welch PSD (streaming, :class:`dsp.accumulate.StreamingWelch`)
  of the settled span, the dominant axis and its VC class;
* the Eq 16 estimate σ_Δφ from the *recorded* PSD with the model rebuilt from the recorded
  design (or ``design``), beside the measured error (Table 1);
* the reading error: RMS, Δφ RMS and mean, the measured cumulative RMS;
* the Fig 8 transmissibility when the acceleration is a sweep (:mod:`vmeter.offline.sweep_analysis`).

A real meter's log (``s1``, ``s2`` but no demodulated stream) is demodulated here with the
same block the virtual meter runs (:class:`dsp.demod.PhaseDemodulator`: I/Q mixing, the
design's Butterworth low-pass, decimation to the output rate, Δφ = 2·Im(Y_cor/Y_act), Eq 11)
with a reference recovered from y_act = (s1 − s2)/2, see :func:`demodulate_sensors`.
"""

from __future__ import annotations

import math

import numpy as np

from dsp.accumulate import RunningMoments, StreamingWelch
from dsp.demod import PhaseDemodulator
from dsp.spectra import cumulative_rms, welch_psd
from vmeter.errors import InputDataError, RecordingError, check_duration_s
from vmeter.frequency import transfer
from vmeter.instrument.block import AXES
from vmeter.offline.loading import (
    FlowAtInstants,
    design_for,
    has_stream,
    iter_stream,
    meter_model,
    open_source,
    stream_info,
)
from vmeter.offline.sweep_analysis import (
    MeasuredSweep,
    SweepCollector,
    WindowPeaks,
    lowpass_delay_s,
    sweep_from_config,
)
from vmeter.paper import FIT_BAND_HZ  # the band of Fig 8 where the sweep meets the model

__all__ = ["analyze", "demodulate_sensors", "sensor_output", "OutputSeries", "error_stats",
           "table_rows", "to_json", "FIT_BAND_HZ"]

_TRANSLATIONS = AXES[:3]


def _settle_s(design) -> float:
    from vmeter.instrument.meter import settle_time_s

    return settle_time_s(design)


def _psd_nperseg(fs_hz: float, n: int) -> int:
    return int(min(n, 2 ** math.ceil(math.log2(max(fs_hz, 2.0)))))  # ≈ 1 Hz resolution


class OutputSeries:
    """Output-rate series of a meter (recorded or demodulated here), on the recording's clock.

    Attributes: ``t_ns`` (int64), ``dphi_rad``, ``reading_kg_s``, ``flow_true_kg_s``,
    ``y_act``, ``y_cor`` (complex, or None), ``theta_rad`` (the drive phase at the output
    instants, or None), ``drive_freq_hz`` (per sample, or None), ``drive_frequency_hz``
    (one value), ``source`` (``"recorded"`` or ``"demodulated"``), ``notes``.
    """

    def __init__(self, **kw):
        self.y_act = self.y_cor = self.theta_rad = self.drive_freq_hz = None
        self.drive_frequency_hz = None
        self.drive_check = None
        self.locked = None
        self.demodulation = None
        self.notes = []
        self.__dict__.update(kw)

    @property
    def t_s(self) -> np.ndarray:
        """Output sample times, s."""
        return self.t_ns * 1e-9

    @property
    def rate_hz(self) -> float | None:
        """Output rate from the median sample interval, Hz (None with fewer than two samples)."""
        if self.t_ns.size < 2:
            return None
        return float(1e9 / np.median(np.diff(self.t_ns)))


def _cat(parts, dtype=float):
    return np.concatenate(parts) if parts else np.empty(0, dtype)


def _flow_true(rec, t_ns, design, notes) -> np.ndarray:
    if has_stream(rec, "flow_true"):
        v = FlowAtInstants(rec).at(t_ns)
        if v.size and np.all(np.isfinite(v)):
            return v
    cfg = rec.config if isinstance(rec.config, dict) else {}
    run = cfg.get("run") if isinstance(cfg.get("run"), dict) else {}
    try:
        flow = float(run.get("flow_kg_s", design.flow.mass_flow_kg_s) or 0.0)
    except (TypeError, ValueError):
        flow = 0.0
    notes.append(f"no true-flow topic: taking {flow:g} kg/s from the configuration")
    return np.full(t_ns.size, flow)


def recorded_output(rec, design, S: float) -> OutputSeries:
    """The meter's own output-rate series from ``/meter/reading`` (+ demod, drive status)."""
    t, d, r = [], [], []
    for b in iter_stream(rec, "reading"):
        t.append(b["t_ns"])
        d.append(b["dphi_rad"])
        r.append(b["flow_reading_kg_s"])
    out = OutputSeries(t_ns=_cat(t, np.int64), dphi_rad=_cat(d), reading_kg_s=_cat(r),
                       source="recorded")
    out.flow_true_kg_s = _flow_true(rec, out.t_ns, design, out.notes)
    if has_stream(rec, "demod"):
        tt, a, c = [], [], []
        for b in iter_stream(rec, "demod"):
            tt.append(b["t_ns"])
            a.append(b["y_act"])
            c.append(b["y_cor"])
        if np.array_equal(_cat(tt, np.int64), out.t_ns):
            out.y_act, out.y_cor = _cat(a, complex), _cat(c, complex)
    if has_stream(rec, "drive_status"):
        tt, fd, lk = [], [], []
        for b in iter_stream(rec, "drive_status"):
            tt.append(b["t_ns"])
            fd.append(b["drive_freq_hz"])
            lk.append(np.asarray(b["locked"], dtype=bool))
        if np.array_equal(_cat(tt, np.int64), out.t_ns) and out.t_ns.size:
            out.drive_freq_hz = _cat(fd)
            out.locked = _cat(lk, bool)
            fo = out.rate_hz or 1.0
            out.theta_rad = 2 * np.pi * np.cumsum(out.drive_freq_hz) / fo
    out.demodulation = {"source": "recorded (/meter/reading, the meter's own demodulator)"}
    return out


def _parabolic_peak(f, p, lo_hz, hi_hz) -> float:
    sel = np.flatnonzero((f >= lo_hz) & (f <= hi_hz))
    if sel.size < 3:
        raise InputDataError("sensor signals: no spectral peak to take the drive frequency from")
    k = sel[np.argmax(p[sel])]
    k = int(np.clip(k, sel[0] + 1, sel[-1] - 1))
    la, lb, lc = np.log(p[k - 1:k + 2] + 1e-300)
    den = la - 2 * lb + lc
    delta = 0.0 if den == 0 else float(np.clip(0.5 * (la - lc) / den, -0.5, 0.5))
    return float(f[k] + delta * (f[1] - f[0]))


#: The drive tone is searched in this much of a real meter's log after settling, s.
TONE_SEARCH_S = 60.0

#: A drive tone must stand this far above the median of the sensor spectrum, dB.
MIN_DRIVE_SNR_DB = 30.0


def drive_tone_check(f_hz, psd, f_tone_hz: float, drive_range_hz) -> dict:
    """Is the tone at ``f_tone_hz`` a plausible drive?  Its peak density over the spectrum's
    median (dB) and whether it lies in ``drive_range_hz``; ``ok`` when both hold."""
    f = np.asarray(f_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    k = int(np.argmin(np.abs(f - f_tone_hz)))
    peak = float(np.max(p[max(0, k - 1):k + 2]))
    med = float(np.median(p[f >= 2.0])) if np.any(f >= 2.0) else float(np.median(p))
    snr = 10.0 * math.log10(peak / med) if med > 0 and peak > 0 else (
        math.inf if peak > 0 else -math.inf)
    lo, hi = drive_range_hz
    return {"f_hz": float(f_tone_hz), "snr_db": snr, "range_hz": [float(lo), float(hi)],
            "ok": bool(snr >= MIN_DRIVE_SNR_DB and lo <= f_tone_hz <= hi)}


def demodulate_sensors(rec, design, S: float, settle_s: float,
                       drive_range_hz=None) -> OutputSeries:
    """Demodulate a real meter's s1, s2 offline, the way the virtual meter does.

    The drive frequency is found from y_act = (s1 − s2)/2 in two steps:

    1. the peak of its Welch PSD (0.25 Hz bins, Hann) over the first :data:`TONE_SEARCH_S`
       after settling, refined by parabolic interpolation of the log power: the reference
       frequency f_ref;
    2. y_act and y_cor are demodulated against θ_ref = 2π·f_ref·t (continuous phase) with the
       design's low-pass and output rate (:class:`dsp.demod.PhaseDemodulator`, the meter's own
       block, with the meter's amplitude floor); the drive phase at the output instants is
       θ_ref + unwrap(arg Y_act), and the drive frequency is f_ref plus the slope of
       unwrap(arg Y_act), a least-squares line over the settled span.

    Δφ = 2·Im(Y_cor/Y_act) is a ratio of two channels mixed with the same reference, so the
    reference phase cancels: only a reference frequency well inside the low-pass band matters.
    The start-up guard of the meter (Δφ over a floor while |Y_act| is small) uses half the
    smaller of the design's actuation amplitude and the log's own (√2 × RMS of the settled
    y_act), so a meter driven below its design amplitude is not read through the floor.

    With ``drive_range_hz`` the tone is checked (:func:`drive_tone_check`): the result's
    ``drive_check`` says whether it is a plausible drive.
    """
    info = stream_info(rec, "sensors")
    fs = info["rate_hz"] if info else None
    if not fs:
        raise RecordingError(f"{rec.path}: sensor signals without a sample rate")
    e = design.electronics
    dec = max(1, int(round(fs / e.output_rate_hz)))
    if e.lpf_cutoff_hz >= 0.45 * fs / dec:
        raise InputDataError(f"{rec.path}: output rate {fs / dec:g} Hz too low for the "
                             f"design's {e.lpf_cutoff_hz:g} Hz low-pass")
    nper = 4 * int(2 ** math.ceil(math.log2(fs)))
    welch = StreamingWelch(fs, nper)
    amp = RunningMoments()
    t0_ns = None
    k = 0
    k_settle = int(settle_s * fs)
    for b in iter_stream(rec, "sensors"):
        if t0_ns is None and b["t_ns"].size:
            t0_ns = int(b["t_ns"][0])
        if not (np.all(np.isfinite(b["s1_m"])) and np.all(np.isfinite(b["s2_m"]))):
            raise RecordingError(f"{rec.path}: sensor signals hold NaN or Inf")
        ya = 0.5 * (b["s1_m"] - b["s2_m"])
        welch.update(ya)
        amp.update(ya[max(0, k_settle - k):])
        k += ya.size
        if k >= k_settle + TONE_SEARCH_S * fs:  # enough to find the tone: the slope of
            break                               # arg Y_act refines it over the whole log
    if t0_ns is None or welch.n_samples < 4 * dec:
        raise RecordingError(f"{rec.path}: too few sensor samples to demodulate")
    f, p = welch.psd()
    f_ref = _parabolic_peak(f, p, 2.0, 0.45 * fs)
    check = None if drive_range_hz is None else drive_tone_check(f, p, f_ref, drive_range_hz)
    # the meter's start-up guard (Δφ divides by a floor while |Y_act| is below half the set
    # point); a real meter may drive less than the design says: not above half its own
    a_meas = math.sqrt(2.0) * amp.rms if amp.n else design.actuator.amplitude_m
    floor = 0.5 * min(design.actuator.amplitude_m, a_meas)
    demod = PhaseDemodulator(fs, e.lpf_cutoff_hz, e.lpf_order, dec, amp_floor=floor,
                             notches_hz=e.lpf_notches_hz, notch_q=e.lpf_notch_q)
    a_parts, b_parts, d_parts = [], [], []
    k = 0
    cyc = f_ref / fs
    for b in iter_stream(rec, "sensors"):
        s1, s2 = b["s1_m"], b["s2_m"]
        n = s1.size
        idx = k + np.arange(n, dtype=np.int64)
        theta = 2 * np.pi * np.mod(idx * cyc, 1.0)  # continuous phase, |θ| < 2π
        r = demod.process(0.5 * (s1 - s2), 0.5 * (s1 + s2), theta)
        a_parts.append(r.a)
        b_parts.append(r.b)
        d_parts.append(r.dphi)
        k += n
    ya, yc, dphi = _cat(a_parts, complex), _cat(b_parts, complex), _cat(d_parts)
    dt_ns = 1e9 / fs
    j = np.arange(dphi.size)
    t_ns = t0_ns + np.round(((j + 1) * dec - 1) * dt_ns).astype(np.int64)
    fo = fs / dec
    phase = np.unwrap(np.angle(ya))
    t_s = t_ns * 1e-9
    sel = t_s >= t0_ns * 1e-9 + settle_s
    if np.count_nonzero(sel) < 8:
        sel = np.ones(t_s.size, bool)
    slope = np.polyfit(t_s[sel] - t_s[sel][0], phase[sel], 1)[0]
    f_drive = f_ref + slope / (2 * np.pi)
    out = OutputSeries(t_ns=t_ns, dphi_rad=dphi, reading_kg_s=dphi / S, y_act=ya, y_cor=yc,
                       source="demodulated")
    out.theta_rad = 2 * np.pi * f_ref * t_s + phase
    out.drive_frequency_hz = float(f_drive)
    out.drive_check = check
    out.flow_true_kg_s = _flow_true(rec, t_ns, design, out.notes)
    out.demodulation = {
        "source": "demodulated offline from s1, s2 (the meter's PhaseDemodulator)",
        "reference": "f_ref from the Welch peak of y_act = (s1 - s2)/2 (parabolic "
                     "interpolation), continuous phase 2*pi*f_ref*t; drive frequency = f_ref "
                     "+ slope of unwrap(arg Y_act) over the settled span",
        "f_ref_hz": f_ref, "fs_hz": fs, "output_rate_hz": fo,
        "lpf_cutoff_hz": e.lpf_cutoff_hz, "lpf_order": e.lpf_order, "decimation": dec,
        "y_act_amplitude_m": a_meas, "amplitude_floor_m": floor}
    if e.lpf_notches_hz:
        out.demodulation.update(lpf_notches_hz=list(e.lpf_notches_hz), lpf_notch_q=e.lpf_notch_q)
    return out


def sensor_output(rec, design, model, S: float, settle_s: float | None = None):
    """A real meter's s1, s2 demodulated offline (:func:`demodulate_sensors`), its drive tone
    checked against the design's drive range.

    Returns
    -------
    series : OutputSeries or None
        None when the tone is no plausible drive.
    drive_check : dict or None
        :func:`drive_tone_check` of the tone.
    finding : Finding or None
        ``implausible_drive`` with the tone and its signal-to-noise, when it is not a drive.
    """
    from vmeter.instrument.drive_loop import DriveConfig

    settle = _settle_s(design) if settle_s is None else settle_s
    f3 = float(model.f_act_hz)
    span = DriveConfig().freq_span_rel * f3
    series = demodulate_sensors(rec, design, S, settle, (f3 - span, f3 + span))
    chk = series.drive_check
    if chk is None or chk["ok"]:
        return series, chk, None
    from vmeter.assessment.findings import Finding

    lo, hi = chk["range_hz"]
    return None, chk, Finding(
        "implausible_drive",
        f"s1, s2 hold no plausible drive: their strongest tone is at {chk['f_hz']:.2f} "
        f"Hz, {chk['snr_db']:.1f} dB above the median of their spectrum (a drive needs "
        f"≥ {MIN_DRIVE_SNR_DB:g} dB within the design's drive range {lo:.1f}–{hi:.1f} "
        "Hz): no flow figure", ("flow",))


def error_stats(t_s, dphi, reading, flow, S, settle_s, valid=None) -> tuple[dict, np.ndarray]:
    """Reading-error statistics after ``settle_s`` and the settled mask; with ``valid`` (per
    sample: taken with the drive locked) over the valid samples only."""
    sel = t_s >= settle_s
    if not np.any(sel):
        sel = np.ones(t_s.shape, bool)
    if valid is not None and np.any(sel & valid):
        sel = sel & valid
    err_kg_s = reading[sel] - flow[sel]
    e = dphi[sel] - S * flow[sel]
    er = {"rms_error_kg_s": float(np.sqrt(np.mean(err_kg_s**2))),
          "mean_error_kg_s": float(np.mean(err_kg_s)),
          "dphi_rms_rad": float(np.std(e)),
          "dphi_mean_rad": float(np.mean(dphi[sel])),
          "mean_reading_kg_s": float(np.mean(reading[sel])),
          "samples": int(sel.sum()), "from_s": float(t_s[sel][0])}
    er["rms_error_g_h"] = er["rms_error_kg_s"] * 3.6e6
    return er, sel


def _accel_pass(rec, model, out, arrays, window_s):
    """Casing acceleration in one pass: each recorded axis as a floor log (PSD, RMS about the
    mean: :func:`vmeter.io.casing_log.read_floor_log`, the same path as ``vmeter site``) and
    the per-window peaks of the translations (chirp detection).  A floor log is used whole:
    only the meter's reading settles."""
    from vmeter.assessment.floor_log import floor_summary, segment_samples
    from vmeter.io.casing_log import read_floor_log, recorded_axes

    info = stream_info(rec, "accel")
    fs = info["rate_hz"] if info else None
    n = int(info["samples"]) if info else 0
    axes = recorded_axes(rec)
    if not fs or n < 2 or not axes:
        out["notes"].append("casing acceleration without samples or a sample rate")
        return None, None
    # the chirp search looks at the recorded translations only
    trans = [i for i, ax in enumerate(_TRANSLATIONS) if ax in axes]
    peaks = WindowPeaks(fs, window_s, max(1, len(trans)))
    sq = np.zeros(3)

    def on_block(_t_ns, a0):
        a = np.asarray(a0, dtype=float)[:, trans]
        if trans:
            peaks.update(a.T)
            sq[trans] += np.sum((a - a.mean(axis=0)) ** 2, axis=0)

    nper = segment_samples(fs, [model])
    logs = read_floor_log(rec, axes, nper, on_block=on_block)
    summ = {ax: floor_summary(logs[ax]) for ax in axes}
    rms = {ax: logs[ax].rms_m_s2 for ax in axes}
    excited = [ax for ax in axes if rms[ax] > 0]
    acc = {"rms": rms, "rms_ci95": {ax: summ[ax]["rms_ci95_m_s2"] for ax in axes},
           "mean": {ax: logs[ax].mean_m_s2 for ax in axes},
           "axes_recorded": list(axes), "axes_excited": excited,
           "dominant_axis": None, "vc_class": None, "vc_margin": None, "psd_rms_m_s2": None,
           "fs_hz": fs, "warnings": []}
    out["fs_hz"] = fs
    out["accel"] = acc
    detected = None
    if np.any(sq > 0):
        i = int(np.argmax(sq))
        found = peaks.detect(trans.index(i))
        if found is not None:
            detected = MeasuredSweep(found[0], found[1], _TRANSLATIONS[i])
    if not excited:
        return detected, None
    f = logs[axes[0]].f_hz
    arrays["psd_f_hz"] = f
    arrays["psd"] = np.array([logs[ax].psd if ax in logs else np.zeros_like(f) for ax in AXES])
    trans = [ax for ax in excited if ax in _TRANSLATIONS]
    dom = max(trans, key=lambda ax: rms[ax]) if trans else None
    if dom is not None:
        acc["dominant_axis"] = dom
        acc["psd_rms_m_s2"] = summ[dom]["psd_rms_m_s2"]
        acc["vc_class"], acc["vc_margin"] = summ[dom]["vc_class"], summ[dom]["vc_margin"]
        acc["warnings"] = summ[dom]["warnings"]
    for ax in excited:
        acc["warnings"] = acc["warnings"] + [w for w in logs[ax].findings
                                             if w not in acc["warnings"]]
    return detected, logs


def _estimate(logs, model, S, excited, arrays) -> dict:
    """Eq 16 from the recorded PSD per excited axis (the one floor-log assessment,
    :func:`vmeter.assessment.floor_log.assess_design`), axes taken as uncorrelated; their sum's
    degrees of freedom by Satterthwaite's rule."""
    from vmeter.assessment.floor_log import assess_design
    from vmeter.assessment.intervals import rms_interval

    per, per_ci, cum, warnings = {}, {}, {}, []
    dofs, blocked = {}, False
    for ax in excited:
        r = assess_design(logs[ax], model, sensitivity_rad_s_kg=S)
        warnings += [w for w in r["warnings"] if w not in warnings]
        if r["sigma_dphi_rad"] is None:
            blocked = True
            continue
        per[ax], per_ci[ax], dofs[ax] = r["sigma_dphi_rad"], r["sigma_dphi_ci95_rad"], r["dof"]
        cum[ax] = r["cumulative"]
    arrays["eq16_cum"] = cum
    out = {"sigma_dphi_rad": None, "sigma_dphi_ci95_rad": None, "per_axis_rad": per,
           "per_axis_ci95_rad": per_ci, "sigma_flow_kg_s": None, "sigma_flow_kg_s_ci95": None,
           "dof": None, "warnings": warnings}
    if blocked or not per:
        return out
    s2 = {ax: v * v for ax, v in per.items()}
    total2 = sum(s2.values())
    den = sum(s2[ax] ** 2 / dofs[ax] for ax in per if dofs[ax] and math.isfinite(dofs[ax]))
    dof = total2 * total2 / den if den > 0 else math.inf
    total = math.sqrt(total2)
    ci = rms_interval(total, dof)
    out.update(sigma_dphi_rad=total, sigma_dphi_ci95_rad=list(ci), dof=dof,
               sigma_flow_kg_s=total / S, sigma_flow_kg_s_ci95=sorted([ci[0] / S, ci[1] / S]))
    return out


def analyze(rec, *, window_s: float = 1.0, design=None, sensitivity_rad_s_kg: float | None = None,
            recorded_sweep_law: bool = True) -> dict:
    """Everything ``vmeter analyze`` reports about one recording, JSON-ready.

    Parameters
    ----------
    rec : Recording or path-like
    window_s : float
        Window of the RMS-ratio sweep estimate and of the chirp detection.
    design : Design, optional
        The meter's design (default: the recorded design attachment).
    sensitivity_rad_s_kg : float, optional
        S for the reading Φ = Δφ/S (default: Eq 12 from the design's model).
    recorded_sweep_law : bool
        Take a sweep's law from the configuration when it has one (else, and when False, the
        chirp is detected from the acceleration).

    Returns
    -------
    dict
        ``path``, ``complete``, ``channels`` (per topic: samples, rate), ``design``,
        ``sensitivity_rad_s_kg``, ``settle_s``, ``drive_frequency_hz``, ``demodulation``,
        ``accel`` (per axis RMS; dominant axis, its VC class and margin), ``error`` (RMS reading
        error in kg/s and g/h, Δφ RMS and mean in rad, the measured cumulative RMS),
        ``estimate`` (Eq 16 per axis and in all, rad; ratio measured/estimate), ``sweep`` (or
        None), ``notes``, and ``_arrays`` (for figures; not JSON).
    """
    rec = open_source(rec)
    window_s = check_duration_s(window_s, "`window_s`")
    if window_s > rec.duration_s() > 0:  # (a recording without data is refused below)
        raise InputDataError(f"{rec.path}: a window of {window_s:g} s is longer than the "
                             f"recording ({rec.duration_s():.4g} s)")
    notes: list[str] = []
    design = design_for(rec, design, notes)
    model = meter_model(design)
    S = float(sensitivity_rad_s_kg) if sensitivity_rad_s_kg else transfer.sensitivity(model)
    if not (math.isfinite(S) and S != 0):
        raise InputDataError(f"sensitivity {S!r}: must be a finite, non-zero number (rad s/kg)")
    settle = _settle_s(design)
    out: dict = {
        "path": str(rec.path), "complete": rec.complete, "recovered_note": rec.recovered_note,
        "duration_s": rec.duration_s(), "design": design.name,
        "fs_hz": None, "output_rate_hz": None,
        "sensitivity_rad_s_kg": S, "settle_s": settle, "window_s": window_s,
        "drive_frequency_hz": None, "drive_check": None, "locked_fraction": None,
        "demodulation": None,
        "channels": {topic: {"stream": t["stream"], "messages": t["messages"],
                             "samples": t["samples"], "rate_hz": t["rate_hz"]}
                     for topic, t in rec.topics().items()},
        "accel": None, "error": None, "estimate": None, "sweep": None, "notes": notes,
    }
    arrays: dict = {"design": design}
    # -- the meter's output: recorded, or demodulated here from s1, s2
    series = None
    drive_bad = None
    if has_stream(rec, "sensors") and not has_stream(rec, "demod"):
        series, out["drive_check"], drive_bad = sensor_output(rec, design, model, S, settle)
        if has_stream(rec, "reading"):
            notes.append("the recorded reading (/meter/reading) is not used: Δφ is demodulated "
                         "here from s1, s2")
    elif has_stream(rec, "reading"):
        series = recorded_output(rec, design, S)
    else:
        notes.append("no reading (/meter/reading) and no sensor signals (/meter/sensors): "
                     "the floor only, no error statistics")
    if series is not None:
        notes.extend(series.notes)
        out["demodulation"] = series.demodulation
        out["output_rate_hz"] = series.rate_hz
        if series.drive_frequency_hz is None and series.drive_freq_hz is not None:
            sel = series.t_s >= settle
            if np.any(sel):
                series.drive_frequency_hz = float(np.median(series.drive_freq_hz[sel]))
        out["drive_frequency_hz"] = series.drive_frequency_hz
    # -- the acceleration (one streaming pass)
    delay = lowpass_delay_s(design)
    has_accel = has_stream(rec, "accel")
    detected = None
    if has_accel:
        detected, logs = _accel_pass(rec, model, out, arrays, window_s)
        if logs is not None:
            out["estimate"] = _estimate(logs, model, S, out["accel"]["axes_excited"], arrays)
    else:
        notes.append("no casing acceleration (/casing/accel)")
    # -- the drive lock of the recorded readings (after settling)
    lock_note = None
    if series is not None and series.locked is not None and series.locked.size:
        from vmeter.assessment.findings import Finding

        after = series.t_s >= settle
        lk = series.locked[after] if np.any(after) else series.locked
        frac = float(np.mean(lk)) if lk.size else 0.0
        out["locked_fraction"] = frac
        if frac == 0.0:
            lock_note = Finding("drive_not_locked", "drive not locked: no valid reading (no "
                                "reading sample after settling was taken with the drive locked)",
                                ("flow",))
            series = None
        elif frac < 1.0:
            lock_note = Finding("drive_not_locked",
                                f"the drive was unlocked for {100 * (1 - frac):.3g} % of the "
                                "readings after settling: the error statistics use the locked "
                                "ones only")
    # -- the reading error
    if series is not None and series.t_ns.size:
        t = series.t_s
        er, sel = error_stats(t, series.dphi_rad, series.reading_kg_s, series.flow_true_kg_s,
                              S, settle, series.locked)
        if not np.any(t >= settle):
            notes.append("recording shorter than the settling time: error over all of it")
        dphi_err = series.dphi_rad - S * series.flow_true_kg_s
        e = dphi_err[sel]
        fo = series.rate_hz
        er["dphi_rms_ci95_rad"] = None
        er["dphi_rms_dof"] = None
        if fo and e.size >= 16:
            from vmeter.assessment.intervals import mean_square_dof, rms_interval

            nper = min(e.size, int(8 * fo))
            fe, pe = welch_psd(e, fo, nperseg=nper)
            ce = cumulative_rms(fe, pe)
            arrays["err_f_hz"], arrays["err_cum"] = fe, ce
            er["cumulative_rms_rad_at_hz"] = {f"{x:g}": float(np.interp(x, fe, ce))
                                              for x in (0.5, 1, 2, 5, 10) if x <= fe[-1]}
            k = max(1, 1 + (e.size - nper) // (nper - nper // 2))
            dof = mean_square_dof(fe, pe, e.size / fo, k)
            er["dphi_rms_dof"] = dof
            ci = rms_interval(er["dphi_rms_rad"], dof)
            er["dphi_rms_ci95_rad"] = list(ci)
            er["rms_error_g_h_ci95"] = [c / abs(S) * 3.6e6 for c in ci]
        arrays["t_out_s"], arrays["dphi_err"], arrays["settle_s"] = t, dphi_err, settle
        out["error"] = er
        est = out["estimate"]
        if est is not None and est["sigma_dphi_rad"] and er.get("dphi_rms_dof"):
            from vmeter.assessment.intervals import rms_ratio_interval

            ratio = er["dphi_rms_rad"] / est["sigma_dphi_rad"]
            est["measured_over_estimate"] = ratio
            ci = rms_ratio_interval(ratio, er["dphi_rms_dof"], est["dof"])
            est["measured_over_estimate_ci95"] = list(ci)
            est["agree"] = bool(ci[0] <= 1.0 <= ci[1])
        elif est is not None:
            est["measured_over_estimate"] = None
            est["measured_over_estimate_ci95"] = None
            est["agree"] = None
        # -- sweep: a second pass over the acceleration, on the sweep's axis only
        law = sweep_from_config(rec.config) if recorded_sweep_law else None
        source = "config" if law is not None else "measured"
        law = law or detected
        if out["accel"] is not None and law is not None and series.t_ns.size >= 16:
            sw = _sweep(rec, law, source, series, model, S, settle, delay, window_s)
            if sw is not None:
                out["sweep"] = sweep_dict(sw)
                arrays["sweep"] = sw
    warnings = [w for w in (drive_bad, lock_note) if w is not None]
    for part in (out["accel"], out["estimate"]):
        for w in (part or {}).get("warnings") or []:
            if w not in warnings:
                warnings.append(w)
    out["warnings"] = warnings
    out["_arrays"] = arrays
    return out


def _sweep(rec, law, source, series, model, S, settle, delay, window_s):
    """The Fig 8 estimate: the sweep axis's acceleration streamed through a
    :class:`SweepCollector` against the output-rate series."""
    if series.theta_rad is None:
        return None
    ai = stream_info(rec, "accel")
    t0_a = ai["t0_ns"] * 1e-9
    t_out = series.t_s - t0_a  # on the acceleration's time axis
    f_drive = series.drive_frequency_hz
    if f_drive is None:
        f_drive = transfer.actuation_frequency_hz(model)
    flow = series.flow_true_kg_s
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (2 * series.y_cor / series.y_act - 1j * S * flow
             if series.y_act is not None else None)
    axis = law.axis
    fs_a = ai["rate_hz"]
    t_rel0 = t_out[0] - delay
    coll = SweepCollector(fs_a, int(round(t_rel0 * fs_a)),
                          max(1, int(round(fs_a / (series.rate_hz or fs_a)))),
                          window_s=window_s, f_min_hz=0.5 * law.f_lo_hz, axes=(axis,),
                          t_start_y_s=t_rel0)
    for b in iter_stream(rec, "accel"):
        coll.add_accel(b["a0"])

    def model_of_f(f):
        return np.abs(transfer.transmissibility(model, np.asarray(f, float), axis, True,
                                                f_drive_hz=f_drive))

    return coll.estimate(law, source, t_out_s=t_out, y=series.dphi_rad - S * flow,
                         theta=series.theta_rad, n_out=t_out.size,
                         fs_out_hz=series.rate_hz, f_centre_hz=f_drive, delay_s=delay,
                         t0_s=t0_a, z=z, model_of_f=model_of_f, settle_s=settle - t0_a)


def sweep_dict(sw) -> dict:
    """The JSON form of a sweep estimate, with its deviations from the model over 83–93 Hz."""
    out = sw.as_dict()
    out["f_drive_hz"] = sw.f_centre_hz
    out["max_deviation_db_83_93_hz"] = {
        "lockin": sw.max_abs_error_db(FIT_BAND_HZ, "lockin"),
        "h1": sw.max_abs_error_db(FIT_BAND_HZ, "h1"),
        "rms": sw.max_abs_error_db(FIT_BAND_HZ, "rms"),
        "rms_beyond_1hz_of_f_drive": sw.max_abs_error_db(FIT_BAND_HZ, "rms", exclude_hz=1.0)}
    return out


def table_rows(results: list[dict]) -> tuple[list[list], list[str]]:
    """Table 1 of several analysed recordings: disturbance RMS, measured Δφ RMS and the Eq 16
    estimate (mrad), as (rows, headers)."""
    from pathlib import Path

    headers = ["recording", "axis", "disturbance RMS [m/s2]", "VC class", "measured RMS [mrad]",
               "Eq 16 [mrad]", "measured/Eq16 (95 %)", "agree"]
    rows = []
    for r in results:
        acc, er, est = r.get("accel") or {}, r.get("error") or {}, r.get("estimate") or {}
        ratio = est.get("measured_over_estimate")
        ci = est.get("measured_over_estimate_ci95")
        agree = est.get("agree")
        rows.append([
            Path(r["path"]).name, acc.get("dominant_axis") or "-",
            _g(acc.get("psd_rms_m_s2"), 4), acc.get("vc_class") or "-",
            _g(None if not er else er["dphi_rms_rad"] * 1e3, 4),
            _g(None if not est else est["sigma_dphi_rad"] and est["sigma_dphi_rad"] * 1e3, 4),
            "-" if ratio is None else (f"{ratio:.3g}" + ("" if not ci else
                                                        f" ({ci[0]:.3g}–{ci[1]:.3g})")),
            "-" if agree is None else ("yes" if agree else "no"),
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
        if isinstance(v, (np.integer,)):
            return int(v)
        if isinstance(v, np.bool_):
            return bool(v)
        if callable(getattr(v, "as_dict", None)):  # a finding
            return v.as_dict()
        return v
    return clean(result)


def analyze_many(paths, client, **kw) -> list[dict]:
    """:func:`analyze` of each path as one task on a Dask ``client`` (results in order)."""
    futures = [client.submit(analyze, str(p), pure=False, **kw) for p in paths]
    return client.gather(futures)
