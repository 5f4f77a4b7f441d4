"""Entity paths, display units and the default blueprint: the one place that knows them.

Times go on one integer-nanosecond duration timeline, :data:`TIMELINE`.  Values are shown in
units a person reads (µm, mrad, g/h, µN·m); the conversion factors are here so that tests can
check the logged values against the blocks exactly.
"""

from __future__ import annotations

import math

import numpy as np
import rerun.blueprint as rrb

from vmeter.instrument.block import AXES

TIMELINE = "time"

# --- entity paths -------------------------------------------------------------------------
RAW_S1 = "raw/s1"
RAW_S2 = "raw/s2"
Y_ACT = "demod/y_act"            # re, im, µm
Y_COR = "demod/y_cor"            # re, im, µm
DRIVE_FREQ = "drive/freq"        # Hz
DRIVE_GAIN = "drive/gain"        # µN·m
DRIVE_LOCK = "drive/locked"      # 0 / 1
DENSITY = "density/reading"      # kg/m³, from the drive frequency
DPHI = "reading/dphi"            # mrad
FLOW_READING = "flow/reading"    # g/h
FLOW_TRUE = "flow/true"          # g/h, at the output instants
CASING = "casing/a0"             # 6 axes, SI
EVENTS = "events"
TUBE = "tube"                    # 3D: tube/<part>/{rest,line,markers}
TUBE_PARTS = ("total", "coriolis")
SPECTRA = "spectra"
TRANSMISSIBILITY = "spectra/transmissibility"
PSD = "spectra/psd"
CUM_RMS = "spectra/cum_rms"
COMPENSATION = "compensation"
COMP_Y_COR = "compensation/y_cor"        # measured (s1 + s2)/2, µm, full rate
COMP_RESIDUAL = "compensation/residual"  # y_cor after compensation, µm, full rate
#: An imported log's casing acceleration about its mean, one entity per recorded axis (SI);
#: the means (gravity, offsets) are stated in the series' names and in :data:`FLOOR_SUMMARY`.
CASING_ABOUT_MEAN = "casing/about_mean"
FLOOR = "floor"
FLOOR_SUMMARY = "floor/summary"          # markdown: offsets, RMS, VC class, σΔφ, flow error
FLOOR_VALUES = "floor/values"            # floor/values/<axis>: the same figures as numbers
FLOOR_WARNINGS = "floor/warnings"        # one TextLog per finding, "code: message"
FLOOR_PSD = "floor/psd"                  # 2D plot: PSD per axis over the VC curves
FLOOR_CUM = "floor/cum_sigma_dphi"       # 2D plot: σ_Δφ(f) per axis and its 95 % interval

# --- display units ------------------------------------------------------------------------
UM_PER_M = 1e6
MRAD_PER_RAD = 1e3
G_H_PER_KG_S = 3.6e6
UNM_PER_NM = 1e6

#: Raw-signal window shown by the raw panel, seconds before the time cursor.
RAW_WINDOW_S = 0.1
#: Drive amplitude |y_act| assumed for the raw panel's y range until the model says otherwise
#: (the shipped design's, 70 µm).
DEFAULT_RAW_AMPLITUDE_M = 70e-6
#: Raw panel y range = ± this × the drive amplitude (s1 ≈ −s2 ≈ y_act, Eq 8-9).
RAW_RANGE_FACTOR = 1.3
#: Column and row shares of the layout (tests locate the panels on a screenshot with them).
COLUMN_SHARES = (1.0, 1.0, 1.0)
SIGNAL_ROW_SHARES = (1.0, 1.0, 1.0)
#: The drive row of the signal column: frequency, gain, lock, density.
DRIVE_ROW_SHARES = (1.0, 1.0, 1.0, 1.0)
READING_ROW_SHARES = (3.0, 3.0, 3.0, 1.0)
#: The same with the compensation panel (``--compensate``) below the casing acceleration.
READING_ROW_SHARES_COMP = (3.0, 3.0, 3.0, 3.0, 1.0)
MODEL_ROW_SHARES = (1.0, 1.0, 1.0)
#: Box the 2D spectral plots are drawn into (plot units).
PLOT_W = 100.0
PLOT_H = 60.0


