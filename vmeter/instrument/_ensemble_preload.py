"""Imported by the ensemble's forkserver when it starts (:data:`vmeter.instrument.ensemble.PRELOAD`):
loads a shaken meter's numba kernels into that server, so that every worker forked from it has
them loaded instead of loading them from numba's cache itself.

Importing this module runs a 16-sample meter of the default design; nothing else imports it.
"""

from vmeter.frequency import transfer
from vmeter.instrument.ensemble import _Job, _warm
from vmeter.instrument.meter import MeterConfig
from vmeter.model.cache import cached_model
from vmeter.model.design import default_design


def _load_kernels() -> None:
    design = default_design()
    _warm(_Job(design=design, duration_s=0.0, flow_kg_s=0.0, psd=transfer.flat_psd(0.1),
               axis="ay", config=MeterConfig(), model=cached_model(design)))


_load_kernels()
