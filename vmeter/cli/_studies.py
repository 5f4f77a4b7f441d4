"""What ``vmeter study``, ``site`` and ``optimize`` share: the compensation flags
(``--compensate``, ``--youngs-error``) and the Dask cluster flags (``--scheduler``,
``--workers``)."""

from __future__ import annotations

from vmeter.cli import _args
from vmeter.errors import VmeterError


def compensate_flags(p, default="off") -> None:
    """Add ``--compensate`` and ``--youngs-error`` to the parser ``p`` (``default`` None: the
    study spec's)."""
    p.add_argument("--compensate", choices=["off", "model"], default=default,
                   help="rank with vibration compensation: what the model filter leaves with each "
                        "design's casing accelerometer" + (" (default: the spec's, else off)"
                                                          if default is None else " (default off)"))
    p.add_argument("--youngs-error", type=float, default=None, metavar="REL",
                   help="with --compensate model: the filter's model has Young's modulus off by REL "
                        "(a stated mismatch; default 0)")



def compensation(args, base=None) -> tuple[str | None, float | None]:
    """(``--compensate``, ``--youngs-error``) checked, and against the design ``base`` when
    given (model compensation needs its casing accelerometer)."""
    e = _args.youngs_error(args.youngs_error, args.compensate)
    if args.compensate == "model" and base is not None and base.accelerometer is None:
        raise VmeterError(f"--compensate: design {base.name!r} has no [accelerometer]")
    return args.compensate, e



def cluster_flags(p) -> None:
    """Add ``--scheduler``, ``--scheduler-timeout`` and ``--workers`` to the parser ``p``."""
    _args.scheduler_flags(p)
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")



def check_workers(args, command: str) -> None:
    """``args.workers`` checked and capped to this machine's cores (:func:`_args.local_workers`)."""
    args.workers = _args.local_workers(args.workers, command, args.scheduler)

