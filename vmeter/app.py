"""Application layer: wires a virtual meter to its recording and its views for the commands.

The model, the instrument, the recordings and the views each know only their own part; the
functions here put them together the way ``vmeter run`` and ``vmeter demo`` need (the CLI only
parses arguments and calls these).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vmeter import __version__
from vmeter.errors import VmeterError, check_accel_m_s2, check_duration_s
from vmeter.files import write_npz_atomic
from vmeter.frequency import transfer
from vmeter.frequency.transfer import flat_psd
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import PsdCasing, RunResult
from vmeter.model.design import Design
from vmeter.paper import TABLE1


@dataclass(frozen=True)
class RunRequest:
    """One ``vmeter run``: what to simulate and where its data go."""

    design: Design
    duration_s: float
    flow_kg_s: float = 0.0
    psd: tuple[np.ndarray, np.ndarray] | None = None
    axis: str = "ay"
    seed: int = 0
    realtime: bool = False
    #: MCAP path; None → a new file under recordings/runs/; False → no recording.
    record: Path | None | bool = None
    force: bool = False
    view: dict = field(default_factory=dict)  # keyword arguments of vmeter.view.open_view
    command: str = ""
    chunk_s: float | None = None
    progress: bool | None = None
    fluid_changes: tuple[tuple[float, str], ...] = ()
    kind: str = "run"
    #: Vibration compensation: "off", "model" or "adaptive" (vmeter.instrument.compensation).
    compensate: str = "off"
    #: The compensation filter's model has Young's modulus off by this (a stated mismatch).
    compensate_youngs_error: float = 0.0

    def meter_config(self) -> MeterConfig:
        """The meter's configuration: seed and vibration compensation of this request."""
        from vmeter.instrument.compensation import (
            CompensationConfig,
            mismatched_design,
        )

        e = self.compensate_youngs_error
        md = mismatched_design(self.design, e) if e else None
        return MeterConfig(seed=self.seed,
                           compensation=CompensationConfig(kind=self.compensate, model_design=md))

    def run_params(self) -> dict:
        """The ``run`` part of the recorded configuration."""
        return {
            "duration_s": self.duration_s, "flow_kg_s": self.flow_kg_s, "axis": self.axis,
            "seed": self.seed, "realtime": self.realtime,
            "psd_rms_m_s2": (None if self.psd is None else _psd_rms(*self.psd)),
            "fluid_changes": [list(c) for c in self.fluid_changes],
            "compensate": self.compensate,
            "compensate_youngs_error": self.compensate_youngs_error,
        }

    def config(self, meter: VirtualMeter) -> dict:
        """The full resolved configuration that goes into the recording."""
        from vmeter.io.record_run import run_config

        return run_config(self.design, meter, self.run_params())


def _psd_rms(f, p) -> float:
    return float(np.sqrt(np.trapezoid(p, f)))


class _ViewAdapter:
    def __init__(self, sink):
        self.sink = sink

    def write(self, block):
        self.sink.log_block(block)


def model_curves(model, psd=None, axis: str = "ay", f_max_hz: float = 1000.0):
    """What the views show of the model: T with/without demodulation, PSD, cumulative RMS.

    Parameters
    ----------
    model : ReducedModel
    psd : (f_hz, psd), optional
        Casing acceleration PSD along ``axis`` (the run's input, or a recording's Welch PSD).
    axis : str
    f_max_hz : float
        Upper end of the frequency axis shown.

    Returns
    -------
    dict
        Keyword arguments of :meth:`vmeter.view.ViewSink.log_model`: ``freq_hz``, ``t_abs``,
        ``t_demod_abs`` (|T_Δφ,a0| without/with demodulation, Eq 14, rad per unit
        acceleration), with a PSD ``psd_freq_hz``, ``psd`` and ``cum_rms`` (the cumulative RMS
        of **Δφ**, Eq 16, rad), and ``axis`` and ``raw_amplitude_m`` (the drive amplitude, for
        the raw panel's range).
    """
    f = np.geomspace(5.0, f_max_hz, 1500)
    t_abs = np.abs(transfer.transmissibility(model, f, axis, demod=False))
    t_dem = np.abs(transfer.transmissibility(model, f, axis, demod=True))
    out = {"freq_hz": f, "t_abs": t_abs, "t_demod_abs": t_dem, "axis": axis,
           "raw_amplitude_m": float(model.design.actuator.amplitude_m)}
    if psd is not None:
        fp, pp = (np.asarray(a, dtype=float) for a in psd)
        # Eq 16 over the whole PSD; shown up to f_max_hz (beyond it the demodulated T is ~0)
        cum = transfer.cumulative_sigma_dphi(model, fp, pp, axis, demod=True)
        keep = fp <= f_max_hz
        out.update(psd_freq_hz=fp[keep], psd=pp[keep], cum_rms=cum[keep])
    return out


