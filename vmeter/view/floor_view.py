"""What an imported log shows besides its samples: a floor log's figures and plots, and a real
meter's output demodulated offline.

The caller computes (``vmeter.app.recording_model_view``: the one floor-log assessment of
:mod:`vmeter.assessment.floor_log`, the offline demodulation of :mod:`vmeter.offline`); the
classes here carry the results and :func:`log_floor` draws them in the layout of
:func:`vmeter.view.layout.floor_blueprint`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from vmeter.assessment.findings import Finding
from vmeter.assessment.floor_log import LogSpectrum
from vmeter.view import layout as L

__all__ = ["FloorReport", "ModelView", "OutputStreams", "log_floor", "log_findings"]

#: Colours of the recorded axes (the same as the simulated run's casing panel).
AXIS_COLORS = {"ax": (31, 119, 180), "ay": (255, 127, 14), "az": (44, 160, 44),
               "rx": (214, 39, 40), "ry": (148, 103, 189), "rz": (140, 86, 75)}
_COLOR_NAMES = {"ax": "blue", "ay": "orange", "az": "green", "rx": "red", "ry": "purple",
                "rz": "brown"}
_CURVE_GREY = (150, 150, 150)
#: The cumulative plot leaves out an axis whose σ_Δφ is below this share of the largest.
NEGLIGIBLE_SHARE = 1e-3


@dataclass(frozen=True)
class FloorReport:
    """One floor log through the one assessment, per recorded axis.

    Attributes
    ----------
    design : str
        The design whose σ_Δφ is assessed.
    source : str
        What the log is (file name and format), for the summary's first line.
    spectra : dict of str to LogSpectrum
        Per axis (:func:`vmeter.io.casing_log.read_floor_log`).
    summaries : dict of str to dict
        Per axis, :func:`vmeter.assessment.floor_log.floor_summary`.
    assessments : dict of str to dict
        Per axis, :func:`vmeter.assessment.floor_log.assess_design` (``cumulative_grid``
        kept for the plot).
    """

    design: str
    source: str
    spectra: dict[str, LogSpectrum]
    summaries: dict[str, dict]
    assessments: dict[str, dict]

    @property
    def axes(self) -> tuple[str, ...]:
        """The recorded axes, in the order of :data:`vmeter.instrument.block.AXES`."""
        return tuple(a for a in L.AXES if a in self.spectra)

    @property
    def means_m_s2(self) -> dict[str, float]:
        """Each axis's mean (an offset: gravity, the sensor's zero)."""
        return {a: self.spectra[a].mean_m_s2 for a in self.axes}

    def findings(self) -> list[Finding]:
        """Every finding of the floor and of the design, each code/message pair once."""
        out, seen = [], set()
        for a in self.axes:
            for f in list(self.summaries[a]["warnings"]) + list(self.assessments[a]["warnings"]):
                if (f.code, f.message) not in seen:
                    seen.add((f.code, f.message))
                    out.append(f)
        return out

    def main_axis(self) -> str:
        """The axis that carries the largest σ_Δφ (the first axis when none has one)."""
        sig = {a: self.assessments[a]["sigma_dphi_rad"] for a in self.axes}
        known = [a for a in self.axes if sig[a] is not None]
        return max(known, key=lambda a: sig[a]) if known else self.axes[0]

    def has_sigma(self) -> bool:
        """Whether some axis has a σ_Δφ (else the cumulative plot is left out)."""
        return any(self.assessments[a]["sigma_dphi_rad"] is not None for a in self.axes)


@dataclass(frozen=True)
class OutputStreams:
    """A real meter's output at the output rate, demodulated offline (or as recorded).

    Arrays of one length; ``y_act``, ``y_cor`` (complex phasors, m) and ``flow_true_kg_s``
    may be None when not known.
    """

    t_ns: np.ndarray
    dphi_rad: np.ndarray
    flow_reading_kg_s: np.ndarray
    y_act: np.ndarray | None = None
    y_cor: np.ndarray | None = None
    flow_true_kg_s: np.ndarray | None = None


@dataclass(frozen=True)
class ModelView:
    """What a view shows of a recording beyond its streams (``model_view(recording)``).

    Attributes
    ----------
    geometry : TubeGeometry or None
        The tube, for a simulated run's 3D view.
    curves : dict
        Keyword arguments of :meth:`vmeter.view.ViewSink.log_model` (the model's spectra).
    notes : tuple of str
        What could not be shown, and why (printed as warnings).
    floor : FloorReport, optional
        An imported log's casing acceleration through the floor-log assessment (its means
        are what the acceleration is shown about).
    output : OutputStreams, optional
        A real meter's log demodulated offline.
    findings : tuple of Finding
        Warnings about the meter's signals (an implausible drive), shown with the log.
    """

    geometry: object = None
    curves: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    floor: FloorReport | None = None
    output: OutputStreams | None = None
    findings: tuple[Finding, ...] = ()


def _num(x, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}g}"


def _with_ci(value, ci, scale: float = 1.0, unit: str = "", digits: int = 3) -> str:
    """``3.78 mrad (3.61–3.95, 95 %)``, or the value alone without an interval."""
    text = f"{value * scale:.{digits}g}{' ' + unit if unit else ''}"
    if ci is not None and all(c is not None for c in ci):
        text += f" ({ci[0] * scale:.{digits}g}–{ci[1] * scale:.{digits}g}, 95 %)"
    return text


def _reason(findings) -> str:
    for f in findings:
        if "sigma_dphi" in f.blocks:
            return f"{f.code}"
    return "—"


def summary_markdown(report: FloorReport) -> str:
    """The floor's figures as two markdown tables, one row per recorded axis: the floor (its
    offset, RMS and VC class) and the design (its error band, σ_Δφ and flow error)."""
    first = next(iter(report.spectra.values()))
    unit = {a: "rad/s²" if a.startswith("r") else "m/s²" for a in report.axes}
    floor = [f"**{report.source}**: {first.duration_s:.4g} s at {first.fs_hz:.6g} Hz", "",
             "| axis | mean (offset) | RMS about the mean | VC class |", "|---|---|---|---|"]
    design = ["", f"**{report.design}** on this floor:", "",
              "| axis | error band | σ_Δφ (Eq 16) | flow error RMS |", "|---|---|---|---|"]
    for a in report.axes:
        s, d = report.summaries[a], report.assessments[a]
        vc = ("cannot be told" if s["vc_class"] is None else s["vc_class"]
              + ("" if s["vc_margin"] is None else f" (margin {s['vc_margin']:.3g}×)"))
        floor.append(f"| {a} | {s['mean_m_s2']:.4g} {unit[a]} | "
                     f"{_with_ci(s['rms_m_s2'], s['rms_ci95_m_s2'], 1.0, unit[a])} | {vc} |")
        if d["sigma_dphi_rad"] is None:
            sig = err = f"cannot be told from this log ({_reason(d['warnings'])})"
        else:
            sig = _with_ci(d["sigma_dphi_rad"], d["sigma_dphi_ci95_rad"], 1e3, "mrad", 4)
            err = _with_ci(d["flow_error_g_h"], d["flow_error_g_h_ci95"], 1.0, "g/h", 4)
        lo, hi = d["error_band_hz"]
        design.append(f"| {a} | {lo:.1f}–{hi:.1f} Hz | {sig} | {err} |")
    note = ["", "The acceleration is shown about its mean, the offset above (gravity, the "
            "sensor's zero). The error band holds 99 % of the design's Eq 16 integral for a "
            "flat floor along that axis."]
    return "\n".join(floor + design + note)


def _values(summary: dict, assessment: dict) -> dict:
    """The figures of one axis as named numbers (NaN where a figure cannot be told)."""
    def pair(v):
        return [math.nan, math.nan] if v is None else [float(v[0]), float(v[1])]

    def one(v):
        return math.nan if v is None else float(v)

    return {
        "mean_m_s2": [one(summary["mean_m_s2"])], "rms_m_s2": [one(summary["rms_m_s2"])],
        "rms_ci95_m_s2": pair(summary["rms_ci95_m_s2"]),
        "vc_margin": [one(summary["vc_margin"])],
        "sigma_dphi_rad": [one(assessment["sigma_dphi_rad"])],
        "sigma_dphi_ci95_rad": pair(assessment["sigma_dphi_ci95_rad"]),
        "flow_error_g_h": [one(assessment["flow_error_g_h"])],
        "flow_error_g_h_ci95": pair(assessment["flow_error_g_h_ci95"]),
        "error_band_hz": pair(assessment["error_band_hz"]),
    }


def log_findings(rec: rr.RecordingStream, path: str, findings, t_ns: int = 0) -> None:
    """One ``code: message`` text-log line per finding under ``path``, at ``t_ns``."""
    if not findings:
        return
    rec.set_time(L.TIMELINE, duration=np.timedelta64(int(t_ns), "ns"))
    for f in findings:
        rec.log(path, rr.TextLog(f"{f.code}: {f.message}", level="WARN"))


def log_floor(rec: rr.RecordingStream, report: FloorReport, t0_ns: int = 0) -> None:
    """Draw a floor log's figures: the summary, the numbers, the warnings and the two plots.

    The PSD plot holds each recorded axis's Welch PSD over vmeter.floor's criterion curves
    (as acceleration PSDs, band-flat) and marks the design's error band; the cumulative plot
    holds σ_Δφ(f) (Eq 16 from the recorded PSD, on its fine grid) for each axis that has one
    (not below :data:`NEGLIGIBLE_SHARE` of the largest), with its 95 % interval as a bar at
    the end.
    """
    from vmeter.floor import CURVES, floor_curve
    from vmeter.view.plot2d import log_plot

    rec.log(L.FLOOR_SUMMARY, rr.TextDocument(summary_markdown(report),
                                             media_type=rr.MediaType.MARKDOWN), static=True)
    for a in report.axes:
        rec.log(L.floor_values_path(a),
                rr.AnyValues(**_values(report.summaries[a], report.assessments[a])), static=True)
    log_findings(rec, L.FLOOR_WARNINGS, report.findings(), t0_ns)
    if not report.findings():  # (a warnings panel with nothing in it would look broken)
        rec.set_time(L.TIMELINE, duration=np.timedelta64(int(t0_ns), "ns"))
        rec.log(L.FLOOR_WARNINGS, rr.TextLog("no warnings: the log supports every figure",
                                             level="INFO"))
    trans = [a for a in report.axes if not a.startswith("r")]
    shown = trans or list(report.axes)  # (rotations only: their PSDs without the VC curves)
    curves = []
    f_hi = 0.0
    for a in shown:
        sp = report.spectra[a]
        ok = sp.f_hz > 0
        curves.append((a, sp.f_hz[ok], sp.psd[ok], AXIS_COLORS[a], 0.45, "none"))
        f_hi = max(f_hi, float(sp.f_hz[-1]))
    f_lo = min(float(report.spectra[a].f_hz[1]) for a in shown)
    if trans:
        for name in CURVES:  # (named at their low end, clear of the measured PSD's middle)
            f, p = floor_curve(name, f_min_hz=max(1.0, f_lo), f_max_hz=min(1000.0, f_hi))
            keep = p > 0
            if np.count_nonzero(keep) >= 2:
                curves.append((name, f[keep], p[keep], _CURVE_GREY, 0.15, "start"))
    main = report.main_axis()
    band = report.assessments[main]["error_band_hz"]
    unit = "(m/s²)²/Hz" if trans else "(rad/s²)²/Hz"
    log_plot(rec, L.FLOOR_PSD, curves, y_scale="db", power=True,
             title=f"PSD of {', '.join(f'{a} ({_COLOR_NAMES[a]})' for a in shown)} "
                   f"[dB re 1 {unit}]; grey: VC criteria",
             marks=[(band[0], f"error band ({main})", (214, 39, 40)),
                    (band[1], "", (214, 39, 40))])
    cum = []
    bars = []
    top = max((report.assessments[a]["sigma_dphi_rad"] or 0.0) for a in report.axes)
    for a in report.axes:
        d = report.assessments[a]
        if d["sigma_dphi_rad"] is None or d["sigma_dphi_rad"] < NEGLIGIBLE_SHARE * top:
            continue  # (an axis the design hardly feels: its figure is in the summary)
        grid, sig = d["cumulative_grid"]
        ok = grid > 0
        lo, hi = d["sigma_dphi_ci95_rad"]
        cum.append((a, grid[ok], sig[ok] * L.MRAD_PER_RAD, AXIS_COLORS[a], 0.45, "none"))
        bars.append((float(grid[ok][-1]), lo * L.MRAD_PER_RAD, hi * L.MRAD_PER_RAD,
                     AXIS_COLORS[a],
                     f"{a}: " + _with_ci(d["sigma_dphi_rad"], (lo, hi), 1e3, "mrad", 3)))
    if cum:
        log_plot(rec, L.FLOOR_CUM, cum, y_scale="linear",
                 title=f"σ_Δφ up to f (Eq 16), {report.design} [mrad]", bars=bars,
                 y_min=0.0)