def casing_axis_path(axis: str) -> str:
    """Entity path of one recorded axis of an imported log's acceleration about its mean."""
    return f"{CASING_ABOUT_MEAN}/{axis}"


def floor_values_path(axis: str) -> str:
    """Entity path of one axis's floor figures as numbers (:data:`FLOOR_VALUES`)."""
    return f"{FLOOR_VALUES}/{axis}"


def tube_path(part: str, what: str) -> str:
    """Entity path of one part of one drawn tube."""
    return f"{TUBE}/{part}/{what}"


def raw_range_um(amplitude_m: float | None = None) -> tuple[float, float]:
    """The raw panel's fixed y range, µm: ± ``RAW_RANGE_FACTOR`` × the drive amplitude, rounded
    up to a multiple of 10 µm.

    A fixed range, because a live viewer that opens before the first samples arrive fixes an
    auto range at ±1 and then draws the ±70 µm sine as vertical lines.
    """
    a = DEFAULT_RAW_AMPLITUDE_M if amplitude_m is None or not amplitude_m > 0 else amplitude_m
    top = 10.0 * math.ceil(RAW_RANGE_FACTOR * a * UM_PER_M / 10.0)
    return (-top, top)


#: Vertical field of view of Rerun's 3D camera (degrees) and the margin around the tubes.
_EYE_FOV_Y_DEG = 55.0
_EYE_MARGIN = 1.7


def tube_offsets(nodes_m) -> dict[str, np.ndarray]:
    """Where each drawn tube (``TUBE_PARTS``) sits: the second one beside the first, along x."""
    nodes = np.asarray(nodes_m, dtype=float)
    width = float(np.ptp(nodes[:, 0]))
    shift = 1.4 * (width if width > 0 else float(np.max(np.ptp(nodes, axis=0))))
    return {"total": np.zeros(3), "coriolis": np.array([shift, 0.0, 0.0])}


def tube_eye(nodes_m, aspect: float = 1.6) -> rrb.EyeControls3D:
    """A camera that sees both drawn tubes whole, from the front.

    The window lies in the x–z plane (z up): the eye looks along +y at the middle of the two
    tubes from far enough that their width (at the panel's ``aspect``) and height fit the
    field of view with a margin.
    """
    nodes = np.asarray(nodes_m, dtype=float)
    pts = np.vstack([nodes + off for off in tube_offsets(nodes).values()])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * max(float(hi[0] - lo[0]) / aspect, float(hi[2] - lo[2]), 1e-6)
    dist = _EYE_MARGIN * half / math.tan(math.radians(_EYE_FOV_Y_DEG) / 2.0)
    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital,
                             position=(float(centre[0]), float(centre[1] - dist), float(centre[2])),
                             look_target=tuple(float(c) for c in centre), eye_up=(0.0, 0.0, 1.0))