def recording_model_view(rec, design=None):
    """What a view shows of a recording besides its streams.

    A simulated run: the tube and the model's spectra, the model rebuilt from the design file
    in the recording, the spectra from the Welch PSD (about 1 Hz resolution) of the recorded
    casing acceleration along the run's axis.  An imported log (:func:`vmeter.view.
    show_recording.recording_kind`): its casing acceleration through the one floor-log
    assessment that ``vmeter site`` makes (:func:`vmeter.io.casing_log.read_floor_log`,
    :func:`~vmeter.assessment.floor_log.floor_summary`,
    :func:`~vmeter.assessment.floor_log.assess_design`) for every recorded axis and the
    design, and, for a real meter's log, its output: s1, s2 demodulated offline
    (:func:`vmeter.offline.recording_analysis.sensor_output`) or the recorded reading.

    Parameters
    ----------
    rec : vmeter.io.Recording
        An open recording.
    design : Design, optional
        The design to assess an imported log for (default: the one recorded with it).

    Returns
    -------
    vmeter.view.floor_view.ModelView
        With ``notes`` saying what could not be shown, and why (one line each).
    """
    from vmeter.view.floor_view import ModelView
    from vmeter.view.show_recording import recording_kind

    kind = recording_kind(rec)
    if kind != "run":
        return _imported_log_view(rec, kind, design)
    geometry, curves, notes = _run_model_view(rec)
    return ModelView(geometry=geometry, curves=curves, notes=tuple(notes))


def _run_model_view(rec) -> tuple:
    """A simulated run's tube (or None), its model spectra and the notes."""
    from dsp.spectra import welch_psd
    from vmeter.model.cache import cached_model
    from vmeter.model.design import loads_design
    from vmeter.model.modal import AXES

    notes: list[str] = []
    toml = rec.design_toml
    if not toml:
        return None, {}, notes
    try:
        model = cached_model(loads_design(toml, source="<recording design.toml>"))
        geometry = model.geometry()
    except Exception as exc:  # a view without the tube is still a view
        notes.append("no tube view or model spectra, the recording's design does not build "
                     f"({_first_line(exc)})")
        return None, {}, notes
    run = rec.config.get("run", {}) if isinstance(rec.config, dict) else {}
    axis = run.get("axis") if run.get("axis") in AXES else "ay"
    try:
        psd = None
        try:
            _, a0, fs_hz = rec.acceleration()
        except VmeterError:  # no casing acceleration in the recording
            a0 = None
        if a0 is not None:
            x = np.asarray(a0, dtype=float)[:, AXES.index(axis)]
            if x.size >= 2 and np.any(x):
                psd = welch_psd(x, fs_hz)
        curves = model_curves(model, psd, axis)
    except Exception as exc:  # the time series are still worth showing
        notes.append(f"no model spectra ({_first_line(exc)})")
        curves = {}
    return geometry, curves, notes


