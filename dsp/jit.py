"""numba for vmeter's kernels (their one import of it), without three start-up probes.

When numba is imported, and when it first builds its registries of implementations (at the
first compilation or cached-kernel load), it imports three optional packages only to learn
whether a feature is available:

- PyYAML, for a ``.numba_config.yaml`` in the working folder;
- cffi, to type cffi functions (cffi then builds a C parser);
- scipy.linalg, whose ``cython_blas`` tells :mod:`numba.np.arraymath` that ``np.dot`` and
  ``np.linalg`` can be compiled.

No vmeter kernel uses any of them, and on a 2-core machine they cost ~0.25 s of a warm
``vmeter run`` (1.30 → 1.03 s, medians of 12 interleaved; the scipy.linalg package alone is
~0.2 s under ``-X importtime``; docs/notes.md, "Performance, round 6").  So every kernel
module takes :func:`njit` from here: the first time, numba is imported and its registries are
built while those packages are hidden from the import system (``sys.modules[name] = None`` makes ``import name`` raise ImportError); then they
are importable again, as before.  Only numba's own record that they were missing stays.

What that means:

- a kernel here cannot call ``np.dot``, ``@`` or ``np.linalg`` (numba would say BLAS needs
  scipy); ``tests/test_jit.py`` keeps the kernels free of them;
- a package already imported is not hidden (numba then sees it as usual), nor is PyYAML when a
  ``.numba_config.yaml`` is in the working folder, nor anything when numba was imported before
  vmeter.
"""

from __future__ import annotations

import os
import sys

#: The optional packages numba probes for at start-up and vmeter's kernels never use.
PROBED = ("yaml", "cffi", "scipy.linalg")


def _import_numba():
    if "numba" in sys.modules:  # loaded before vmeter: leave it as it is
        import numba

        return numba
    hide = [m for m in PROBED if m not in sys.modules]
    if os.path.exists(".numba_config.yaml"):  # numba reads it from the working folder
        hide = [m for m in hide if m != "yaml"]
    for m in hide:
        sys.modules[m] = None
    try:
        import numba
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()  # the registries (numba.np.arraymath probes BLAS)
    finally:
        for m in hide:
            if m in sys.modules and sys.modules[m] is None:
                del sys.modules[m]
    return numba


numba = _import_numba()
njit = numba.njit

__all__ = ["njit", "PROBED"]
