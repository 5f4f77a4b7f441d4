"""What the commands share: their work's warnings as one stderr line each."""

from __future__ import annotations

import contextlib
import sys
import warnings


@contextlib.contextmanager
def warning_lines(command: str, design_warnings: bool = False):
    """Context manager printing the warnings raised inside as one stderr line each.

    Every :class:`~vmeter.io.RecoveredRecordingWarning` is shown (a damaged file that was read
    up to its damage); other warnings pass Python's usual filters (library deprecations stay
    hidden) and are shown once each; the meter's "dropping modes above 0.45·fs"
    (:class:`~vmeter.errors.DesignWarning`) only with ``design_warnings`` (a replay or
    analysis rebuilds the recording's meter, which warned when it was made).  The
    parameters a warning names are shown as flags (:func:`vmeter.cli._flags.flagged`).
    """
    from vmeter.cli._flags import flagged
    from vmeter.errors import RecoveredRecordingWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecoveredRecordingWarning)
        if not design_warnings:
            warnings.filterwarnings("ignore", category=UserWarning,
                                    message="dropping modes above")
        try:
            yield
        finally:
            shown = set()
            for w in caught:
                text = " ".join(str(w.message).split())
                if issubclass(w.category, RecoveredRecordingWarning) or text not in shown:
                    shown.add(text)
                    print(f"vmeter {command}: warning: {flagged(text, command)}", file=sys.stderr)