def _imported_log_view(rec, kind: str, design=None):
    """:func:`recording_model_view` of a floor log (``kind="floor"``) or a meter's log."""
    from vmeter.assessment.floor_log import assess_design, floor_summary, segment_samples
    from vmeter.io.casing_log import read_floor_log, recorded_axes
    from vmeter.model import build_model
    from vmeter.offline.loading import design_for
    from vmeter.view.floor_view import FloorReport, ModelView, OutputStreams

    notes: list[str] = []
    design = design_for(rec, design, notes)
    try:
        from vmeter.frequency.design_check import check_design

        check_design(design)  # (as every command that loads a design)
        model = build_model(design)
    except VmeterError as exc:
        notes.append(f"no assessment and no model spectra: the design does not build "
                     f"({_first_line(exc)})")
        return ModelView(notes=tuple(notes))
    floor = None
    axes = recorded_axes(rec)
    if axes:
        try:
            specs = read_floor_log(rec, axes, segment_samples(rec.acceleration_rate_hz(),
                                                              [model]))
            short = min(sp.n_samples for sp in specs.values())
            if short < 16:  # (as vmeter site: a PSD needs 16 samples)
                raise VmeterError(f"{rec.path}: only {short} acceleration samples; need at "
                                  "least 16 for a PSD")
            src = rec.config.get("source") if isinstance(rec.config, dict) else None
            what = (f"{src.get('name', rec.path.name)} ({src.get('format', 'imported')})"
                    if isinstance(src, dict) else rec.path.name)
            floor = FloorReport(
                design=design.name, source=what, spectra=specs,
                summaries={a: floor_summary(sp) for a, sp in specs.items()},
                assessments={a: assess_design(sp, model) for a, sp in specs.items()})
        except VmeterError as exc:
            notes.append(f"no floor assessment ({_first_line(exc)})")
    if kind == "floor":
        return ModelView(notes=tuple(notes), floor=floor)
    # a real meter's log: its output, and the model's spectra for the recorded floor
    S = float(transfer.sensitivity(model))
    output, findings, curves = None, [], {}
    try:
        series = None
        if rec.has_stream("sensors") and not rec.has_stream("demod"):
            from vmeter.offline.recording_analysis import sensor_output

            series, _chk, bad = sensor_output(rec, design, model, S)
            if bad is not None:
                findings.append(bad)
        elif rec.has_stream("reading"):
            from vmeter.offline.recording_analysis import recorded_output

            series = recorded_output(rec, design, S)
        if series is not None and series.t_ns.size:
            # the true flow only when the log records one (not the configuration's figure)
            true = series.flow_true_kg_s if rec.has_stream("flow_true") else None
            output = OutputStreams(t_ns=series.t_ns, dphi_rad=series.dphi_rad,
                                   flow_reading_kg_s=series.reading_kg_s, y_act=series.y_act,
                                   y_cor=series.y_cor, flow_true_kg_s=true)
            amp = (series.demodulation or {}).get("y_act_amplitude_m")
            if amp:
                curves["raw_amplitude_m"] = float(amp)
    except VmeterError as exc:
        notes.append(f"no meter output ({_first_line(exc)})")
    run = rec.config.get("run", {}) if isinstance(rec.config, dict) else {}
    axis = (run.get("axis") if isinstance(run, dict) and run.get("axis") in axes
            else "ay" if "ay" in axes else axes[0] if axes else "ay")
    psd = None
    if floor is not None:
        psd = (floor.spectra[axis].f_hz, floor.spectra[axis].psd)
    amp = curves.get("raw_amplitude_m")
    curves = model_curves(model, psd, axis)
    curves["raw_amplitude_m"] = amp if amp else curves["raw_amplitude_m"]
    return ModelView(curves=curves, notes=tuple(notes), floor=floor, output=output,
                     findings=tuple(findings))


