"""vmeter — a virtual Coriolis mass-flow meter.

How much does floor vibration corrupt a Coriolis meter's reading, here, and which design would
do better?  The Python API (the command line ``vmeter`` calls the same modules):

* :func:`load_design` — a meter design (TOML file, or the paper-like default meter);
* :class:`Model` — its frequency-domain model: the modes, S (Eq 12), T_Δφ,a0 (Eq 14) and the
  RMS phase error σ_Δφ of a floor PSD (Eq 16);
* :func:`run` — the meter in the time domain: arrays of time, Δφ, reading, … and a summary;
* :func:`open_recording` — a recording (MCAP) for streaming reads;
* :func:`import_file` — a foreign measurement file (CSV, WAV, TDMS, UFF, HDF5, MCAP) into a
  recording;
* :func:`analyze` — what a recording shows: vibration class, reading error, Eq 16, sweeps;
* :func:`site` — a floor's vibration class and the flow error it causes per design.

Examples
--------
>>> import vmeter
>>> m = vmeter.Model()
>>> m
Model('paper-like tube-window', fluid 'air', 0 kg/s, 12 modes)
>>> f"S = {m.sensitivity():.4g} rad·s/kg at {m.actuation_frequency_hz():.1f} Hz"
'S = 92.44 rad·s/kg at 88.0 Hz'
"""

from vmeter.api import Model, analyze, import_file, load_design, open_recording, run, site

__version__ = "0.1.0"

__all__ = ["Model", "analyze", "import_file", "load_design", "open_recording", "run", "site"]
