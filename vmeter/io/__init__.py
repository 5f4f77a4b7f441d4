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

__all__ = ["Recorder", "Recording", "RecordingError", "RecoveredRecordingWarning",
           "default_recording_path", "info", "open_recording"]

# loaded on first use: ``vmeter.io.record_run`` (the run path, also for ``run --no-record``) need not
# import the reader, the writer and the MCAP/protobuf parts
_WHERE = {
    "Recording": "vmeter.io.reader",
    "RecoveredRecordingWarning": "vmeter.io.reader",
    "info": "vmeter.io.reader",
    "open_recording": "vmeter.io.reader",
    "Recorder": "vmeter.io.writer",
    "default_recording_path": "vmeter.io.writer",
}


def __getattr__(name):
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
