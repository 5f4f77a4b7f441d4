"""The one place vmeter's kernels get their decorator: :func:`numba.njit`.

Every kernel in :mod:`dsp._kernels`, :mod:`vmeter.instrument._meter_kernels` and
:mod:`vmeter.instrument._comp_kernels` is written ``@njit(cache=True, ...)``: numba compiles it on
its first call and writes the machine code to its on-disk cache (``__pycache__`` beside the
source, or ``$NUMBA_CACHE_DIR``), so a later process loads it instead of compiling.  numba is
used as it is shipped: its own import, type inference, cache and runtime.
"""

from __future__ import annotations

from numba import njit

__all__ = ["njit"]
