"""Errors that the command line turns into one clear line and exit code 2."""


class VmeterError(Exception):
    """Bad input or usage: a design file, a CSV, a recording, a flag.

    The message is one line that names what is wrong (the key, the file, the column).
    """


class DesignError(VmeterError):
    """A design file that cannot describe a meter."""


class InputDataError(VmeterError):
    """A data file (CSV, PSD, signal) that cannot be used."""


class RecordingError(VmeterError):
    """A recording that cannot be read: empty, garbage, foreign, wrong schema, missing topic."""


def require(module: str, extra: str, what: str):
    """Import an optional dependency, or fail with one line that names the extra to install.

    Parameters
    ----------
    module : str
        Module to import, e.g. ``"matplotlib.pyplot"``.
    extra : str
        The ``vmeter[...]`` extra that brings it (``plots``, ``dask``, ``formats``).
    what : str
        What needs it, for the message (e.g. ``"--plot"``).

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
