"""The instrument: discrete plant, sensors, drive loop, demodulation — the virtual meter.

The names below load their modules on first use (:func:`lazy_loader.attach`): importing the
light :mod:`vmeter.instrument.block` (the MeterBlock contract, which the recording reader and
writer use) must not import numba and the kernels: that would make ``vmeter info`` much
slower (measured with ``python -X importtime`` and the command's wall time).
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(__name__, submod_attrs={
    "meter": ["MeterConfig", "RunSummary", "VirtualMeter", "kernel_target"],
    "simulation": ["run_meter", "simulate"],
    "ensemble": ["EnsembleSummary", "simulate_ensemble"],
})
