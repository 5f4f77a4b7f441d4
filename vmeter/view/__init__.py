"""Rerun views of a virtual meter: live (web viewer), native, ``.rrd`` files, recordings.

Only this package knows the entity paths and the blueprint (:mod:`vmeter.view.layout`).

>>> sink = open_view(save="run.rrd")          # doctest: +SKIP
>>> sink.log_model(geometry, freq_hz, t_abs, t_demod_abs, psd_freq_hz, psd, cum_rms)
>>> for block in meter: sink.log_block(block)
>>> sink.close()
"""

import os

# Rerun's native code logs its warnings (e.g. reading a truncated .rrd) to stderr, in its own
# format, from the first import of rerun on; vmeter reports what matters in its own lines.
# The Rust logger reads RUST_LOG when rerun is imported: errors only, unless the user chose.
os.environ.setdefault("RUST_LOG", "error")

from vmeter.model.geometry import TubeGeometry  # noqa: E402  (after RUST_LOG)
from vmeter.view.layout import default_blueprint  # noqa: E402
from vmeter.view.meter_view import MeterView  # noqa: E402
from vmeter.view.sink import ViewError, ViewSink, open_view, serve_held  # noqa: E402

__all__ = ["MeterView", "TubeGeometry", "ViewError", "ViewSink", "default_blueprint", "open_view",
           "serve_held"]
