"""Argument types shared by the commands (argparse turns their errors into one usage line,
exit code 2)."""

from __future__ import annotations

import argparse
import sys


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (numpy's seed sequences take no negative one)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid seed {text!r}: an integer >= 0") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"invalid seed {v}: an integer >= 0")
    return v


def youngs_error(value, compensate: str, needs: str = "--compensate model"):
    """``--youngs-error``: a relative error in (-0.5, 0.5), and only with a compensation that
    uses it (``compensate`` not "off": it would be ignored); ``None`` (not given) passes."""
    from vmeter.errors import VmeterError, check_relative_error

    if value is None:
        return None
    check_relative_error(value, "--youngs-error")
    if value and compensate == "off":
        raise VmeterError(f"--youngs-error: needs {needs}")
    return value


def local_workers(n: int, command: str, scheduler: str | None = None) -> int:
    """``--workers n`` of a pool on this machine: refused below 1 and, without a
    ``scheduler``, capped to the cores this process may use, with a one-line note (each
    worker is a process: ``--workers 1000`` would start 1000 of them)."""
    from vmeter.errors import VmeterError
    from vmeter.instrument.pool import default_workers

    if n < 1:
        raise VmeterError(f"--workers {n}: must be >= 1")
    cores = default_workers()
    if scheduler or n <= cores:
        return n
    print(f"vmeter {command}: note: --workers {n}: this process may use {cores} "
          f"{'core' if cores == 1 else 'cores'}; {cores} workers", file=sys.stderr)
    return cores


def scheduler(value: str) -> str:
    """``--scheduler ADDRESS``: refused when empty (an empty address is not "no scheduler");
    the address itself is parsed where the cluster is joined
    (:func:`vmeter.studies.runner.check_scheduler_address`)."""
    import argparse

    if not value.strip():
        raise argparse.ArgumentTypeError("empty address (give tcp://HOST:PORT, or leave "
                                         "--scheduler out for a local cluster)")
    return value.strip()


def seconds(value: str) -> float:
    """A duration flag in seconds: a finite number > 0."""
    import argparse
    import math

    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a number of seconds") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{value}: must be a number of seconds > 0")
    return v


def scheduler_flags(p, help_text: str = "use this Dask scheduler") -> None:
    """Add ``--scheduler`` and ``--scheduler-timeout`` to the parser ``p``."""
    from vmeter.studies.cluster import SCHEDULER_TIMEOUT_S

    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", type=scheduler, help=help_text)
    p.add_argument("--scheduler-timeout", metavar="SECONDS", type=seconds,
                   default=SCHEDULER_TIMEOUT_S,
                   help="how long to wait for the scheduler to answer and for its first worker "
                        f"(default {SCHEDULER_TIMEOUT_S:g} s)")
