"""Errors that the command line turns into one clear line and exit code 2.

A message names a parameter of the library call that failed as Python spells it, in
backquotes: ```fs_hz```, or for a switch ```force=True``` (:data:`PARAMETER`).  The names
are data (:attr:`VmeterError.params`, :func:`params_in`): the command line prints each as its
flag (``--fs``, ``--force``), a script sees the name it passed.
"""

import re

#: A parameter named in a message or note: ```name``` or ```name=True```.
PARAMETER = re.compile(r"`([A-Za-z_][A-Za-z0-9_]*)(=True)?`")


def params_in(text: str) -> tuple[str, ...]:
    """The parameters a message names (:data:`PARAMETER`), each once, in order.

    Examples
    --------
    >>> params_in("`fs_hz` 0: must be a positive number of Hz; or use `force=True`")
    ('fs_hz', 'force')
    """
    return tuple(dict.fromkeys(m.group(1) for m in PARAMETER.finditer(text)))


class VmeterError(Exception):
    """Bad input or usage: a design file, a CSV, a recording, a parameter.

    The message is one line that names what is wrong (the key, the file, the column, the
    parameter in backquotes: :attr:`params`).
    """

    @property
    def params(self) -> tuple[str, ...]:
        """The parameters the message names, in order (:func:`params_in`)."""
        return params_in(str(self))


class DesignError(VmeterError):
    """A design file that cannot describe a meter."""


class DesignWarning(UserWarning):
    """A design the meter runs with less than it describes (e.g. modes it cannot sample)."""


class RecoveredRecordingWarning(UserWarning):
    """A recording was read from a truncated or damaged file: says what was recovered."""


class InputDataError(VmeterError):
    """A data file (CSV, PSD, signal) that cannot be used."""


class RecordingError(VmeterError):
    """A recording that cannot be read: empty, garbage, foreign, wrong schema, missing topic."""


class DiskSpaceError(RecordingError):
    """A recording stopped before its disk filled (:class:`vmeter.io.Recorder`'s reserve): the
    file is complete up to there.  ``data_s`` (data time kept), ``free_bytes`` and
    ``reserve_bytes`` say how far it got."""

    def __init__(self, message: str, *, data_s: float = 0.0, free_bytes: int = 0,
                 reserve_bytes: int = 0):
        super().__init__(message)
        self.data_s, self.free_bytes, self.reserve_bytes = data_s, free_bytes, reserve_bytes


def require(module: str, extra: str, what: str):
    """Import an optional dependency, or fail with one line that names the extra to install.

    Parameters
    ----------
    module : str
        Module to import, e.g. ``"matplotlib.pyplot"``.
    extra : str
        The ``vmeter[...]`` extra that brings it (``plots``, ``dask``, ``formats``).
    what : str
        What needs it, for the message (e.g. ``"the experiment figures"``).

    Returns
    -------
    module
        The imported module.

    Raises
    ------
    VmeterError
        When the module is not installed.
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        dist = module.split(".")[0]
        raise VmeterError(f"{what} needs {dist}, which is not installed "
                          f"(pip install 'vmeter[{extra}]')") from None


#: The longest duration a run may have: its time stamps are int64 nanoseconds (2⁶³ ns is
#: 292 years), in the recordings and in every block.
MAX_DURATION_S = 9.2e9


def check_duration_s(value, what: str = "`duration_s`") -> float:
    """``value`` as a duration in seconds, or one line naming ``what`` is wrong with it.

    Parameters
    ----------
    value : float
        The duration asked for.
    what : str
        Its name in the message: a parameter in backquotes (module docstring), or the
        command line's flag.

    Returns
    -------
    float

    Raises
    ------
    InputDataError
        When it is not a finite number > 0 s, or longer than :data:`MAX_DURATION_S`.
    """
    import math

    v = float(value)
    if not (v > 0 and math.isfinite(v)):
        raise InputDataError(f"{what} {v:g}: must be a positive number of seconds")
    if v > MAX_DURATION_S:
        raise InputDataError(f"{what} {v:g}: longer than {MAX_DURATION_S:g} s (292 years: "
                             "the int64-nanosecond time stamps)")
    return v


def check_relative_error(value, what: str = "`youngs_error_rel`") -> float:
    """``value`` as a stated relative model error in (-0.5, 0.5), or one line naming ``what``
    (as in :func:`check_duration_s`) is wrong with it."""
    import math

    v = float(value)
    if not (math.isfinite(v) and -0.5 < v < 0.5):
        raise InputDataError(f"{what}: must be in (-0.5, 0.5), got {value}")
    return v


#: The largest acceleration (RMS or amplitude) an input may ask for: 1000 g, far beyond any
#: floor or shaker (the paper's disturbances are 0.02-0.15 m/s² RMS); larger ones overflow
#: the squares of the PSDs.
MAX_ACCEL_M_S2 = 1e4


def check_accel_m_s2(value, what: str, zero_ok: bool = False) -> float:
    """``value`` as an acceleration in m/s², or one line naming ``what`` (as in
    :func:`check_duration_s`) is wrong with it.

    It must be finite, > 0 (>= 0 with ``zero_ok``) and at most :data:`MAX_ACCEL_M_S2`.
    """
    import math

    v = float(value)
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise InputDataError(f"{what} {v:g}: must be a finite acceleration "
                             f"{'>= 0' if zero_ok else '> 0'} m/s2")
    if v > MAX_ACCEL_M_S2:
        raise InputDataError(f"{what} {v:g}: more than {MAX_ACCEL_M_S2:g} m/s2 (1000 g)")
    return v
