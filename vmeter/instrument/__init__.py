"""The instrument: discrete plant, sensors, drive loop, demodulation — the virtual meter.

The heavy parts (numba kernels, scipy) load on first use, so importing the light
:mod:`vmeter.instrument.block` (the MeterBlock contract) stays cheap for the command line.
"""

__all__ = ["EnsembleSummary", "MeterConfig", "RunSummary", "VirtualMeter", "run_meter",
           "simulate", "simulate_ensemble", "kernel_target"]

_WHERE = {
    "MeterConfig": "vmeter.instrument.meter",
    "RunSummary": "vmeter.instrument.meter",
    "VirtualMeter": "vmeter.instrument.meter",
    "run_meter": "vmeter.instrument.simulation",
    "simulate": "vmeter.instrument.simulation",
    "simulate_ensemble": "vmeter.instrument.simulation",
    "EnsembleSummary": "vmeter.instrument.simulation",
    "kernel_target": "vmeter.instrument.meter",
}


def __getattr__(name):
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
