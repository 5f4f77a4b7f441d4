"""Rerun views of a virtual meter: live (web viewer), native, ``.rrd`` files, recordings.

Only this package knows the entity paths and the blueprint (:mod:`vmeter.view.layout`).

>>> sink = open_view(save="run.rrd")          # doctest: +SKIP
>>> sink.log_model(geometry, freq_hz, t_abs, t_demod_abs, psd_freq_hz, psd, cum_rms)
>>> for block in meter: sink.log_block(block)
>>> sink.close()
"""

from vmeter.model.geometry import TubeGeometry
from vmeter.view.layout import default_blueprint
from vmeter.view.meter_view import MeterView
from vmeter.view.sink import ViewError, ViewSink, open_view, serve_held

__all__ = ["MeterView", "TubeGeometry", "ViewError", "ViewSink", "default_blueprint", "open_view",
           "serve_held"]
