"""Pareto front (sensitivity vs vibration error) and plots of a study."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from vmeter.files import write_text_atomic


def pareto_front(rows: list[dict], spectrum: str) -> list[dict]:
    """Valid rows not dominated in (higher S, lower flow error for ``spectrum``).

    A row is dominated when another has S ≥ and error ≤ with at least one strict.
    Returned in order of increasing S.
    """
    col = f"flow_error_kg_s:{spectrum}"
    pts = [r for r in rows if r.get("valid") and math.isfinite(r.get(col, math.nan))
           and math.isfinite(r.get("sensitivity_rad_s_kg", math.nan))]
    # sweep from the highest S down, keeping rows that beat every higher-S error so far
    pts.sort(key=lambda r: (-r["sensitivity_rad_s_kg"], r[col]))
    front, best = [], math.inf
    for r in pts:
        if r[col] < best:
            front.append(r)
            best = r[col]
    return front[::-1]


def write_outputs(out_dir: Path, rows: list[dict], front: list[dict], param_keys: list[str],
                  spectrum_names: list[str], primary: str, plots: bool = True) -> list[Path]:
    """``pareto.csv`` and (``plots``) ``pareto.png`` and ``parameters.png``; returns the PNGs."""
    out_dir = Path(out_dir)
    cols = ["key", *param_keys, "sensitivity_rad_s_kg", "f_act_hz", "separation_hz",
            *[f"flow_error_kg_s:{n}" for n in spectrum_names]]
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(cols)
    for r in front:
        w.writerow([repr(r[c]) if isinstance(r.get(c), float) else r.get(c, "") for c in cols])
    write_text_atomic(out_dir / "pareto.csv", buf.getvalue())
    if not plots or not rows:
        return []
    from vmeter.files import pyplot

    plt = pyplot("study plots")

    col = f"flow_error_kg_s:{primary}"
    valid = [r for r in rows if r.get("valid")]
    invalid = [r for r in rows if not r.get("valid")]
    to_gh = 3.6e6  # kg/s → g/h at the edge
    paths = []
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    drawn = False
    for group, style in ((invalid, dict(color="0.75", marker="x", label="invalid")),
                         (valid, dict(color="C0", marker="o", label="valid")),
                         (front, dict(color="C3", marker="o", label="Pareto front"))):
        s = [r["sensitivity_rad_s_kg"] for r in group if math.isfinite(r.get(col, math.nan))]
        e = [r[col] * to_gh for r in group if math.isfinite(r.get(col, math.nan))]
        if s:
            ax.scatter(s, e, s=14, **style)
            drawn = True
    if front:
        ax.plot([r["sensitivity_rad_s_kg"] for r in front], [r[col] * to_gh for r in front], "C3-", lw=1)
    ax.set_xlabel("sensitivity S [rad·s/kg]")
    ax.set_ylabel(f"flow error σΔφ/S, {primary} [g/h RMS]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    if drawn:
        ax.legend()
    else:  # every design failed before its error was known: say so, not an empty frame
        ax.text(0.5, 0.5, "no design has a flow error\n(all invalid: see results.csv)",
                ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    p = out_dir / "pareto.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    if param_keys:
        n = len(param_keys)
        fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 0.5, 3.4), squeeze=False)
        for ax, k in zip(axes[0], param_keys, strict=True):
            x = np.array([r[k] for r in valid])
            y = np.array([r[col] * to_gh for r in valid])
            if x.size:
                sc = ax.scatter(x * 1e3, y, c=[r["sensitivity_rad_s_kg"] for r in valid], s=12)
            ax.set_xlabel(f"{k} [×1e-3]")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        axes[0][0].set_ylabel(f"flow error, {primary} [g/h RMS]")
        if valid:
            fig.colorbar(sc, ax=axes[0].tolist(), label="S [rad·s/kg]")
        p = out_dir / "parameters.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def rise_time_front(rows: list[dict], spectrum: str) -> list[dict]:
    """Valid rows not dominated in (lower rise time ``rise_time_s``, lower flow error for
    ``spectrum``); in order of increasing rise time."""
    col = f"flow_error_kg_s:{spectrum}"
    pts = [r for r in rows if r.get("valid") and math.isfinite(r.get(col, math.nan))
           and math.isfinite(r.get("rise_time_s", math.nan))]
    pts.sort(key=lambda r: (r["rise_time_s"], r[col]))
    front, best = [], math.inf
    for r in pts:
        if r[col] < best:
            front.append(r)
            best = r[col]
    return front
