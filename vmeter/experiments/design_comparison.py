"""Four designs under Table 1's five disturbances: σ_Δφ and the flow error by Eq 16 and by the
time-domain meter.

The designs (:func:`comparison_designs`):

* ``single``: the paper-like single tube (``vmeter/designs/default.toml``) on a rigid casing;
* ``pair``: the symmetric dual-tube meter (``vmeter/designs/dual.toml``) on a rigid casing;
* ``mismatched``: that pair with tube B's wall 1 % thicker than tube A's
  (:func:`vmeter.model.design.with_pair_mismatch`), a well-matched production pair;
* ``isolated``: the mismatched pair with its casing (2 kg, 5e-3 kg·m² about each axis, a
  compact meter's housing) on an isolator of 10 Hz corner frequency and damping ratio 0.1 on
  every axis (an elastomer mount).  The 10 Hz corner puts the pair's actuation mode (99 Hz) a
  decade above it, where the mount transmits ≈ 2 % of the floor's acceleration; ζ = 0.1 keeps
  its own resonance (at the bottom of the 10–500 Hz band, ×5) far from the drive.  It carries the
  same 1 % mismatch because the exactly symmetric pair already rejects a_y to ~1e-16 of the
  single tube: there an isolator has nothing left to remove.

Each (design, disturbance) is one Table 1 run (:func:`vmeter.experiments.table1.run_one`, its
multisine, seed and measuring window; without the unlimited-range rerun) and a still run of the
same meter with the same seed (:func:`vmeter.experiments.table1.still_rms`): the sensors then
draw the same noise samples, and ``sqrt(measured² − still²)`` is the disturbance's share of the
reading.  Eq 16 is that of the multisine's known spectrum; for a pair it lies below the sensor
noise, and the time domain bounds it rather than measures it (the ``noise_floor`` warning).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from vmeter.assessment.findings import Finding, as_dicts
from vmeter.experiments.disturbances import (
    measurement_period_s,
    prepare_multisines,
    table1_disturbances,
)
from vmeter.experiments.experiment_run import save_figure
from vmeter.experiments.table1 import DEFAULT_PERIODS, run_one, still_rms
from vmeter.frequency import transfer
from vmeter.model.design import (
    Casing,
    Design,
    Mount,
    default_design,
    dual_design,
    with_pair_mismatch,
)

#: Tube B's relative wall mismatch in the ``mismatched`` and ``isolated`` designs.
MISMATCH_WALL_REL = 0.01
#: The ``isolated`` design's casing: 2 kg, 5e-3 kg·m² about x, y and z.
ISOLATOR_CASING = Casing(mass_kg=2.0, inertia_kg_m2=(5e-3, 5e-3, 5e-3))
#: The ``isolated`` design's mount: 10 Hz corner, damping ratio 0.1 on every axis.
ISOLATOR_MOUNT = Mount(corner_hz=10.0, damping_ratio=0.1)
#: g/h per kg/s.
G_H_PER_KG_S = 3.6e6


@dataclass(frozen=True)
class DesignCase:
    """One design of the comparison: a short ``key``, a ``label`` for tables, the design."""

    key: str
    label: str
    design: Design


def comparison_designs() -> tuple[DesignCase, ...]:
    """The four designs, in the order of the report (see the module notes)."""
    pair = dual_design()
    mismatched = with_pair_mismatch(pair, MISMATCH_WALL_REL)
    isolated = dataclasses.replace(mismatched, casing=ISOLATOR_CASING, mount=ISOLATOR_MOUNT)
    pct = f"{100 * MISMATCH_WALL_REL:g} %"
    iso = (f"{ISOLATOR_MOUNT.corner_hz:g} Hz isolator, ζ {ISOLATOR_MOUNT.damping_ratio:g}")
    return (DesignCase("single", "single tube", default_design()),
            DesignCase("pair", "symmetric pair", pair),
            DesignCase("mismatched", f"pair, wall +{pct}", mismatched),
            DesignCase("isolated", f"pair, wall +{pct}, {iso}", isolated))


@dataclass(frozen=True)
class DesignRow:
    """One design under one disturbance.

    Attributes
    ----------
    design, label : str
        The :class:`DesignCase`'s key and label.
    experiment : int
        Table 1's experiment (1 … 5).
    disturbance_rms_m_s2 : float
    eq16_rad : float
        σ_Δφ of Eq 16 for the multisine's spectrum.
    measured_rad : float
        The time-domain RMS of Δφ over the measuring window.
    measured_ci95_rad : (float, float) or None
        Its 95 % interval (as Table 1's).
    noise_rad : float
        The same meter's still run, same seed and window: the sensor-noise floor.
    sensitivity_rad_s_kg : float
        S of Eq 12 (the flow error is σ_Δφ / S).
    saturated_fraction : float
        Share of the full-rate samples with a sensor at its range.
    measure_s : float
        Length of the measuring window.
    """

    design: str
    label: str
    experiment: int
    disturbance_rms_m_s2: float
    eq16_rad: float
    measured_rad: float
    measured_ci95_rad: tuple[float, float] | None
    noise_rad: float
    sensitivity_rad_s_kg: float
    saturated_fraction: float
    measure_s: float

    @property
    def less_noise_rad(self) -> float:
        """The disturbance's share of the measured RMS: sqrt(measured² − noise²) (0 when the
        still run is the larger)."""
        return float(np.sqrt(max(self.measured_rad**2 - self.noise_rad**2, 0.0)))

    @property
    def less_noise_ci95_rad(self) -> tuple[float, float] | None:
        """The measured interval with the noise taken out the same way (errs wide: the noise
        is the same samples in both runs, not an independent draw)."""
        if self.measured_ci95_rad is None or not np.all(np.isfinite(self.measured_ci95_rad)):
            return None
        lo, hi = self.measured_ci95_rad
        n2 = self.noise_rad**2
        return (float(np.sqrt(max(lo**2 - n2, 0.0))), float(np.sqrt(max(hi**2 - n2, 0.0))))

    @property
    def agree(self) -> bool | None:
        """Whether Eq 16 lies within :attr:`less_noise_ci95_rad`."""
        ci = self.less_noise_ci95_rad
        return None if ci is None else bool(ci[0] <= self.eq16_rad <= ci[1])

    @property
    def below_noise(self) -> bool:
        """Eq 16 below the sensor-noise floor: the time domain bounds it, not measures it."""
        return self.eq16_rad < self.noise_rad

    @property
    def eq16_flow_error_kg_s(self) -> float:
        """σ_Δφ / S of Eq 16, kg/s."""
        return self.eq16_rad / self.sensitivity_rad_s_kg

    @property
    def measured_flow_error_kg_s(self) -> float:
        """σ_Δφ / S of :attr:`less_noise_rad`, kg/s."""
        return self.less_noise_rad / self.sensitivity_rad_s_kg

    def as_dict(self) -> dict:
        """Plain-data form (JSON), the derived figures included."""
        d = dataclasses.asdict(self)
        d["measured_ci95_rad"] = (None if self.measured_ci95_rad is None
                                  else [float(v) for v in self.measured_ci95_rad])
        ci = self.less_noise_ci95_rad
        d.update(less_noise_rad=self.less_noise_rad,
                 less_noise_ci95_rad=None if ci is None else list(ci), agree=self.agree,
                 below_noise=self.below_noise, eq16_flow_error_kg_s=self.eq16_flow_error_kg_s,
                 measured_flow_error_kg_s=self.measured_flow_error_kg_s)
        return d


def _model(design: Design):
    from vmeter.model.cache import cached_model

    return cached_model(design)  # (bit for bit a fresh build)


def run_designs(cases=None, *, periods: int = DEFAULT_PERIODS, measure_s: float | None = None,
                experiments=(1, 2, 3, 4, 5),
                log: Callable[[str], None] | None = None) -> list[DesignRow]:
    """Every design under every chosen disturbance (see the module notes).

    Parameters
    ----------
    cases : sequence of DesignCase, optional
        Default :func:`comparison_designs`.
    periods : int
        Measurement periods (≈ 20 s each) per run.
    measure_s : float, optional
        Measure this long instead of ``periods`` periods (s).
    log : callable, optional
        Called with one progress line per design.
    """
    cases = comparison_designs() if cases is None else tuple(cases)
    chosen = [d for d in table1_disturbances() if d.experiment in experiments]
    rows = []
    for i, case in enumerate(cases, 1):
        if log is not None:
            log(f"vmeter experiment designs: {case.label} ({i}/{len(cases)}), "
                f"{len(chosen)} disturbances ...")
        model = _model(case.design)
        s = transfer.sensitivity(model)
        prepare_multisines(chosen, float(case.design.electronics.fs_hz),
                           transfer.actuation_frequency_hz(model))
        for dist in chosen:
            r = run_one(case.design, dist, model=model, periods=periods, measure_s=measure_s,
                        progress=False, no_range=False)
            noise = still_rms(case.design, r.measure_s, model=model, seed=dist.experiment)
            rows.append(DesignRow(
                design=case.key, label=case.label, experiment=dist.experiment,
                disturbance_rms_m_s2=r.disturbance_rms_m_s2, eq16_rad=r.model_rad,
                measured_rad=r.measured_rms_rad, measured_ci95_rad=r.measured_ci95_rad,
                noise_rad=noise, sensitivity_rad_s_kg=s, saturated_fraction=r.saturated_fraction,
                measure_s=r.measure_s))
    return rows


def findings(rows, cases=None) -> list[Finding]:
    """What weakens the comparison: clipped runs, runs shorter than a multisine period, and
    disturbances whose Eq 16 is below the sensor noise (one finding per design each)."""
    cases = {c.key: c for c in (comparison_designs() if cases is None else cases)}
    out = []
    for key in dict.fromkeys(r.design for r in rows):
        mine = [r for r in rows if r.design == key]
        label = mine[0].label
        clipped = [r for r in mine if r.saturated_fraction > 0]
        if clipped:
            out.append(Finding("clipped_input", f"{label}: sensors at their range in exp "
                               + ", ".join(f"{r.experiment} ({100 * r.saturated_fraction:.1f} % of "
                                           "the samples)" for r in clipped)
                               + ": the time domain reads a clipped signal, Eq 16 a linear meter"))
        low = [r.experiment for r in mine if r.below_noise]
        if low:
            out.append(Finding("noise_floor", f"{label}: Eq 16 below the sensor-noise floor in exp "
                               + ", ".join(map(str, low)) + ": the time domain less the noise "
                               "bounds it rather than measures it"))
    short = []  # (measured s, period s) of each design measured for less than its period
    for key in dict.fromkeys(r.design for r in rows):
        if key not in cases:
            continue
        d = cases[key].design
        period = measurement_period_s(float(d.electronics.fs_hz),
                                      transfer.actuation_frequency_hz(_model(d)))
        measured = min(r.measure_s for r in rows if r.design == key)
        if measured < period * (1 - 1e-9):
            short.append((measured, period))
    if short:
        out.append(Finding("record_too_short",
                           f"runs of {min(m for m, _ in short):g} s, shorter than the multisine's "
                           f"period ({min(p for _, p in short):.1f} s): the RMS scatters with the "
                           "tone phases"))
    return out


def summary(rows, cases=None) -> dict:
    """The JSON of the comparison: ``rows`` (one dict per design and disturbance), ``designs``
    (per design: label, S, and σ_Δφ by Eq 16 and the time domain per experiment) and
    ``warnings``."""
    designs = []
    for key in dict.fromkeys(r.design for r in rows):
        mine = [r for r in rows if r.design == key]
        designs.append({"design": key, "label": mine[0].label,
                        "sensitivity_rad_s_kg": mine[0].sensitivity_rad_s_kg,
                        "eq16_rad": {str(r.experiment): r.eq16_rad for r in mine},
                        "measured_rad": {str(r.experiment): r.measured_rad for r in mine},
                        "less_noise_rad": {str(r.experiment): r.less_noise_rad for r in mine},
                        "noise_rad": float(np.median([r.noise_rad for r in mine]))})
    return {"measure_s": rows[0].measure_s if rows else None,
            "rows": [r.as_dict() for r in rows], "designs": designs,
            "warnings": as_dicts(findings(rows, cases))}


def _mrad(x: float) -> str:
    return f"{x * 1e3:.3g}"


def _ci(ci) -> str:
    return "" if ci is None else f" ({_mrad(ci[0])}–{_mrad(ci[1])})"


def markdown_table(rows) -> list[str]:
    """The designs × disturbances table (Markdown lines)."""
    L = ["| design | exp | RMS [m/s²] | Eq 16 [mrad] | time domain [mrad] (95 %) | noise floor [mrad] "
         "| time domain less noise [mrad] (95 %) | Eq 16 in it | flow error Eq 16 / time domain [g/h] "
         "| at range |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        agree = "–" if r.agree is None else ("yes" if r.agree else "no")
        L.append(f"| {r.label} | {r.experiment} | {r.disturbance_rms_m_s2:g} | {_mrad(r.eq16_rad)} "
                 f"| {_mrad(r.measured_rad)}{_ci(r.measured_ci95_rad)} | {_mrad(r.noise_rad)} "
                 f"| {_mrad(r.less_noise_rad)}{_ci(r.less_noise_ci95_rad)} | {agree} "
                 f"| {r.eq16_flow_error_kg_s * G_H_PER_KG_S:.3g} / "
                 f"{r.measured_flow_error_kg_s * G_H_PER_KG_S:.3g} "
                 f"| {100 * r.saturated_fraction:.1f} % |")
    return L


def designs_markdown(rows, cases=None, command: str = "", wall_s: float | None = None) -> str:
    """``designs.md``: the table, the figure and how they were made."""
    cases = comparison_designs() if cases is None else tuple(cases)
    L = ["# Four designs under the paper's five disturbances", ""]
    L += ["| design | what | modes [Hz] (first four) | S [rad·s/kg] |", "|---|---|---|---|"]
    what = {"single": "`vmeter/designs/default.toml`", "pair": "`vmeter/designs/dual.toml`",
            "mismatched": f"dual.toml, tube B's wall +{100 * MISMATCH_WALL_REL:g} %",
            "isolated": (f"the mismatched pair, casing {ISOLATOR_CASING.mass_kg:g} kg on a "
                         f"{ISOLATOR_MOUNT.corner_hz:g} Hz, ζ {ISOLATOR_MOUNT.damping_ratio:g} "
                         "isolator")}
    for c in cases:
        m = _model(c.design)
        L.append(f"| {c.label} | {what.get(c.key, '')} | "
                 + ", ".join(f"{f:.1f}" for f in m.frequencies_hz[:4])
                 + f" | {transfer.sensitivity(m):.2f} |")
    L += ["", f"Command: `{command or 'vmeter experiment designs'}`."
          + ("" if wall_s is None else f" Run time {wall_s:.1f} s."), ""]
    L += markdown_table(rows)
    L += ["", f"Each run: Table 1's multisine on the floor's a_y, {rows[0].measure_s:.1f} s measured "
          "after the drive has locked and the low-pass has settled (one multisine period: the "
          "shortest window over which the reading's mean square is exactly the tones' sum, Eq 16; "
          "`periods` for longer). *Noise floor*: the same meter with the casing still, the same "
          "seed and window (the same sensor-noise samples); *less noise*: sqrt(measured² − noise²), "
          "and its interval the measured one treated alike. *Eq 16 in it*: Eq 16 lies within that "
          "interval. Flow error: σ_Δφ / S. On the isolator the disturbance is the floor's "
          "acceleration under the mount.", "",
          "![σΔφ per disturbance and design](designs.png)", ""]
    w = findings(rows, cases)
    if w:
        L += ["Warnings:", ""] + [f"* `{f.code}`: {f.message}" for f in w] + [""]
    return "\n".join(L)


def write_figure(rows, out: Path) -> Path:
    """``designs.png``: σ_Δφ per disturbance, one bar per design (the time domain's RMS), Eq 16
    as markers (drawn at the axis' floor, pointing down, when below it), the noise floor dashed."""
    from vmeter.files import pyplot

    png = Path(out) / "designs.png"
    plt = pyplot("experiment designs")
    keys = list(dict.fromkeys(r.design for r in rows))
    exps = sorted({r.experiment for r in rows})
    by = {(r.design, r.experiment): r for r in rows}
    fig, ax = plt.subplots(figsize=(8.0, 4.4))
    w = 0.8 / max(len(keys), 1)
    x = np.arange(len(exps))
    bottom = 1e-4  # mrad
    for k, key in enumerate(keys):
        col = f"C{k}"
        mine = [by[(key, e)] for e in exps]
        xs = x + (k - 0.5 * (len(keys) - 1)) * w
        ax.bar(xs, [r.measured_rad * 1e3 for r in mine], w, color=col, alpha=0.55, edgecolor=col,
               label=f"{mine[0].label}: time domain")
        eq = np.array([r.eq16_rad * 1e3 for r in mine])
        hi = eq >= bottom
        ax.plot(xs[hi], eq[hi], "o", color=col, markeredgecolor="k", ms=6)
        ax.plot(xs[~hi], np.full((~hi).sum(), bottom * 1.25), "v", color=col, markeredgecolor="k",
                ms=6)
    noise = np.median([r.noise_rad for r in rows]) * 1e3
    ax.axhline(noise, color="0.4", ls="--", lw=1, label=f"sensor-noise floor ({noise:.3f} mrad)")
    ax.plot([], [], "o", color="w", markeredgecolor="k", label="Eq 16 (▼: below the axis)")
    ax.set_yscale("log")
    top = max(r.measured_rad for r in rows) * 1e3
    ax.set_ylim(bottom, top * 300)  # room for the legend above the bars
    rms = {r.experiment: r.disturbance_rms_m_s2 for r in rows}
    ax.set_xticks(x, [f"exp {e}\n{rms[e]:g} m/s²" for e in exps])
    ax.set_ylabel("σΔφ  [mrad]")
    ax.set_title("Table 1's disturbances on four designs: time domain (bars), Eq 16 (markers)")
    ax.grid(True, axis="y", which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    save_figure(fig, png)
    return png


def terminal_lines(rows) -> list[str]:
    """One line per design: S, and σ_Δφ by Eq 16 and the time domain (less noise) per experiment."""
    out = []
    for key in dict.fromkeys(r.design for r in rows):
        mine = [r for r in rows if r.design == key]
        parts = [f"exp {r.experiment} {_mrad(r.eq16_rad)}/{_mrad(r.less_noise_rad)}"
                 + ("" if r.agree is None else (" ok" if r.agree else " NO")) for r in mine]
        out.append(f"{mine[0].label}: S {mine[0].sensitivity_rad_s_kg:.2f} rad·s/kg; "
                   "σΔφ Eq 16/time domain less noise [mrad]: " + ", ".join(parts))
    return out
