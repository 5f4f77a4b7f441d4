"""The experiments as report steps: each writes its figures and data into a folder, ``run_all``
adds ``report.md`` that puts every number beside the paper's."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vmeter.experiments import paper_figures
from vmeter.experiments.disturbances import table1_disturbances
from vmeter.experiments.experiment_run import check_writable, write_csv, write_text_atomic
from vmeter.experiments.shaker_sweep import SweepConfig, analyse_sweep, run_sweep, sweep_summary
from vmeter.experiments.table1 import (
    DEFAULT_PERIODS,
    FULL_PERIODS,
    run_table1,
    table1_recording_name,
)
from vmeter.files import make_dirs, pyplot
from vmeter.frequency import transfer
from vmeter.model.design import Design
from vmeter.paper import FIT_BAND_HZ, SWEEP_DURATION_S, TABLE1

#: Sweep duration of ``all`` without ``--full`` (s).
ALL_SWEEP_S = 120.0
NAMES = ("sweep", "table1", "fig6", "fig9", "designs", "all")


@dataclass
class Options:
    """What the ``vmeter experiment`` flags resolve to."""

    out: Path = Path("report")
    record: bool = True
    force: bool = False
    progress: bool | None = None
    command: str = ""
    sweep: SweepConfig = field(default_factory=SweepConfig)
    periods: int = DEFAULT_PERIODS
    #: Measuring window of each ``designs`` run (s; default ``periods`` multisine periods).
    designs_measure_s: float | None = None

    @property
    def rec_dir(self) -> Path:
        """Where the experiments' recordings go."""
        return self.out / "recordings"


def planned_outputs(name: str, opt: Options) -> list[Path]:
    """Every file ``name`` will write (checked before anything runs)."""
    o = opt.out
    files = {
        "sweep": [o / "fig8.png", o / "fig8.csv", o / "fig8_h1.csv", o / "sweep.json"],
        "table1": [o / "table1.csv", o / "table1.json", o / "table1.png"],
        "fig6": [o / "fig6.png", o / "fig6.csv"],
        "fig9": [o / "fig9.png", o / "fig9.csv"],
        "designs": [o / "designs.md", o / "designs.json", o / "designs.png"],
    }
    recs = {"sweep": [opt.rec_dir / "sweep.mcap", opt.rec_dir / "sweep-noise.mcap"],
            "table1": [opt.rec_dir / table1_recording_name(i) for i in range(1, 6)]}
    names = ALL_STEPS if name == "all" else (name,)
    out = [p for n in names for p in files[n]]
    if opt.record:
        out += [p for n in names for p in recs.get(n, [])]
    if name == "all":
        out.append(o / "report.md")
    return out


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def do_fig6(design: Design, model, opt: Options) -> dict:
    """The Fig 6 step of the report."""
    return {"files": {k: str(v) for k, v in paper_figures.write_fig6(model, opt.out).items()}}


def do_fig9(design: Design, model, opt: Options) -> dict:
    """The Fig 9 step of the report."""
    f_drive = transfer.actuation_frequency_hz(model)
    paths = paper_figures.write_fig9(table1_disturbances(), design.electronics.fs_hz, f_drive, opt.out)
    return {"files": {k: str(v) for k, v in paths.items()}}


def do_sweep(design: Design, model, opt: Options) -> dict:
    """The Fig 8 sweep step of the report."""
    c = opt.sweep
    rec = opt.rec_dir / "sweep.mcap" if opt.record else None
    noise_rec = opt.rec_dir / "sweep-noise.mcap" if opt.record else None
    t0 = time.perf_counter()
    run = run_sweep(design, c, model=model, record=rec, noise_record=noise_rec,
                    command=opt.command, force=opt.force, progress=opt.progress)
    a = analyse_sweep(run, model)
    s = sweep_summary(a)
    s.update(f1_hz=c.f1_hz, f2_hz=c.f2_hz, duration_s=c.duration_s,
             saturated_samples=run.saturated_samples, wall_s=time.perf_counter() - t0,
             recordings=run.recordings)
    paths = paper_figures.write_fig8(a, opt.out, f" ({c.f1_hz:g}→{c.f2_hz:g} Hz in {c.duration_s:g} s, "
                                           f"{run.amplitude_m_s2:g} m/s²)")
    s["files"] = {k: str(v) for k, v in paths.items()}
    f, e = a.error_db(FIT_BAND_HZ)
    s["fit_band_errors_db"] = {f"{fi:.2f}": round(float(ei), 3) for fi, ei in zip(f, e)}
    write_text_atomic(opt.out / "sweep.json", json.dumps(s, indent=2) + "\n")
    s["files"]["json"] = str(opt.out / "sweep.json")
    return s


