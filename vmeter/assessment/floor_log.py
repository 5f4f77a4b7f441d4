"""One floor log — a recorded casing acceleration — and what it can tell about a design's error.

:class:`FloorLogBuilder` takes the log's samples block by block (any split gives the same
result) and gives one :class:`LogSpectrum` per axis: its Welch PSD (Hann, 50 % overlap, with
each segment's mean removed), its mean (reported as an offset: gravity, sensor offsets), its RMS
*without* the mean, its usable band and what it noticed (clipping).  :func:`assess_design`
turns one axis's spectrum and one design into σ_Δφ (Eq 16 from the recorded PSD), the flow
error and their 95 % intervals — or into ``None`` with the reason, when the log does not cover
the design's error band, is too short, or too coarse to resolve its narrowest mode.
:func:`floor_summary` gives the floor's RMS, offset and VC class.

These are the one path for ``vmeter site``, ``vmeter analyze`` and the site rows of
``vmeter study``: the same recording, axis and design give the same numbers in all three.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dsp.accumulate import StreamingWelch, get_window
from vmeter.assessment.error_band import ErrorBand, error_band
from vmeter.assessment.findings import Finding
from vmeter.assessment.intervals import (
    LEVEL,
    rms_interval,
    welch_sum_dof,
)
from vmeter.frequency import transfer
from vmeter.model.modal import ReducedModel

__all__ = ["LogSpectrum", "FloorLogBuilder", "segment_samples", "assess_design",
           "assess_psd", "floor_summary", "MIN_LOWPASS_PERIODS"]

#: A record must span this many periods of the reading's low-pass cut-off (5 Hz: 1 s).
MIN_LOWPASS_PERIODS = 5.0

#: Welch bins a one-third-octave band must hold for its level to count in the VC class.
VC_BINS_PER_BAND = 1.0

#: A signal is clipped when more than this share of its samples sit at its extreme value.
CLIP_SHARE = 1e-3


@dataclass(frozen=True)
class LogSpectrum:
    """One axis of a floor log, reduced to what the assessment needs.

    Attributes
    ----------
    axis : str
    fs_hz, duration_s : float
        Sample rate and record length (``n_samples / fs_hz``).
    f_hz, psd : ndarray
        One-sided Welch PSD, (m/s²)²/Hz, of ``n_segments`` Hann segments of ``nperseg``
        samples with hop ``hop`` (or one segment of the whole record when it is shorter).
    mean_m_s2, rms_m_s2 : float
        The mean (an offset) and the RMS about it.
    band_hz : (float, float)
        What the log covers: from its bin width to its Nyquist frequency (or a stated
        anti-alias cut-off).
    findings : tuple of Finding
        What the log itself shows (clipping, irregular times, units overridden).
    """

    axis: str
    fs_hz: float
    duration_s: float
    n_samples: int
    f_hz: np.ndarray
    psd: np.ndarray
    n_segments: int
    nperseg: int
    hop: int
    mean_m_s2: float
    rms_m_s2: float
    band_hz: tuple[float, float]
    findings: tuple[Finding, ...] = ()
    window: np.ndarray = field(default=None, repr=False)

    @property
    def resolution_hz(self) -> float:
        """Bin width of the PSD, Hz."""
        return self.fs_hz / self.nperseg


def segment_samples(fs_hz: float, models) -> int:
    """Welch segment length that resolves the error band of every model along every axis
    (a power of two).

    One rule for every axis, so that one axis of a log has the same PSD whichever other axes
    are read with it (``site`` reads one, ``analyze`` all).
    """
    from vmeter.model.modal import AXES

    seg_s = max((error_band(m, ax).segment_s for m in models for ax in AXES), default=4.0)
    # the next power of two: the FFT of a segment of any other length can be many times dearer
    return max(16, 1 << int(math.ceil(math.log2(max(seg_s * fs_hz, 1.0)))))


class FloorLogBuilder:
    """Streaming reduction of a floor log to one :class:`LogSpectrum` per axis.

    Parameters
    ----------
    fs_hz : float
    nperseg : int
        Welch segment (:func:`segment_samples`).
    axes : sequence of str
        The axes of the columns fed to :meth:`update`.
    antialias_hz : float, optional
        A stated anti-alias cut-off: the log's band ends there instead of at Nyquist.
    """

    def __init__(self, fs_hz: float, nperseg: int, axes, antialias_hz: float | None = None):
        self.fs_hz = float(fs_hz)
        self.axes = tuple(axes)
        self.antialias_hz = antialias_hz
        self._welch = StreamingWelch(self.fs_hz, int(nperseg), n_channels=len(self.axes))
        n = len(self.axes)
        self._n = 0
        self._mean = np.zeros(n)
        self._m2 = np.zeros(n)
        self._max = np.full(n, -np.inf)
        self._min = np.full(n, np.inf)
        self._at_max = np.zeros(n, dtype=np.int64)
        self._at_min = np.zeros(n, dtype=np.int64)

    def update(self, a) -> None:
        """Feed the next block, shape ``(n, len(axes))``."""
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            a = a[:, None]
        if a.shape[0] == 0:
            return
        self._welch.update(a.T)
        # Chan et al.'s pairwise update of mean and sum of squares about it
        nb = a.shape[0]
        mb = a.mean(axis=0)
        d0 = a - mb
        m2b = np.einsum("ij,ij->j", d0, d0)
        n = self._n + nb
        d = mb - self._mean
        self._m2 += m2b + d * d * self._n * nb / n
        self._mean += d * nb / n
        self._n = n
        bmax, bmin = a.max(axis=0), a.min(axis=0)
        for arr_ext, cnt, b_ext, op in ((self._max, self._at_max, bmax, np.greater),
                                        (self._min, self._at_min, bmin, np.less)):
            new = op(b_ext, arr_ext)
            same = b_ext == arr_ext
            hits = (a == b_ext).sum(axis=0)
            cnt[new] = hits[new]
            cnt[same] += hits[same]
            arr_ext[new] = b_ext[new]

    @property
    def n_samples(self) -> int:
        """Samples fed so far."""
        return self._n

    def finish(self, findings_by_axis: dict | None = None) -> dict[str, LogSpectrum]:
        """One :class:`LogSpectrum` per axis (needs at least 2 samples)."""
        if self._n < 2:
            raise ValueError("a floor log needs at least 2 samples")
        f, p = self._welch.psd()
        p = np.atleast_2d(p)
        nperseg = self._welch.nperseg if self._n >= self._welch.nperseg else self._n
        hop = nperseg - nperseg // 2
        k = max(1, self._welch.segments)
        win = get_window("hann", nperseg)
        top = 0.5 * self.fs_hz if self.antialias_hz is None else min(0.5 * self.fs_hz,
                                                                      self.antialias_hz)
        out = {}
        for i, ax in enumerate(self.axes):
            found = list((findings_by_axis or {}).get(ax, ()))
            rng = self._max[i] - self._min[i]
            for cnt, where in ((self._at_max[i], "top"), (self._at_min[i], "bottom")):
                if rng > 0 and cnt > max(3, CLIP_SHARE * self._n):
                    found.append(Finding(
                        "clipped_input",
                        f"{ax}: {int(cnt)} samples ({100 * cnt / self._n:.2g} %) sit at its "
                        f"{where} value ({self._max[i] if where == 'top' else self._min[i]:.6g}"
                        " m/s²): clipped at its range; the PSD and σ_Δφ read low"))
            out[ax] = LogSpectrum(
                axis=ax, fs_hz=self.fs_hz, duration_s=self._n / self.fs_hz, n_samples=self._n,
                f_hz=f, psd=np.asarray(p[i], dtype=float), n_segments=k, nperseg=nperseg,
                hop=hop, mean_m_s2=float(self._mean[i]),
                rms_m_s2=float(math.sqrt(max(self._m2[i], 0.0) / self._n)),
                band_hz=(self.fs_hz / nperseg, float(top)), findings=tuple(found), window=win)
        return out


def _checks(spec: LogSpectrum, band: ErrorBand, model: ReducedModel) -> list[Finding]:
    """Why this log cannot give σ_Δφ for this design (empty: it can)."""
    out = []
    e = model.design.electronics
    lo, hi = spec.band_hz
    if band.f_hi_hz > hi or band.f_lo_hz < 0.5 * lo:
        what = (f"Nyquist frequency, at {spec.fs_hz:g} Hz sampling" if hi >= 0.5 * spec.fs_hz
                else "stated anti-alias cut-off")
        out.append(Finding(
            "bandwidth",
            f"{spec.axis}: the log covers {lo:.3g}–{hi:.4g} Hz (its {what}), but the error of "
            f"{model.design.name} comes from {band.text()} ({100 * 0.99:.0f} % of Eq 16 for a "
            f"flat floor): the log lacks {max(band.f_lo_hz, hi):.4g}–{band.f_hi_hz:.4g} Hz"
            if band.f_hi_hz > hi else
            f"{spec.axis}: the log's bins ({lo:.3g} Hz) start above the error band "
            f"{band.text()}", ("sigma_dphi",)))
    t_min = MIN_LOWPASS_PERIODS / e.lpf_cutoff_hz
    if spec.duration_s < t_min:
        out.append(Finding(
            "record_too_short",
            f"{spec.axis}: {spec.duration_s:.3g} s of record; the reading's "
            f"{e.lpf_cutoff_hz:g} Hz low-pass needs at least {t_min:.3g} s "
            f"({band.segment_s:.3g} s to resolve the error band)", ("sigma_dphi",)))
    elif spec.resolution_hz > band.resolution_hz * (1 + 1e-9):
        mode = (f"the {band.resolution_hz:.2g} Hz wide mode at {band.narrowest_mode_hz:.1f} Hz"
                if band.narrowest_mode_hz is not None else
                f"the {band.resolution_hz:.2g} Hz low-pass")
        out.append(Finding(
            "resolution",
            f"{spec.axis}: {spec.duration_s:.3g} s of record gives {spec.resolution_hz:.3g} Hz "
            f"bins; resolving {mode} needs ≥ {band.segment_s:.3g} s", ("sigma_dphi",)))
    return out


def assess_design(spec: LogSpectrum, model: ReducedModel, *, sensitivity_rad_s_kg=None,
                  label: str | None = None, level: float = LEVEL) -> dict:
    """σ_Δφ (Eq 16 from the log's PSD), the flow error and their intervals for one design.

    Returns
    -------
    dict
        ``design``, ``sensitivity_rad_s_kg``, ``error_band_hz``, ``sigma_dphi_rad`` and
        ``sigma_dphi_ci95_rad``, ``flow_error_kg_s``/``flow_error_g_h`` and their ``_ci95``,
        ``dof`` (of σ²), ``cumulative`` (σ_Δφ(f) at the PSD's frequencies, for plots),
        ``cumulative_grid`` (``(grid_hz, σ_Δφ)`` on Eq 16's fine grid) and ``warnings`` (list of :class:`Finding`).  A figure the log cannot support is None.
    """
    band = error_band(model, spec.axis)
    s = float(sensitivity_rad_s_kg) if sensitivity_rad_s_kg else float(
        transfer.sensitivity(model))
    findings = list(spec.findings) + _checks(spec, band, model)
    out = {"design": label or model.design.name, "axis": spec.axis,
           "sensitivity_rad_s_kg": s, "error_band_hz": [band.f_lo_hz, band.f_hi_hz],
           "sigma_dphi_rad": None, "sigma_dphi_ci95_rad": None, "flow_error_kg_s": None,
           "flow_error_kg_s_ci95": None, "flow_error_g_h": None, "flow_error_g_h_ci95": None,
           "dof": None, "cumulative": None, "cumulative_grid": None, "warnings": findings}
    if any("sigma_dphi" in f.blocks for f in findings):
        return out
    w = transfer.eq16_bin_weights(model, spec.f_hz, spec.axis)
    s2 = float(np.dot(w, spec.psd))
    sig = math.sqrt(max(s2, 0.0))
    dof = welch_sum_dof(w, spec.psd, spec.n_segments, spec.window, spec.hop)
    lo, hi = rms_interval(sig, dof, level)
    out.update(sigma_dphi_rad=sig, sigma_dphi_ci95_rad=[lo, hi], dof=dof,
               flow_error_kg_s=sig / s, flow_error_kg_s_ci95=sorted([lo / s, hi / s]),
               flow_error_g_h=sig / s * 3.6e6,
               flow_error_g_h_ci95=sorted([lo / s * 3.6e6, hi / s * 3.6e6]))
    out.update(_cumulative(model, spec.f_hz, spec.psd, spec.axis))
    return out


def _cumulative(model, f, p, axis) -> dict:
    """σ_Δφ(f) on Eq 16's fine grid (``cumulative_grid``) and at the PSD's points."""
    grid, cum = transfer.cumulative_sigma_dphi_on_grid(model, f, p, axis)
    return {"cumulative_grid": (grid, cum), "cumulative": cum[np.searchsorted(grid, f)]}


def assess_psd(f_hz, psd, axis: str, model: ReducedModel, *, sensitivity_rad_s_kg=None,
               label: str | None = None, source: str = "the PSD") -> dict:
    """As :func:`assess_design` for a PSD given as numbers (a CSV file, a criterion curve).

    Such a PSD is taken as exact: no interval (it carries no record length); its band is
    its frequency range.
    """
    f = np.asarray(f_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    band = error_band(model, axis)
    s = float(sensitivity_rad_s_kg) if sensitivity_rad_s_kg else float(
        transfer.sensitivity(model))
    out = {"design": label or model.design.name, "axis": axis, "sensitivity_rad_s_kg": s,
           "error_band_hz": [band.f_lo_hz, band.f_hi_hz], "sigma_dphi_rad": None,
           "sigma_dphi_ci95_rad": None, "flow_error_kg_s": None, "flow_error_kg_s_ci95": None,
           "flow_error_g_h": None, "flow_error_g_h_ci95": None, "dof": None,
           "cumulative": None, "cumulative_grid": None, "warnings": []}
    if f[0] > band.f_lo_hz or f[-1] < band.f_hi_hz:
        out["warnings"].append(Finding(
            "bandwidth",
            f"{source} covers {f[0]:.4g}–{f[-1]:.4g} Hz, but the error of "
            f"{model.design.name} comes from {band.text()} (99 % of Eq 16 for a flat floor)",
            ("sigma_dphi",)))
        return out
    out.update(_cumulative(model, f, p, axis))
    sig = float(out["cumulative"][-1])
    out.update(sigma_dphi_rad=sig, flow_error_kg_s=sig / s, flow_error_g_h=sig / s * 3.6e6)
    return out


def floor_summary(spec: LogSpectrum) -> dict:
    """The floor along one axis: RMS about the mean, the mean, its PSD's RMS and VC class.

    The VC class uses only the whole one-third-octave bands of 1–80 Hz that the log covers;
    a log that ends below 80 Hz gets a ``bandwidth`` warning on its class.
    """
    from vmeter.errors import InputDataError
    from vmeter.floor import classify_psd

    out = {"axis": spec.axis, "rms_m_s2": spec.rms_m_s2, "mean_m_s2": spec.mean_m_s2,
           "rms_ci95_m_s2": None, "vc_class": None, "vc_margin": None, "warnings": []}
    f, p = spec.f_hz, spec.psd
    psd_rms = float(math.sqrt(max(np.trapezoid(p, f), 0.0)))
    out["psd_rms_m_s2"] = psd_rms
    from vmeter.assessment.intervals import mean_square_dof

    dof = mean_square_dof(f, p, spec.duration_s, spec.n_segments)
    if math.isfinite(dof):
        out["rms_ci95_m_s2"] = list(rms_interval(spec.rms_m_s2, dof))
    if spec.band_hz[1] < 80.0:
        out["warnings"].append(Finding(
            "bandwidth", f"{spec.axis}: the VC class uses the bands up to "
            f"{spec.band_hz[1]:.4g} Hz only (the criteria span 1–80 Hz)"))
    # a one-third-octave band (0.23·f_c wide) counts when it holds at least one Welch bin
    f_lo = max(1.0, VC_BINS_PER_BAND * spec.resolution_hz / 0.2316)
    if f_lo >= 80.0:
        out["warnings"].append(Finding(
            "record_too_short", f"{spec.axis}: {spec.duration_s:.3g} s of record "
            f"({spec.resolution_hz:.3g} Hz bins) resolves no one-third-octave band of 1–80 Hz",
            ("vc_class",)))
        return out
    if f_lo > 1.0:
        out["warnings"].append(Finding(
            "resolution", f"{spec.axis}: the VC class uses the bands from {f_lo:.3g} Hz up "
            f"only ({spec.duration_s:.3g} s of record resolves none below)"))
    try:
        vc, margin = classify_psd(f, p, f_lo_hz=f_lo)
        out["vc_class"] = vc
        out["vc_margin"] = margin if math.isfinite(margin) else None
    except InputDataError as exc:
        out["warnings"].append(Finding("bandwidth", f"{spec.axis}: no VC class: {exc}",
                                       ("vc_class",)))
    return out