def default_blueprint(raw_amplitude_m: float | None = None, tube_nodes_m=None,
                      compensation: bool = False) -> rrb.Blueprint:
    """The vmeter layout: time series left and middle, tube and spectra right.

    Parameters
    ----------
    raw_amplitude_m : float, optional
        The drive amplitude |y_act| that sets the raw panel's y range (see :func:`raw_range_um`).
    tube_nodes_m : array_like, shape (N, 3), optional
        The tube at rest: frames the 3D view on it, from the front (:func:`tube_eye`).
    compensation : bool
        Add the vibration-compensation panel (y_cor before and after, recent samples).
    """
    recent = rrb.VisibleTimeRange(
        TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-RAW_WINDOW_S),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    plot_bounds = rrb.VisualBounds2D(x_range=[-14.0, PLOT_W + 5.0],
                                     y_range=[-11.0, PLOT_H + 8.0])

    def ts(origin, name, **kw):
        return rrb.TimeSeriesView(origin=origin, name=name, **kw)

    col_signals = rrb.Vertical(
        ts("raw", "Sensors s1, s2 [µm] (recent)", time_ranges=recent,
           axis_y=rrb.ScalarAxis(range=raw_range_um(raw_amplitude_m), zoom_lock=False)),
        ts("demod", "Demodulated y_act, y_cor [µm]"),
        rrb.Horizontal(
            ts(DRIVE_FREQ, "Drive frequency [Hz]"),
            ts(DRIVE_GAIN, "Drive gain [µN·m]"),
            ts(DRIVE_LOCK, "Lock"),
            ts("density", "Density [kg/m³]"),
            column_shares=list(DRIVE_ROW_SHARES),
        ),
        row_shares=list(SIGNAL_ROW_SHARES),
    )
    reading = [ts(DPHI, "Δφ [mrad]"), ts("flow", "Flow reading vs true [g/h]"),
               ts(CASING, "Casing acceleration a0 [m/s², rad/s²]")]
    if compensation:
        reading.append(ts(COMPENSATION, "Compensation: y_cor measured | residual [µm] (recent)",
                          time_ranges=recent))
    col_reading = rrb.Vertical(
        *reading,
        rrb.TextLogView(origin=EVENTS, name="Events"),
        row_shares=list(READING_ROW_SHARES_COMP if compensation else READING_ROW_SHARES),
    )
    col_model = rrb.Vertical(
        rrb.Spatial3DView(origin=TUBE, name="Tube (exaggerated): total | without drive mode",
                          eye_controls=None if tube_nodes_m is None else tube_eye(tube_nodes_m)),
        rrb.Spatial2DView(origin=TRANSMISSIBILITY, name="Transmissibility |T_Δφ,a0|(f) (Eq 14)",
                          visual_bounds=plot_bounds),
        rrb.Horizontal(
            rrb.Spatial2DView(origin=PSD, name="Disturbance PSD", visual_bounds=plot_bounds),
            rrb.Spatial2DView(origin=CUM_RMS, name="Cumulative RMS of Δφ",
                              visual_bounds=plot_bounds),
        ),
        row_shares=list(MODEL_ROW_SHARES),
    )
    return rrb.Blueprint(
        rrb.Horizontal(col_signals, col_reading, col_model, column_shares=list(COLUMN_SHARES)),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
        auto_views=False,
    )


#: Panels of a real meter's log (:func:`meter_log_blueprint`), each named by the entity it shows.
METER_LOG_PANELS = ("raw", "demod", DPHI, "flow", CASING_ABOUT_MEAN, EVENTS, TRANSMISSIBILITY,
                    PSD, CUM_RMS)


def _blueprint(root) -> rrb.Blueprint:
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"), rrb.TimePanel(state="collapsed"),
                         auto_views=False)


def _column(views, shares):
    """A column of the panels that are there (None: left out), or None when none is."""
    kept = [(v, s) for v, s in zip(views, shares, strict=True) if v is not None]
    if not kept:
        return None
    if len(kept) == 1:
        return kept[0][0]
    return rrb.Vertical(*(v for v, _ in kept), row_shares=[s for _, s in kept])


