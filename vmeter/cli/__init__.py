"""Command line: ``vmeter <command> ...``.

Each module in this package registers its sub-commands with ``register(subparsers)``; the
handler it sets (``set_defaults(func=...)``) parses nothing more and calls library functions.
Any :class:`vmeter.errors.VmeterError` becomes one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from vmeter import __version__
from vmeter.errors import VmeterError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``vmeter`` argument parser with every command registered."""
    parser = _Parser(
        prog="vmeter",
        description=(
            "A virtual Coriolis mass-flow meter: how much does floor vibration corrupt the "
            "reading, here, and which design would do better?"
        ),
    )
    parser.add_argument("--version", action="version", version=f"vmeter {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv=None) -> int:
    """Run one ``vmeter`` command; bad input is one line on stderr and exit code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except VmeterError as exc:
        print(f"vmeter {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vmeter {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
