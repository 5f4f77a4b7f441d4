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
    from vmeter.instrument.simulation import default_workers

    if n < 1:
        raise VmeterError(f"--workers {n}: must be >= 1")
    cores = default_workers()
    if scheduler or n <= cores:
        return n
    print(f"vmeter {command}: note: --workers {n}: this process may use {cores} "
          f"{'core' if cores == 1 else 'cores'}; {cores} workers", file=sys.stderr)
    return cores
