"""Joining a Dask cluster: a local one, or a scheduler whose address is checked and which must
answer, and have a worker, within a deadline (``scheduler``, ``scheduler_timeout_s``).

Light to import (``distributed`` is imported when a cluster is joined): the command line reads
its defaults when it builds its parsers.
"""

from __future__ import annotations

import contextlib
import logging
import math

from vmeter.errors import VmeterError, require


class StudyRunError(VmeterError):
    """A study that cannot run: no scheduler, a results file from another study, …"""


#: How long a command waits for a scheduler to answer and for its first worker, seconds
#: (``scheduler_timeout_s``).
SCHEDULER_TIMEOUT_S = 30.0
#: Dask comm schemes that reach a scheduler in another process (``inproc://`` reaches only one
#: in this same process).
REMOTE_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def check_scheduler_address(address: str) -> str:
    """``address`` as Dask parses it (``host:port`` is ``tcp://host:port``), or one line
    naming what is wrong with it (:class:`StudyRunError`).

    Parsed with Dask's own comm parsing (``distributed.comm.parse_address`` and
    ``parse_host_port``); the scheme must be one of :data:`REMOTE_SCHEMES`, the host given and
    the port in 1..65535.
    """
    comm = require("distributed.comm", "dask", "`scheduler`")
    text = str(address).strip()
    if not text:
        raise StudyRunError("`scheduler`: empty address (give tcp://HOST:PORT, or None for a "
                            "local cluster)")
    try:
        scheme, loc = comm.parse_address(text)
    except ValueError as exc:
        raise StudyRunError(f"`scheduler` {text}: not a Dask address ({exc})") from None
    if scheme not in REMOTE_SCHEMES:
        raise StudyRunError(f"`scheduler` {text}: {scheme}:// does not reach a Dask scheduler "
                            f"of another process (use {', '.join(REMOTE_SCHEMES)}://HOST:PORT)")
    if scheme == "ucx":
        return f"{scheme}://{loc}"
    try:
        host, port = comm.parse_host_port(loc)
    except ValueError as exc:
        raise StudyRunError(f"`scheduler` {text}: not a Dask address ({exc})") from None
    if not host or not isinstance(port, int) or not 0 < port < 65536:
        raise StudyRunError(f"`scheduler` {text}: needs a host and a port in 1..65535 "
                            "(tcp://HOST:PORT)")
    return f"{scheme}://{loc}"


def _identity(address: str, timeout_s: float):
    """The scheduler's answer to Dask's ``identity`` request, within ``timeout_s``."""
    import asyncio

    comm = require("distributed.comm", "dask", "`scheduler`")

    async def ask():
        c = await comm.connect(address, timeout=timeout_s)
        try:
            await c.write({"op": "identity"})
            return await c.read()
        finally:
            c.abort()

    return asyncio.run(asyncio.wait_for(ask(), timeout_s))


