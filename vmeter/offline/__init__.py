"""Offline work on recordings: analyse what a recorded (or imported) run did, and replay its
casing motion through another virtual meter.

* :mod:`vmeter.offline.loading` — what the analysis reads from a recording, block by block;
* :mod:`vmeter.offline.sweep_analysis` — sweep laws, chirp detection, the Fig 8 inputs;
* :mod:`vmeter.offline.recording_analysis` — :func:`analyze` (streaming; demodulates a real meter's
  s1, s2 when there is no demodulated stream);
* :mod:`vmeter.offline.analysis_figures` — PNG figures;
* :mod:`vmeter.offline.replay_meter` — :func:`replay`.
"""

from vmeter.offline.analysis_figures import sweep_figure, write_figures
from vmeter.offline.loading import meter_model, recorded_design, recorded_design_or
from vmeter.offline.recording_analysis import (
    FIT_BAND_HZ,
    analyze,
    analyze_many,
    demodulate_sensors,
    sweep_dict,
    table_rows,
    to_json,
)
from vmeter.offline.replay_meter import ReplayResult, replay, resample_accel
from vmeter.offline.sweep_analysis import SweepLaw, detect_sweep, sweep_from_config

__all__ = ["FIT_BAND_HZ", "analyze", "analyze_many", "demodulate_sensors", "sweep_dict",
           "table_rows", "to_json", "sweep_figure", "write_figures", "meter_model",
           "recorded_design", "recorded_design_or", "ReplayResult", "replay", "resample_accel",
           "SweepLaw", "detect_sweep", "sweep_from_config"]
