"""vmeter.io: MCAP recordings of a virtual meter (the only package that knows topics and schemas).

* :mod:`vmeter.io.writer`: :class:`Recorder` (meter blocks, or one stream's messages for an
  importer) and :func:`default_recording_path`;
* :mod:`vmeter.io.reader`: :func:`open_recording`, :class:`Recording` (streaming reads) and
  :func:`info`;
* :mod:`vmeter.io.fields`: the one mapping of MeterBlock attributes to message fields;
* :mod:`vmeter.io.schema`: topic names, protobuf schemas, wire codec;
* :mod:`vmeter.io._mcap`: the MCAP writer and the bounded record parsers;
* :mod:`vmeter.io._scan`: the reader's checking and indexing pass.
"""

from vmeter.errors import RecordingError
from vmeter.io.reader import Recording, RecoveredRecordingWarning, info, open_recording
from vmeter.io.writer import Recorder, default_recording_path

__all__ = ["Recorder", "Recording", "RecordingError", "RecoveredRecordingWarning",
           "default_recording_path", "info", "open_recording"]