def _first_line(exc: Exception) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def execute_run(req: RunRequest) -> tuple[RunResult, VirtualMeter, dict]:
    """Run the meter, record it and view it as the request says.

    Returns the run's result, the meter, and the paths written (``mcap``, ``rrd``).
    """
    meter = VirtualMeter(req.design, req.meter_config())
    casing = None
    if req.psd is not None:
        casing = PsdCasing(req.psd[0], req.psd[1], meter.fs_hz, axis=req.axis, seed=req.seed)
    written: dict[str, Path] = {}
    from vmeter.io.record_run import record_run

    def open_sinks(stack):
        if not (req.view and any(req.view.get(k) for k in ("live", "connect", "spawn", "save"))):
            return []
        from vmeter.view import open_view

        sink = open_view(**req.view)
        stack.callback(sink.close)
        try:
            geometry = meter.model.geometry()
        except Exception:  # a design without a 3D view still gets its plots
            geometry = None
        sink.log_model(geometry, **model_curves(meter.model, req.psd, req.axis),
                       compensation=req.compensate != "off")
        if req.view.get("save"):
            written["rrd"] = Path(req.view["save"])
        return [_ViewAdapter(sink)]

    result, mcap = record_run(
        meter, req.duration_s, run=req.run_params(), record=req.record, kind=req.kind,
        command=req.command, force=req.force, open_sinks=open_sinks,
        flow_kg_s=req.flow_kg_s, casing=casing, chunk_s=req.chunk_s,
        realtime=req.realtime, progress=req.progress, fluid_changes=req.fluid_changes,
    )
    if mcap is not None:
        written = {"mcap": mcap, **written}
    return result, meter, written


def execute_ensemble(design: Design, duration_s: float, flow_kg_s: float = 0.0, psd=None,
                     axis: str = "ay", first_seed: int = 0, n_seeds: int = 4,
                     workers: int | None = None):
    """``vmeter run --seeds N``: the run over seeds first_seed … first_seed + N − 1 on all
    cores (:func:`vmeter.instrument.ensemble.simulate_ensemble`); returns its EnsembleSummary."""
    from vmeter.instrument.ensemble import simulate_ensemble

    seeds = range(int(first_seed), int(first_seed) + int(n_seeds))
    return simulate_ensemble(design, duration_s, flow_kg_s, psd=psd, axis=axis, seeds=seeds,
                             workers=workers)


def save_npz(path: Path, result: RunResult, force: bool = False) -> None:
    """Output-rate series of a run as ``.npz``."""
    path = Path(path)
    if path.exists() and not force:
        raise VmeterError(f"{path} exists; refusing to overwrite it (use `force=True`)")
    if path.suffix != ".npz":
        raise VmeterError(f"`path` {path}: must end in .npz")
    write_npz_atomic(
        path, t_s=result.t_s, reading_kg_s=result.reading_kg_s, dphi_rad=result.dphi_rad,
        flow_true_kg_s=result.flow_true_kg_s, locked=result.locked,
        drive_freq_hz=result.drive_freq_hz, y_act_abs_m=result.y_act_abs_m,
        density_kg_m3=result.density_kg_m3, reading_valid=result.reading_valid,
    )


