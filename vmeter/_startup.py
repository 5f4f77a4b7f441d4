"""The start-up pause of Python's cyclic garbage collector in a ``vmeter`` process.

A ``vmeter`` process spends its start-up importing numpy, numba and the kernels and loading
numba's cached code: ~10⁵ objects that all live until the process ends.  The collector, left
on, scans them again and again while they pile up (~0.2 s of a warm ``vmeter run --duration 1``)
and once more, several times, when the interpreter shuts down (~0.3 s).  So the command line,
when it owns the process (:func:`vmeter.cli.main` called without arguments), pauses the
collector while it starts up and ends the pause when the work begins: :func:`end_pause` moves
every object alive at that moment into the collector's permanent generation
(:func:`gc.freeze`) — they are never scanned again — and switches collection back on for what
the work allocates.  A run loop (:func:`vmeter.instrument.run.run_meter`) ends it after its first
chunk, when numba has loaded its cached kernels; every other command ends it before it starts.

Nothing here changes a result: garbage collection only decides when unreachable reference
cycles are freed.  Outside a paused process (tests, notebooks, library use) both functions do
nothing.
"""

from __future__ import annotations

import gc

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
