"""The flag of each library parameter: library messages name parameters as Python spells them
(`` `fs_hz` ``, `` `force=True` ``: :mod:`vmeter.errors`); the command line prints the flag
that sets it (``--fs``, ``--force``)."""

from __future__ import annotations

import sys

from vmeter.errors import PARAMETER

#: The flag of each parameter named in library messages, in every command.
FLAGS = {
    "amplitude_m_s2": "--amplitude", "axis": "--axis", "bind": "--bind",
    "compensate": "--compensate", "connect": "--connect", "design": "--design",
    "duration_s": "--duration", "fmt": "--format", "force": "--force", "fs_hz": "--fs",
    "live": "--live", "mapping": "--map", "out": "--out", "out_dir": "--out", "periods": "--periods", "psd": "--psd",
    "read_timeout_s": "--read-timeout", "rms_m_s2": "--rms", "save": "--save",
    "scales": "--scale", "scheduler": "--scheduler",
    "scheduler_timeout_s": "--scheduler-timeout",
    "spawn": "--spawn", "time_column": "--time", "tolerances": "--tolerances", "unit_override": "--unit-override",
    "units": "--unit", "window_s": "--window",
    "workers": "--workers", "youngs_error_rel": "--youngs-error",
}

#: Where a command's flag for a parameter differs from :data:`FLAGS`.
COMMAND_FLAGS = {
    "import": {"out": "--record"},
    "run": {"path": "--out"},
}


def flagged(text: str, command: str | None = None) -> str:
    """``text`` with each parameter it names (:data:`vmeter.errors.PARAMETER`) replaced by the
    flag of ``command`` that sets it; a parameter without a flag keeps its name.

    Examples
    --------
    >>> flagged("`out` x.csv: must end in .mcap (use `force=True`)", "import")
    '--record x.csv: must end in .mcap (use --force)'
    """
    table = FLAGS | COMMAND_FLAGS.get(command or "", {})

    def flag(m):
        name = m.group(1)
        return table.get(name, name + (m.group(2) or ""))

    return PARAMETER.sub(flag, text)


def warner(command: str):
    """A ``warn`` callable for library calls that take one: each warning as one stderr line
    ``vmeter COMMAND: warning: ...`` in flags."""
    def warn(message: str) -> None:
        print(f"vmeter {command}: warning: {flagged(message, command)}", file=sys.stderr)

    return warn
