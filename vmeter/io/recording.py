"""Former home of the recorder and the reader, kept so that old imports keep working.

Import from :mod:`vmeter.io` (or :mod:`vmeter.io.writer` / :mod:`vmeter.io.reader`) instead.
"""

from vmeter.io.reader import Recording, RecoveredRecordingWarning, info, open_recording
from vmeter.io.writer import Recorder, default_recording_path

__all__ = ["Recorder", "Recording", "RecoveredRecordingWarning", "default_recording_path",
           "info", "open_recording"]
