"""Static x–y plots over a logarithmic frequency axis, drawn as 2D line strips.

Rerun's time-series views plot against the active timeline only, so static spectra go into a 2D
view instead: log10(f) across, dB (or linear) up, with decade grid lines and labels.  The curves
are mapped into the fixed box [0, PLOT_W] × [0, PLOT_H] (y grows downward in 2D views, so the
top of the plot is y = 0), which the blueprint's visual bounds frame.
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from vmeter.view import layout as L

_GRID = (200, 200, 200)
_TEXT = (90, 90, 90)


def _db(y: np.ndarray, power: bool) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return (10.0 if power else 20.0) * np.log10(np.abs(y))


def plot_ranges(curves, y_scale: str, power: bool = False, max_span_db: float = 120.0):
    """x (log10 Hz) and y ranges that hold all curves: decades for x, tens of dB for y."""
    fs = np.concatenate([np.asarray(c[1], float) for c in curves])
    fs = fs[np.isfinite(fs) & (fs > 0)]
    lx0, lx1 = math.floor(np.log10(fs.min())), math.ceil(np.log10(fs.max()))
    if lx1 == lx0:
        lx1 += 1
    ys = np.concatenate([np.asarray(c[2], float) for c in curves])
    if y_scale == "db":
        yd = _db(ys, power)
        yd = yd[np.isfinite(yd)]
        top = 10.0 * math.ceil(yd.max() / 10.0) if yd.size else 0.0
        bot = 10.0 * math.floor(max(yd.min(), top - max_span_db) / 10.0) if yd.size else top - 20
        if bot >= top:
            bot = top - 20.0
    else:
        ys = ys[np.isfinite(ys)]
        top = float(ys.max()) * 1.05 if ys.size and ys.max() > 0 else 1.0
        bot = min(0.0, float(ys.min())) if ys.size else 0.0
    return (float(lx0), float(lx1)), (bot, top)


def nice_ticks(lo: float, hi: float, n: int = 6) -> np.ndarray:
    """Round tick values (1, 2, 5 × 10^k steps) inside [lo, hi]."""
    span = hi - lo
    if not np.isfinite(span) or span <= 0:
        return np.array([lo])
    raw = span / n
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    return np.arange(math.ceil(lo / step) * step, hi + 1e-12 * span, step)


def log_plot(rec: rr.RecordingStream, origin: str, curves, *, y_scale: str = "db",
             power: bool = False, title: str = "", marks=(), bars=(),
             y_min: float | None = None) -> None:
    """Log a static plot of ``curves`` (name, f_hz, y, rgb[, line radius[, label]]) under
    ``origin``; the name is drawn as the line's label (``label="strip"``, the default), at its
    low-frequency end (``"start"``) or not at all (``"none"``).

    ``y_scale="db"`` plots 20·log10|y| (10·log10 with ``power=True``); ``"linear"`` plots y.
    ``marks`` are vertical lines (f_hz, label, rgb) across the plot; ``bars`` are intervals
    (f_hz, lo, hi, rgb, label) drawn as vertical bars with caps, in the curves' units (linear y
    only), and held inside the y range.  ``y_min`` sets the bottom of a linear y range.
    """
    ranged = list(curves)
    for f, lo, hi, *_ in bars:
        ranged.append(("", np.array([f, f]), np.array([lo, hi]), None))
    (lx0, lx1), (ybot, ytop) = plot_ranges(ranged, y_scale, power)
    if y_min is not None and y_scale == "linear":
        ybot = float(y_min)

    def to_xy(f, y):
        f = np.asarray(f, float)
        y = np.asarray(y, float)
        yy = _db(y, power) if y_scale == "db" else y
        ok = np.isfinite(yy) & (f > 0)
        x = (np.log10(f[ok]) - lx0) / (lx1 - lx0) * L.PLOT_W
        yv = np.clip(yy[ok], ybot, ytop)
        return np.column_stack([x, (ytop - yv) / (ytop - ybot) * L.PLOT_H])

    grid, labels, label_xy = [], [], []
    for d in range(int(lx0), int(lx1) + 1):
        for m in (1, 2, 5):
            lf = d + math.log10(m)
            if lf > lx1 + 1e-9:
                break
            x = (lf - lx0) / (lx1 - lx0) * L.PLOT_W
            grid.append([[x, 0.0], [x, L.PLOT_H]])
            if m == 1:
                labels.append(f"{10.0 ** d:g} Hz")
                label_xy.append([x, L.PLOT_H + 3.5])
    if y_scale == "linear":
        ticks = nice_ticks(ybot, ytop)
    else:
        ticks = np.arange(ybot, ytop + 1e-9, 10.0 if ytop - ybot <= 60 else 20.0)
    for v in ticks:
        y = (ytop - v) / (ytop - ybot) * L.PLOT_H
        grid.append([[0.0, y], [L.PLOT_W, y]])
        labels.append(f"{v:.3g}")
        label_xy.append([-7.0, y])
    rec.log(f"{origin}/grid", rr.LineStrips2D(grid, colors=[_GRID], radii=[0.12],
                                              draw_order=0.0), static=True)
    labels.append(title)
    label_xy.append([L.PLOT_W / 2, -6.0])
    rec.log(f"{origin}/labels", rr.Points2D(label_xy, labels=labels, radii=[0.01],
                                            colors=[_TEXT], show_labels=True), static=True)
    starts, start_names = [], []
    for i, (name, f, y, color, *opts) in enumerate(curves):
        xy = to_xy(f, y)
        radius = opts[0] if opts else 0.45
        how = opts[1] if len(opts) > 1 else "strip"
        slug = "".join(ch if ch.isascii() and ch.isalnum() else "_" for ch in name).strip("_")
        rec.log(f"{origin}/{i}_{slug}", rr.LineStrips2D([xy], colors=[color], radii=[radius],
                                                      labels=[name], show_labels=how == "strip",
                                                      draw_order=10.0), static=True)
        if how == "start" and len(xy):
            starts.append([xy[0, 0] - 5.0, xy[0, 1]])
            start_names.append(name)
    if starts:
        rec.log(f"{origin}/curve_names", rr.Points2D(starts, labels=start_names, radii=[0.01],
                                                     colors=[_TEXT], show_labels=True),
                static=True)
    for i, (f, label, color) in enumerate(marks):
        if not (f > 0 and lx0 <= math.log10(f) <= lx1):
            continue
        x = (math.log10(f) - lx0) / (lx1 - lx0) * L.PLOT_W
        rec.log(f"{origin}/mark_{i}", rr.LineStrips2D(
            [[[x, 0.0], [x, L.PLOT_H]]], colors=[color], radii=[0.2],
            labels=[label] if label else None, show_labels=bool(label), draw_order=5.0),
            static=True)
    if bars and y_scale == "linear":
        strips, colors, names = [], [], []
        for f, lo, hi, color, label in bars:
            x = (math.log10(f) - lx0) / (lx1 - lx0) * L.PLOT_W
            y_lo = (ytop - max(lo, ybot)) / (ytop - ybot) * L.PLOT_H
            y_hi = (ytop - min(hi, ytop)) / (ytop - ybot) * L.PLOT_H
            strips += [[[x, y_lo], [x, y_hi]], [[x - 1.2, y_lo], [x + 1.2, y_lo]],
                       [[x - 1.2, y_hi], [x + 1.2, y_hi]]]
            colors += [color] * 3
            names += [label, "", ""]
        rec.log(f"{origin}/interval", rr.LineStrips2D(strips, colors=colors, radii=[0.35],
                                                      labels=names, show_labels=True,
                                                      draw_order=11.0), static=True)
