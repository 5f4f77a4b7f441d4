"""Imported by the ensemble's forkserver when it starts (:data:`vmeter.instrument.ensemble.PRELOAD`):
loads a shaken meter's numba kernels and the default design's model into that server, so that
every worker forked from it has them instead of loading them from the caches itself.

Importing this module runs a 16-sample meter of the default design; nothing else imports it.
"""

from vmeter.frequency import transfer
from vmeter.instrument.ensemble import _Job, _warm, hold_model
from vmeter.instrument.meter import MeterConfig
from vmeter.model.cache import cached_model
from vmeter.model.design import default_design


def _load_kernels() -> None:
    """Load them; on any failure leave it to each worker (the server must start regardless:
    multiprocessing's forkserver forgives a preload only an ImportError)."""
    try:
        design = default_design()
        model = cached_model(design)
        hold_model(model)  # the default design's workers share it
        _warm(_Job(design=design, duration_s=0.0, flow_kg_s=0.0, psd=transfer.flat_psd(0.1),
                   axis="ay", config=MeterConfig(), model=model))
    except Exception:  # noqa: BLE001, S110 - only a cost: the workers load the kernels
        pass


_load_kernels()
