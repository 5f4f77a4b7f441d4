"""The process pool of ensembles and studies: :func:`process_map`, ``[fn(state, x) for x in
items]`` on several processes, and :func:`start_server`, which starts the workers' server ahead
of the first map.

The workers are processes of a :class:`concurrent.futures.ProcessPoolExecutor` started by the
:data:`START_METHOD` of :mod:`multiprocessing`, never a ``fork`` of the (possibly threaded)
caller.  The forkserver is started once per process with :data:`PRELOAD` imported: the numba
kernels loaded and the default design's model held, which every worker forked from it shares.
It takes about as long to start as a warm ``vmeter`` process; :func:`start_server` starts it
at once, in the background, so that it loads while the caller does its own start-up.  This
module imports only the standard library, so that it can be called before anything heavy.

Stopping: Ctrl-C in the caller (``KeyboardInterrupt``) and the first item that fails stop every
worker at once (they ignore SIGINT themselves and end when the caller tells them, or when the
caller has gone) and the caller sees the one exception.  As with any of :mod:`multiprocessing`'s
start methods but ``fork``, a script that maps must guard its top level with
``if __name__ == "__main__":`` (each worker runs it again as ``__mp_main__``).  Once every
item is in, :func:`process_map` returns without waiting for the idle workers to exit.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time

#: How the workers' processes start: a fork of multiprocessing's forkserver (a single-threaded
#: process started once, with :data:`PRELOAD` imported) where it exists, else a fresh
#: interpreter ("spawn").
START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() \
    else "spawn"
#: What the forkserver imports when it starts, which each worker forked from it then has: the
#: standard library's side of a pool worker (else imported by every worker before its first
#: seed) and the instrument, with a shaken meter's numba kernels loaded and the default
#: design's model held.
PRELOAD = ("concurrent.futures.process", "multiprocessing.popen_forkserver",
           "multiprocessing.sharedctypes", "multiprocessing.synchronize",
           "vmeter.instrument._ensemble_preload")
#: How often a worker checks that its caller still runs (seconds).
_WATCH_S = 0.2


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def start_server() -> None:
    """Start the workers' server now, if this platform has one (``forkserver``), and return at
    once: it imports :data:`PRELOAD` in its own process while the caller goes on, and the first
    :func:`process_map` waits only for what is left of that start.  Nothing happens where the
    server runs already, or where workers are started as fresh interpreters ("spawn")."""
    if START_METHOD == "forkserver":
        import multiprocessing.forkserver

        _context()  # (the preload list, set before the server starts)
        multiprocessing.forkserver.ensure_running()


#: In a worker: what its initializer was given (the function's fixed arguments).
_IN_WORKER: dict = {}


def _context():
    ctx = multiprocessing.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        ctx.set_forkserver_preload(list(PRELOAD))  # (used when the server first starts)
    return ctx


def _watch(stop, parent_pid: int) -> None:
    """In a worker: end this process when the caller sets ``stop`` (a flag in shared memory,
    without a lock: a worker killed while it looks leaves nothing held) or has gone."""
    while not stop.value:
        time.sleep(_WATCH_S)
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            break
        except PermissionError:  # (a pid reused by another user's process: the caller is gone)
            break
    os.kill(os.getpid(), signal.SIGKILL)


def _start_worker(stop, parent_pid: int, setup, setup_args) -> None:
    """A worker's initializer: leave Ctrl-C to the caller, watch it, then ``setup(*args)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch, args=(stop, parent_pid), daemon=True,
                     name="vmeter-ensemble-watch").start()
    _IN_WORKER["state"] = setup(*setup_args) if setup is not None else None


def _call(fn, item):
    try:
        return fn(_IN_WORKER["state"], item)
    finally:  # what the item printed reaches the caller's streams before its result does
        sys.stdout.flush()
        sys.stderr.flush()


def process_map(fn, items, workers: int, setup=None, setup_args=(), on_done=None) -> list:
    """``[fn(state, x) for x in items]`` on ``workers`` processes, in the order of ``items``.

    Parameters
    ----------
    fn : callable
        ``fn(state, item)``, a module-level function (it is pickled by name).
    items : sequence
        Picklable; each goes to the next idle worker.
    workers : int
        Processes (>= 1).
    setup : callable, optional
        Run once in each worker before its first item; its result is the ``state`` handed to
        ``fn`` (None without it).  ``setup_args`` are pickled once per worker.
    on_done : callable, optional
        ``on_done(n_finished)`` in the caller after each item finishes.

    Raises
    ------
    BaseException
        The first item's exception (its own type and message); Ctrl-C in the caller raises
        ``KeyboardInterrupt``.  Either way every worker has been stopped before it is raised.
    """
    import concurrent.futures

    items = list(items)
    if not items:
        return []
    ctx = _context()
    stop = ctx.RawValue("b", 0)
    out = [None] * len(items)
    ex = concurrent.futures.ProcessPoolExecutor(
        max_workers=int(workers), mp_context=ctx, initializer=_start_worker,
        initargs=(stop, os.getpid(), setup, tuple(setup_args)))
    clean = False
    try:
        # SIGINT waits while the workers start (they are started by the submits), so that an
        # interrupt finds each one known to the pool and stopped with it; the pool's threads,
        # started here too, keep it blocked and leave it to this one
        can_mask = hasattr(signal, "pthread_sigmask")
        masked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if can_mask else None
        try:
            futures = {ex.submit(_call, fn, x): i for i, x in enumerate(items)}
        finally:
            if can_mask:
                signal.pthread_sigmask(signal.SIG_SETMASK, masked)
        finished = 0
        for fut in concurrent.futures.as_completed(futures):
            out[futures[fut]] = fut.result()  # the first failure is raised here
            finished += 1
            if on_done is not None:
                on_done(finished)
        clean = True
        return out
    except concurrent.futures.BrokenExecutor:
        raise RuntimeError("an ensemble worker process died") from None
    finally:
        if clean:  # every item is in: the idle workers end on their own, not waited for
            ex.shutdown(wait=False)
        else:  # an error or Ctrl-C: the workers still computing are stopped now
            stop.value = 1
            ex.shutdown(wait=True, cancel_futures=True)


__all__ = ["PRELOAD", "START_METHOD", "default_workers", "process_map", "start_server"]