def print_table(rows, headers, file=sys.stdout) -> None:
    """A plain aligned table."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    for i, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)), file=file)
        if i == 0:
            print("  ".join("-" * w for w in widths), file=file)


def run_demo(duration_s: float = 60.0, rms_m_s2: float = 0.1492, out_dir: Path | None = None,
             live: bool = False, seed: int = 0, file=sys.stdout) -> dict:
    """The main job: the model, Eq 16 for the paper's spectra, and a shaken virtual meter."""
    import time

    from vmeter.model import default_design
    from vmeter.model.cache import cached_model

    def say(*a):
        print(*a, file=file, flush=True)

    check_duration_s(duration_s)
    check_accel_m_s2(rms_m_s2, "`rms_m_s2`")
    if out_dir is None:
        out_dir = Path("out") / time.strftime("demo-%Y%m%d-%H%M%S")
    out_dir = Path(out_dir)
    mcap, rrd = out_dir / "demo.mcap", out_dir / "demo.rrd"
    for p in (mcap, rrd):
        if p.exists():
            raise VmeterError(f"{p} exists; choose another `out_dir`")

    design = default_design()
    model = cached_model(design)  # (bit for bit a fresh build; built and stored on a first run)
    S = transfer.sensitivity(model)
    f3 = transfer.actuation_frequency_hz(model)
    say(f"vmeter {__version__} — virtual Coriolis mass-flow meter: {design.name}, {design.fluid.name}-filled")
    say("\nModes of the tube (FE model reduced to its first modes, Eq 5-6):")
    print_table([(m.index, f"{m.frequency_hz:.2f}", m.plane, m.symmetry, m.role)
                 for m in model.modes[:6]],
                ["mode", "f [Hz]", "plane", "symmetry", "role"], file=file)
    say(f"\nActuation resonance f3 = {f3:.3f} Hz; sensitivity S = {S:.4g} rad·s/kg (Eq 12)")
    say("\nFlow error predicted for the paper's shaker spectra (flat 10-500 Hz along a_y, Eq 16):")
    rows = []
    for row in TABLE1:
        rms, meas, mod = row.disturbance_rms_m_s2, row.measured_rad, row.model_rad
        f, p = flat_psd(rms)
        sig = transfer.sigma_dphi(model, f, p)
        rows.append((f"{rms:.4f}", f"{sig * 1e3:.3f}", f"{mod * 1e3:.3f}", f"{meas * 1e3:.3f}",
                     f"{sig / S * 3.6e6:.3g}"))
    print_table(rows, ["RMS [m/s2]", "ours [mrad]", "paper model", "paper measured",
                       "flow error [g/h]"], file=file)
    say("(experiments 1-2 of the paper were not flat spectra; see `vmeter experiment table1`)")

    f, p = flat_psd(rms_m_s2)
    est = transfer.sigma_dphi(model, f, p)
    say(f"\nRunning the virtual meter for {duration_s:g} s, casing shaken along a_y with "
        f"{rms_m_s2:g} m/s2 RMS (10-500 Hz)" + (" — live, at wall-clock pace" if live else "") + " ...")
    view = {"save": rrd}
    if live:
        view.update(live=True, hold=True)  # the viewer keeps the finished run (serve_held)
    req = RunRequest(design=design, duration_s=duration_s, flow_kg_s=0.0, psd=(f, p), seed=seed,
                     realtime=live, record=mcap, view=view, command="vmeter demo",
                     chunk_s=0.05 if live else None, progress=None, kind="demo")
    result, meter, written = execute_run(req)
    s = result.summary
    measured = s.dphi_rms_rad
    say(f"\n  model estimate (Eq 16)   sigma_dphi = {est * 1e3:.3f} mrad  ->  {est / S:.3g} kg/s "
        f"({est / S * 3.6e6:.3g} g/h)")
    say(f"  virtual meter (measured) RMS dphi  = {measured * 1e3:.3f} mrad  ->  "
        f"{s.reading_rms_error_kg_s:.3g} kg/s ({s.reading_rms_error_kg_s * 3.6e6:.3g} g/h)")
    say(f"  measured / estimate      {measured / est:.3f}   (drive locked at "
        f"{s.lock_time_s if s.lock_time_s is None else round(s.lock_time_s, 2)} s, "
        f"{s.saturated_samples} saturated samples, {s.realtime_factor:.0f}x real time)")
    say("\nWrote:")
    say(f"  {mcap}   full-rate MCAP recording (sensors, drive, casing, demodulator, reading)")
    say(f"  {rrd}    Rerun recording with the vmeter layout")
    say("\nOpen them:")
    bin_ = Path(sys.executable).parent
    say(f"  {bin_ / 'vmeter'} view {mcap}     # serves the Rerun web viewer on 127.0.0.1, prints the URL")
    say(f"  {bin_ / 'rerun'} {rrd}            # native Rerun viewer (needs a display)")
    say(f"  {bin_ / 'vmeter'} info {mcap}     # topics, rates, time range")
    say(f"  {bin_ / 'vmeter'} analyze {mcap}  # offline PSD, VC class, Eq 16 vs measured")
    return {"estimate_rad": est, "measured_rad": measured, "files": written,
            "summary": s.as_dict()}