def meter_log_blueprint(panels, raw_amplitude_m: float | None = None) -> rrb.Blueprint:
    """The layout of a real meter's log: only the panels it can fill.

    Parameters
    ----------
    panels : collection of str
        The names in :data:`METER_LOG_PANELS` that have data: ``"raw"`` (s1, s2),
        ``"demod"`` (y_act, y_cor), :data:`DPHI`, ``"flow"`` (reading, true flow),
        :data:`CASING_ABOUT_MEAN`, :data:`EVENTS`, and the model's :data:`TRANSMISSIBILITY`,
        :data:`PSD` and :data:`CUM_RMS`.
    raw_amplitude_m : float, optional
        Sets the raw panel's y range (:func:`raw_range_um`).
    """
    have = set(panels)
    unknown = have - set(METER_LOG_PANELS)
    if unknown:
        raise ValueError(f"unknown panels {sorted(unknown)}")
    recent = rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-RAW_WINDOW_S),
        end=rrb.TimeRangeBoundary.cursor_relative())
    bounds = rrb.VisualBounds2D(x_range=[-14.0, PLOT_W + 5.0], y_range=[-11.0, PLOT_H + 8.0])

    def pick(name, view):
        return view if name in have else None

    cols = [
        _column([pick("raw", rrb.TimeSeriesView(
                    origin="raw", name="Sensors s1, s2 [µm] (recent)", time_ranges=recent,
                    axis_y=rrb.ScalarAxis(range=raw_range_um(raw_amplitude_m),
                                          zoom_lock=False))),
                 pick("demod", rrb.TimeSeriesView(
                     origin="demod", name="Demodulated offline: y_act, y_cor [µm]"))],
                [1.0, 1.0]),
        _column([pick(DPHI, rrb.TimeSeriesView(origin=DPHI, name="Δφ [mrad]")),
                 pick("flow", rrb.TimeSeriesView(origin="flow", name="Flow reading [g/h]")),
                 pick(CASING_ABOUT_MEAN, rrb.TimeSeriesView(
                     origin=CASING_ABOUT_MEAN,
                     name="Casing acceleration about its mean [m/s², rad/s²]")),
                 pick(EVENTS, rrb.TextLogView(origin=EVENTS, name="Warnings"))],
                [3.0, 3.0, 3.0, 1.0]),
        _column([pick(TRANSMISSIBILITY, rrb.Spatial2DView(
                    origin=TRANSMISSIBILITY, name="Transmissibility |T_Δφ,a0|(f) (Eq 14)",
                    visual_bounds=bounds)),
                 pick(PSD, rrb.Spatial2DView(origin=PSD, name="Disturbance PSD",
                                             visual_bounds=bounds)),
                 pick(CUM_RMS, rrb.Spatial2DView(origin=CUM_RMS, name="Cumulative RMS of Δφ",
                                                 visual_bounds=bounds))],
                [1.0, 1.0, 1.0]),
    ]
    cols = [c for c in cols if c is not None]
    if not cols:
        raise ValueError("a meter's log with nothing to show")
    return _blueprint(cols[0] if len(cols) == 1 else rrb.Horizontal(*cols))


#: Column and row shares of the floor layout (tests locate its panels on a screenshot).
FLOOR_COLUMN_SHARES = (1.0, 1.0)
FLOOR_LEFT_ROW_SHARES = (2.5, 2.5, 1.0)
FLOOR_RIGHT_ROW_SHARES = (1.0, 1.0)


def floor_blueprint(cumulative: bool = True) -> rrb.Blueprint:
    """The layout of a floor log (casing acceleration, no meter streams).

    Left: the acceleration about its mean (:data:`CASING_ABOUT_MEAN`), the figures
    (:data:`FLOOR_SUMMARY`) and the warnings (:data:`FLOOR_WARNINGS`); right: the PSD over
    the VC curves (:data:`FLOOR_PSD`) and, with ``cumulative`` (some axis has a σ_Δφ), the
    cumulative σ_Δφ of the design with its 95 % interval (:data:`FLOOR_CUM`).
    """
    bounds = rrb.VisualBounds2D(x_range=[-14.0, PLOT_W + 5.0], y_range=[-11.0, PLOT_H + 8.0])
    left = rrb.Vertical(
        rrb.TimeSeriesView(origin=CASING_ABOUT_MEAN,
                           name="Casing acceleration about its mean [m/s², rad/s²]"),
        rrb.TextDocumentView(origin=FLOOR_SUMMARY, name="Floor log"),
        rrb.TextLogView(origin=FLOOR_WARNINGS, name="Warnings"),
        row_shares=list(FLOOR_LEFT_ROW_SHARES))
    psd = rrb.Spatial2DView(origin=FLOOR_PSD, name="Acceleration PSD over the VC curves",
                            visual_bounds=bounds)
    if cumulative:
        right = rrb.Vertical(
            psd, rrb.Spatial2DView(origin=FLOOR_CUM,
                                   name="Cumulative σ_Δφ of the design (Eq 16), 95 % interval",
                                   visual_bounds=bounds),
            row_shares=list(FLOOR_RIGHT_ROW_SHARES))
    else:
        right = psd
    return _blueprint(rrb.Horizontal(left, right, column_shares=list(FLOOR_COLUMN_SHARES)))


__all__ = ["AXES", "METER_LOG_PANELS", "TIMELINE", "casing_axis_path", "default_blueprint",
           "floor_blueprint", "floor_values_path", "meter_log_blueprint", "raw_range_um",
           "tube_eye", "tube_offsets", "tube_path"]