def probe_scheduler(address: str, scheduler_timeout_s: float = SCHEDULER_TIMEOUT_S) -> dict:
    """Ask the Dask scheduler at ``address`` who it is, within ``scheduler_timeout_s``.

    Returns
    -------
    dict
        Its identity (``type`` ``"Scheduler"``, ``workers``, ...).

    Raises
    ------
    StudyRunError
        One line: nothing answers there, something that is not a Dask scheduler does (a web
        server, a silent service), or no answer within ``scheduler_timeout_s``.
    """
    try:
        reply = _identity(address, scheduler_timeout_s)
    except TimeoutError:
        raise StudyRunError(f"`scheduler` {address}: no Dask scheduler answered within "
                            f"{scheduler_timeout_s:g} s (`scheduler_timeout_s`)") from None
    except OSError as exc:
        raise StudyRunError(f"`scheduler` {address}: cannot connect "
                            f"({' '.join(str(exc).split())})") from None
    except Exception:  # noqa: BLE001 - what answered is not a Dask scheduler (any decode error)
        reply = None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise StudyRunError(f"`scheduler` {address}: what answers there is not a Dask "
                            "scheduler")
    return reply


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2,
                scheduler_timeout_s: float = SCHEDULER_TIMEOUT_S):
    """A ``distributed.Client``: connected to ``scheduler`` or to a new local cluster.

    A ``scheduler`` address is checked (:func:`check_scheduler_address`), asked who it is
    (:func:`probe_scheduler`) and connected to, each within ``scheduler_timeout_s``; a scheduler with no
    worker is a :class:`StudyRunError` once ``scheduler_timeout_s`` has passed without one joining.  The
    local cluster has ``workers`` worker processes with one thread each (the per-point work is
    single-threaded numpy; BLAS is limited to one thread per process) and no dashboard (the
    scheduler's HTTP server listens on a free port of the loopback).  A
    Ctrl-C inside closes the client and cluster without their shutdown errors.
    """
    distributed = require("distributed", "dask", "vmeter study")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster
    if not (scheduler_timeout_s > 0 and math.isfinite(scheduler_timeout_s)):
        raise StudyRunError(f"`scheduler_timeout_s` {scheduler_timeout_s:g}: must be a number of seconds > 0")

    if scheduler is not None:
        address = check_scheduler_address(scheduler)
        probe_scheduler(address, scheduler_timeout_s)
        try:
            client = Client(address, timeout=f"{scheduler_timeout_s}s")
        except (OSError, TimeoutError) as exc:
            raise StudyRunError(f"`scheduler` {address}: cannot connect ({exc})") from None
        with _quiet_on_interrupt([client]):
            try:
                client.wait_for_workers(1, timeout=scheduler_timeout_s)
            except TimeoutError:
                raise StudyRunError(f"`scheduler` {address}: the scheduler has no workers "
                                    f"(none joined within {scheduler_timeout_s:g} s, "
                                    "`scheduler_timeout_s`)") from None
            yield client
        return
    if workers < 1:
        raise StudyRunError(f"`workers`: must be >= 1, got {workers}")
    parts: list = []  # the cluster, then its client
    with _quiet_on_interrupt(parts):
        with _interrupt_deferred():  # a cluster half started cannot be closed: Ctrl-C waits
            # (distributed's HTTP server runs even without a dashboard: on a free port of
            # the loopback, not on 8787 of every interface, where another cluster may be)
            parts.append(LocalCluster(n_workers=workers, threads_per_worker=1,
                                      processes=True, dashboard_address="127.0.0.1:0",
                                      silence_logs=logging.CRITICAL))
            parts.append(Client(parts[0]))
        yield parts[1]


@contextlib.contextmanager
def _interrupt_deferred():
    """Hold a Ctrl-C (SIGINT) that arrives inside until the end, then raise it: a
    ``LocalCluster`` interrupted while its workers start can be closed neither by us nor by
    Dask's exit handler (which then prints its failure).  Only in the main thread (the one
    that receives signals)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    previous = signal.signal(signal.SIGINT, lambda *_: got.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if got:
        raise KeyboardInterrupt


@contextlib.contextmanager
def _quiet_on_interrupt(parts: list):
    """Close the Dask ``parts`` (a cluster, its client: the list may still fill inside) at the
    end, last first; after a Ctrl-C quietly: Dask's loggers are silenced and the errors of an
    interrupted shutdown dropped, so the command's one ``interrupted`` line is all that shows."""
    try:
        yield
    except KeyboardInterrupt:
        for name in ("distributed", "tornado", "asyncio"):
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)
        for part in reversed(parts):
            try:
                part.close()
            except BaseException:  # noqa: BLE001, S110 - leaving on the interrupt anyway
                pass
        raise
    except BaseException:
        _close(parts)
        raise
    _close(parts)


def _close(parts: list) -> None:
    for part in reversed(parts):
        part.close()
