"""The one run-and-record path: run a virtual meter and write its recording, with the recorded
configuration built in one place.

``vmeter run`` / ``demo`` (:mod:`vmeter.app`), the paper's experiments
(:mod:`vmeter.experiments.experiment_run`) and ``vmeter replay`` (:mod:`vmeter.offline.replay_meter`) all run
through :func:`record_run`; each gives only its ``run`` parameters (and, for a replay, what it
replays).  The configuration a recording holds is :func:`run_config`: ``design`` (the resolved
design), ``run`` (duration, flow, axis, seed, …), ``meter`` (S, the drive's start frequency and
settings) and ``version``, plus any other keys of a base configuration (e.g. the ``source`` of
an imported log being replayed).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
from pathlib import Path

from vmeter import __version__

__all__ = ["run_config", "record_run"]


def run_config(design, meter, run: dict, *, base: dict | None = None, extra: dict | None = None
               ) -> dict:
    """The full resolved configuration of a run, as recorded.

    Parameters
    ----------
    design : Design
    meter : VirtualMeter
    run : dict
        The run's parameters (``duration_s``, ``flow_kg_s``, ``axis``, ``seed``, ``realtime``,
        ``fluid_changes``, and e.g. ``excitation`` or ``psd_rms_m_s2``).
    base : dict, optional
        A configuration whose other keys are kept (a replayed recording's).
    extra : dict, optional
        Keys added at the top level (e.g. ``replay``).
    """
    cfg = copy.deepcopy(base) if isinstance(base, dict) else {}
    cfg.update({
        "design": design.to_dict(),
        "run": dict(run),
        "meter": {
            "sensitivity_rad_s_kg": meter.sensitivity_rad_s_kg,
            "drive_frequency_hz": meter.f_drive0_hz,
            "drive": dataclasses.asdict(meter.config.drive),
            "density_calibration": meter.density_calibration.as_dict(),
            "drive_gain_band_rel": meter.config.drive_gain_band_rel,
            "compensation": meter.config.compensation.as_dict(),
        },
        "version": __version__,
    })
    cfg.update(extra or {})
    return cfg


def record_run(meter, duration_s: float, *, run: dict, record=None, kind: str = "run",
               command: str = "", force: bool = False, base: dict | None = None,
               extra: dict | None = None, sinks: tuple = (), refuse: Path | None = None,
               open_sinks=None, **run_meter_kw):
    """Run ``meter`` for ``duration_s`` (:func:`vmeter.instrument.simulation.run_meter`) and record it.

    Parameters
    ----------
    record : path-like, None or False
        The recording: a path, None (or True) for a new file under recordings/runs/
        (:func:`vmeter.io.default_recording_path` of ``kind``), False for none.
    run, base, extra
        The recorded configuration (:func:`run_config`).
    sinks : tuple
        Further sinks (views) beside the recorder.
    open_sinks : callable, optional
        ``open_sinks(stack) -> list`` of further sinks, called once the recording exists (its
        folder too), with the ``contextlib.ExitStack`` that closes them after the run.
    refuse : Path, optional
        A file the recording must not be (the recording being replayed).
    **run_meter_kw
        ``flow_kg_s``, ``casing``, ``chunk_s``, ``realtime``, ``progress``, ``on_block``,
        ``fluid_changes`` of ``run_meter``.

    Returns
    -------
    (RunResult, Path or None)
        The run and the recording written.
    """
    from vmeter.errors import RecordingError
    from vmeter.instrument.meter import kernel_target
    from vmeter.instrument.simulation import run_meter

    seed = int(run.get("seed", 0) or 0)
    cfg = run_config(meter.design, meter, run, base=base, extra=extra)
    json.dumps(cfg, default=str)  # fail before creating a file
    written = None
    with contextlib.ExitStack() as stack:
        all_sinks = list(sinks)
        if record is not False:
            from vmeter.io import Recorder, default_recording_path  # not for --no-record

            path = default_recording_path(kind) if record in (None, True) else Path(record)
            if refuse is not None and path.resolve() == Path(refuse).resolve():
                raise RecordingError(f"{path}: is the recording being replayed; refusing to "
                                     "overwrite it")
            from vmeter.io.schema import COMPENSATION, STREAMS

            # the compensation topics only when the meter compensates (else they would be
            # listed, empty, by every reader)
            streams = [s for s in STREAMS if meter.compensates or s not in COMPENSATION]
            rec = Recorder(path, config=cfg, design_toml=meter.design.to_toml(), seed=seed,
                           command=command, force=force, kernel_target=kernel_target(),
                           streams=streams)
            stack.callback(rec.close)
            all_sinks.insert(0, rec)
            written = path
        if open_sinks is not None:
            try:
                all_sinks += list(open_sinks(stack))
            except BaseException:  # (e.g. no room for the .rrd) the run never started: its
                if written is not None:  # recording, still empty, goes too
                    with contextlib.suppress(Exception):  # (the first error is the one told)
                        rec.close(discard=True)
                raise
        result = run_meter(meter, duration_s, sinks=tuple(all_sinks), **run_meter_kw)
    return result, written
