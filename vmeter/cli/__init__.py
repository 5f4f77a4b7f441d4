"""Command line: ``vmeter <command> ...``.

Each module in this package registers its sub-commands with ``register(subparsers)``; the
handler it sets (``set_defaults(func=...)``) parses nothing more and calls library functions.
Any :class:`vmeter.errors.VmeterError` becomes one line on stderr and exit code 2, the
parameters it names shown as the flags that set them (:mod:`vmeter.cli._flags`).

When :func:`main` owns the process, SIGTERM ends a command the way Ctrl-C (SIGINT) does: it
raises :class:`Terminated` in the main thread, the writers' cleanup runs (a recording is
finished up to there, an import's temporary file is removed, every claim is released) and the
command ends with one line and exit code 143; a second SIGTERM ends the process at once.

The ``vmeter`` script (:func:`entry`) ends with the interpreter's own shutdown
(``sys.exit(main())``): exit handlers run, open files and sinks are closed by their own code.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import signal
import sys

from vmeter import __version__
from vmeter.errors import VmeterError

#: A negative number in any notation (``-1``, ``-.5``, ``-4.e-1``, ``-1e-3``).  argparse takes
#: ``-1e-3`` for an unknown option; after an option (``--flow -1e-3``) it is passed attached
#: (``--flow=-1e-3``), the form argparse reads as that option's value.
_NEGATIVE_NUMBER = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$")


def _attach_negative_numbers(words):
    """``words`` with each negative number that follows a long option attached to it."""
    out = []
    for w in words:
        if out and _NEGATIVE_NUMBER.match(w) and out[-1].startswith("--") and out[-1] != "--" \
                and "=" not in out[-1] and "--" not in out[:-1]:
            out[-1] = f"{out[-1]}={w}"
        else:
            out.append(w)
    return out


class _Parser(argparse.ArgumentParser):
    def parse_known_args(self, args=None, namespace=None):
        words = sys.argv[1:] if args is None else list(args)
        return super().parse_known_args(_attach_negative_numbers(words), namespace)

    def error(self, message):  # usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


#: The module of each command (``vmeter <command>``, one module per command, named after it;
#: ``import`` is a keyword, hence ``import_``): a command line that names one imports and
#: registers only its module (the others' imports would slow its start); help, a bad command
#: and ``--version`` get the full parser.  tests/test_cli_run.py checks it against the modules.
COMMANDS = {
    "analyze": "analyze", "demo": "demo", "experiment": "experiment", "import": "import_",
    "info": "info", "modes": "modes", "response": "response", "estimate": "estimate",
    "replay": "replay", "run": "run", "study": "study", "site": "site", "optimize": "optimize",
    "view": "view",
}


class Terminated(BaseException):
    """SIGTERM, raised in the main thread (a BaseException, as KeyboardInterrupt: ``except
    Exception`` does not swallow it)."""


def _on_sigterm(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second one ends the process at once
    raise Terminated()


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``vmeter`` argument parser with every command registered (only ``command``'s module
    when one of :data:`COMMANDS` is given)."""
    parser = _Parser(
        prog="vmeter",
        description=(
            "A virtual Coriolis mass-flow meter: how much does floor vibration corrupt the "
            "reading, here, and which design would do better?"
        ),
    )
    parser.add_argument("--version", action="version", version=f"vmeter {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    if command in COMMANDS:
        names = [COMMANDS[command]]
    else:  # help lists the commands in the table's order
        names = list(dict.fromkeys([*COMMANDS.values(),
                                    *sorted(m.name for m in pkgutil.iter_modules(__path__))]))
    for name in names:
        if name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def entry() -> None:
    """The ``vmeter`` script and ``python -m vmeter.cli``: :func:`main`, its return value the
    exit code of a normal interpreter shutdown.

    A reader that closed its end of stdout early (``vmeter ... | head``) ends the output, not
    the exit code: stdout is pointed at the null device, as the :mod:`signal` documentation
    advises, so the shutdown's flush has nowhere to fail."""
    rc = main()
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _stdout_to_devnull()
    sys.exit(rc)


def _stdout_to_devnull() -> None:
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def main(argv=None) -> int:
    """Run one ``vmeter`` command; bad input is one line on stderr and exit code 2.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``vmeter`` (default: ``sys.argv[1:]``).
    """
    own_process = argv is None
    if own_process:
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _main(argv)
    except Terminated:  # (before a command started)
        print("vmeter: terminated", file=sys.stderr)
        return 143
    finally:
        if own_process:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _main(argv) -> int:
    words = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(words[0] if words and words[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except VmeterError as exc:
        from vmeter.cli._flags import flagged

        print(f"vmeter {args.command}: error: {flagged(str(exc), args.command)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vmeter {args.command}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"vmeter {args.command}: terminated", file=sys.stderr)
        return 143
    except BrokenPipeError:
        if argv is None:
            _stdout_to_devnull()
        return 0
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