def do_table1(design: Design, model, opt: Options) -> dict:
    """The Table 1 step of the report."""
    t0 = time.perf_counter()
    rows = run_table1(design, model=model, periods=opt.periods,
                      record_dir=opt.rec_dir if opt.record else None, command=opt.command,
                      force=opt.force, progress=opt.progress)
    d = []
    for r in rows:
        row = r.as_dict()
        ci = row.pop("measured_ci95_rad") or (float("nan"), float("nan"))
        row["measured_ci95_lo_rad"], row["measured_ci95_hi_rad"] = float(ci[0]), float(ci[1])
        row["agree"] = r.agree
        d.append(row)
    cols = {k: np.array([row[k] if row[k] is not None else "" for row in d])
            for k in d[0] if k not in ("shape", "agree")}
    write_csv(opt.out / "table1.csv", cols, "Table 1 on the virtual meter (rad, m/s2)")
    write_text_atomic(opt.out / "table1.json", json.dumps(d, indent=2) + "\n")
    paths = paper_figures.write_table1_figure(rows, opt.out)
    return {"rows": rows, "wall_s": time.perf_counter() - t0,
            "files": {"csv": str(opt.out / "table1.csv"), "json": str(opt.out / "table1.json"),
                      "png": str(paths["png"])}}


def do_designs(design: Design, model, opt: Options) -> dict:
    """The design comparison step (:mod:`vmeter.experiments.design_comparison`): four designs
    under the five disturbances; its own page ``designs.md`` (``design`` and ``model`` are not
    used: the step brings its own designs)."""
    from vmeter.experiments import design_comparison as dc

    t0 = time.perf_counter()
    rows = dc.run_designs(periods=opt.periods, measure_s=opt.designs_measure_s, log=_log)
    wall = time.perf_counter() - t0
    s = dc.summary(rows)
    png = dc.write_figure(rows, opt.out)
    write_text_atomic(opt.out / "designs.json", json.dumps(s, indent=2) + "\n")
    write_text_atomic(opt.out / "designs.md",
                      dc.designs_markdown(rows, command=opt.command, wall_s=wall))
    return {"rows": rows, "summary": s, "wall_s": wall,
            "files": {"md": str(opt.out / "designs.md"), "json": str(opt.out / "designs.json"),
                      "png": str(png)}}


STEPS = {"sweep": do_sweep, "table1": do_table1, "fig6": do_fig6, "fig9": do_fig9,
         "designs": do_designs}
#: The steps of ``all``, in their order.
ALL_STEPS = ("fig6", "fig9", "table1", "sweep", "designs")


def run_experiment_named(name: str, design: Design, model, opt: Options) -> dict:
    """Run one experiment (or ``all``) into ``opt.out``; refuses to overwrite unless forced,
    and without the ``plots`` extra (each experiment makes a figure), before anything runs."""
    check_writable(planned_outputs(name, opt), opt.force)
    pyplot(f"experiment {name}")
    make_dirs(opt.out, "`out`")
    if name != "all":
        return STEPS[name](design, model, opt)
    res, times = {}, {}
    for step in ALL_STEPS:
        _log(f"vmeter experiment all: {step} ...")
        t0 = time.perf_counter()
        res[step] = STEPS[step](design, model, opt)
        times[step] = time.perf_counter() - t0
    text = report_markdown(design, model, opt, res, times)
    write_text_atomic(opt.out / "report.md", text)
    res["times_s"] = times
    res["files"] = {"report": str(opt.out / "report.md")}
    return res


def _m(x: float) -> str:
    return f"{x * 1e3:.3f}"


