"""The start-up pause of Python's cyclic garbage collector in a ``vmeter`` process.

A ``vmeter`` process spends its start-up importing numpy, numba and the kernels and loading
numba's cached code: ~10⁵ objects that all live until the process ends.  The collector, left
on, scans them again and again while they pile up (~0.2 s of a warm ``vmeter run --duration 1``)
and once more, several times, when the interpreter shuts down (~0.3 s).  So the command line,
when it owns the process (:func:`vmeter.cli.main` called without arguments), pauses the
collector while it starts up and ends the pause when the work begins: :func:`end_pause` moves
every object alive at that moment into the collector's permanent generation
(:func:`gc.freeze`) — they are never scanned again — and switches collection back on for what
the work allocates.  A run loop (:func:`vmeter.instrument.simulation.run_meter`) ends it after its first
chunk, when numba has loaded its cached kernels; every other command ends it before it starts.

Nothing here changes a result: garbage collection only decides when unreachable reference
cycles are freed.  Outside a paused process (tests, notebooks, library use) both functions do
nothing.

The end of such a process is :func:`leave`: Python's own exit frees every object of every
module one at a time (numpy's, numba's, LLVM's: 30-40 ms of a warm ``vmeter run --duration 1``
here), work the operating system does at once when the process ends.
"""

from __future__ import annotations

import gc
import sys

_paused = False


def pause() -> None:
    """Pause cyclic garbage collection for the process's start-up (if it is on)."""
    global _paused
    if gc.isenabled():
        gc.disable()
        _paused = True


def end_pause() -> None:
    """End the start-up pause, if one is on: freeze what start-up allocated (it lives as long
    as the process) and collect again from here on."""
    global _paused
    if _paused:
        _paused = False
        gc.freeze()
        gc.enable()


def is_paused() -> bool:
    """Whether the start-up pause is on."""
    return _paused


def leave(rc) -> None:
    """End a process the command line owns with exit code ``rc``, without the interpreter's
    teardown when nothing else runs.

    With no other thread alive, the exit handlers run (:mod:`atexit`: logging's, Rerun's
    flush, multiprocessing's), stdout and stderr are flushed and the process ends
    (:func:`os._exit`); if flushing fails (a closed pipe) the code is 120, as Python's own exit
    gives.  With another thread alive (the interpreter would wait for it), or an ``rc`` that is
    not an int, it is :func:`sys.exit`.
    """
    import atexit
    import os
    import threading

    rc = 0 if rc is None else rc
    run_exitfuncs = getattr(atexit, "_run_exitfuncs", None)
    if not isinstance(rc, int) or threading.active_count() > 1 or run_exitfuncs is None:
        sys.exit(rc)
    run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        os._exit(120)
    os._exit(rc)