def report_markdown(design: Design, model, opt: Options, res: dict, times: dict) -> str:
    """``report.md``: our numbers beside the paper's, the figures, how they were made."""
    sw = res["sweep"]
    rows = res["table1"]["rows"]
    e = design.electronics
    L = ["# vmeter: the paper's experiments on the virtual meter", ""]
    L += [f"Design: *{design.name}* ({design.fluid.name}); modes "
          + ", ".join(f"{f:.1f}" for f in model.frequencies_hz[:4]) + " Hz; "
          f"drive {sw['drive_frequency_hz']:.3f} Hz; |y_act| {design.actuator.amplitude_m * 1e6:g} µm; "
          f"sensor noise {design.sensors.noise_density_m_rthz:g} m/√Hz, range ±{design.sensors.range_m * 1e6:g} µm; "
          f"{e.fs_hz:g} Hz sampling, {e.lpf_cutoff_hz:g} Hz order-{e.lpf_order} low-pass.", ""]
    L += [f"Command: `{opt.command or 'vmeter experiment all'}`. Run times: "
          + ", ".join(f"{k} {v:.1f} s" for k, v in times.items())
          + f" (total {sum(times.values()):.1f} s).", ""]
    # Table 1
    L += ["## Table 1: flow error from the five disturbances", "",
          "| exp | disturbance RMS [m/s²] | shape | measured [mrad] (95 %) | Eq 16 [mrad] | measured / Eq 16 "
          "| agree | without range limit [mrad] | samples at range | paper measured [mrad] | paper Eq 16 [mrad] "
          "| our Eq 16 / paper Eq 16 |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ci = ("" if r.measured_ci95_rad is None else
              f" ({_m(r.measured_ci95_rad[0])}–{_m(r.measured_ci95_rad[1])})")
        agree = "–" if r.agree is None else ("yes" if r.agree else "no")
        L.append(f"| {r.experiment} | {r.disturbance_rms_m_s2:g} | {r.shape} | {_m(r.measured_rms_rad)}{ci} "
                 f"| {_m(r.model_rad)} | {r.ratio:.3f} | {agree} | {_m(r.measured_no_range_rad)} "
                 f"| {100 * r.saturated_fraction:.1f} % | {_m(r.paper_measured_rad)} "
                 f"| {_m(r.paper_model_rad)} | {r.model_rad / r.paper_model_rad:.2f} |")
    L += ["", f"Each run: {rows[0].measure_s:.1f} s of measurement after "
          f"the drive has locked and the low-pass has settled; the RMS is the time-domain RMS of Δφ.",
          "",
          "* *agree*: Eq 16 (exact for the multisine's known spectrum) lies within the 95 % interval "
          "of the measured RMS (its degrees of freedom 2·B_eff·T from the PSD of Δφ; the paper: "
          "within 10 %).",
          "* Experiment 1: the measured value is the sensor-noise floor of Δφ "
          "(≈ 0.035 mrad RMS, as the paper's 0.041 vs 0.022 mrad implies), well above the estimate.",
          "* Experiment 5: the sensors reach their range (the column *samples at range*); the same "
          "run without the range limit reads the Eq 16 value. Here the clipping lowers the reading "
          "(the clipped part of y_cor is in phase with y_act and drops out of Im(Y_cor/Y_act)); "
          "the paper's meter read 11 % high. See the notes at the end.",
          "", "![Table 1](table1.png)", ""]
    # Fig 8
    L += ["## Fig 8: transmissibility from a shaker sweep", "",
          f"Sweep (Eq 15): {sw['f1_hz']:g} → {sw['f2_hz']:g} Hz in {sw['duration_s']:g} s "
          f"(the paper: 10 → 200 Hz in {SWEEP_DURATION_S:g} s), a_y amplitude {sw['amplitude_m_s2']:g} m/s² "
          "(the largest that keeps the sensors within 80 % of their headroom at the 42 Hz resonance).", "",
          "| | ours | paper |", "|---|---|---|",
          f"| max error of the sweep estimate, {FIT_BAND_HZ[0]:g}–{FIT_BAND_HZ[1]:g} Hz | "
          f"{sw['sweep_max_abs_error_db']:.2f} dB (RMS {sw['sweep_rms_error_db']:.2f} dB) | fits the model |",
          f"| max error of H1, {FIT_BAND_HZ[0]:g}–{FIT_BAND_HZ[1]:g} Hz | {sw['h1_max_abs_error_db']:.2f} dB | – |",
          f"| Coriolis-mode peak | {sw['coriolis_peak_hz']:.2f} Hz, ×{sw['coriolis_peak_prominence']:.1f} "
          f"over its flanks, {'above' if sw['coriolis_peak_above_floor'] else 'below'} the noise floor "
          "| visible near 42 Hz |",
          f"| estimates below the noise floor | {100 * sw['fraction_below_floor']:.0f} % of the sweep "
          "| low and high ends |", "",
          "The sweep estimate is the reading divided by the casing acceleration at each sweep "
          "frequency: a least-squares fit of the reading with the casing acceleration shifted to "
          f"baseband by the drive phase and delayed by the low-pass group delay ({1e3 * sw['lowpass_delay_s']:.1f} ms). "
          "H1 is taken at baseband between that signal and 2·Y_cor/Y_act. Grey: below twice the "
          "noise floor measured on a still run.", "", "![Fig 8](fig8.png)", ""]
    L += ["## Fig 6: casing a_y to Δφ, with and without demodulation", "",
          "| | ours | paper |", "|---|---|---|"]
    t = transfer.transmissibility(model, np.array([model.frequencies_hz[0], model.frequencies_hz[2]]),
                                  "ay", demod=False)
    L += [f"| Coriolis-mode resonances | {model.frequencies_hz[0]:.1f}, {model.frequencies_hz[3]:.1f} Hz | 42, 210 Hz |",
          f"| actuation mode | {model.frequencies_hz[2]:.1f} Hz | 88 Hz |",
          f"| |T| at the 42 Hz peak without demodulation | {abs(t[0]):.3g} rad/(m/s²) | (figure only) |",
          f"| |T| at f₃ | {abs(t[1]):.3g} rad/(m/s²) | (figure only) |", "",
          "![Fig 6](fig6.png)", ""]
    L += ["## Fig 9: the disturbance PSDs and the VC curves", "",
          "Welch PSD (1 Hz resolution) of the generated a_y. The VC curves are extended above 100 Hz "
          "with constant band acceleration (see `vmeter.floor`).", "", "![Fig 9](fig9.png)", ""]
    if "designs" in res:
        from vmeter.experiments.design_comparison import markdown_table

        L += ["## Four designs under the five disturbances", "",
              "Single tube, symmetric pair, a pair with a 1 % wall mismatch and that pair on an "
              "isolator: [designs.md](designs.md) (how each is made, the warnings).", ""]
        L += markdown_table(res["designs"]["rows"])
        L += ["", "![Four designs](designs.png)", ""]
    L += ["## Notes", "",
          "* Shapes of the disturbances: experiments 3–5 flat 10–500 Hz; experiments 1 and 2 hold "
          "the fraction (paper model/RMS) / (paper model/RMS of the flat experiments 4, 5) of their "
          "RMS in the flat band (13 %, 73 %) and the rest in a narrow peak at the shaker platform's "
          "25 Hz suspension mode (see `vmeter.experiments.disturbances`). Those two shapes are "
          "fitted to the paper's model column, so for rows 1–2 our Eq 16 matches the paper's model "
          "by construction: only rows 3–5 compare the model with the paper independently.",
          "* Multisines, not random noise: the tone grid puts f₃ a quarter spacing off a tone, so "
          "over each ≈ 20 s measurement period the reading's mean square is exactly Eq 16 for the "
          "tones; with random noise a run of this length scatters by several per cent.",
          f"* Lengths: table runs {rows[0].measure_s:.0f} s each, sweep {sw['duration_s']:g} s "
          f"(full length: {FULL_PERIODS} periods per table run, {SWEEP_DURATION_S:g} s sweep).",
          ""]
    if opt.record:
        L += ["Recordings (full-rate MCAP): `recordings/` in this folder.", ""]
    paper_rows = ", ".join(f"{r.experiment}: {_m(r.measured_rad)}/{_m(r.model_rad)}" for r in TABLE1)
    L += [f"Paper's Table 1 (measured/model, mrad): {paper_rows}.", ""]
    return "\n".join(L)


def table1_json_rows(rows) -> list[dict]:
    """The ``--json`` rows of ``vmeter experiment table1``."""
    keep = ("experiment", "disturbance_rms_m_s2", "measured_rms_rad", "measured_ci95_rad",
            "model_rad", "paper_measured_rad", "paper_model_rad", "measured_no_range_rad",
            "saturated_fraction", "band_fraction", "shape", "measure_s", "recording")
    return [{**{k: r.as_dict()[k] for k in keep}, "agree": r.agree} for r in rows]

