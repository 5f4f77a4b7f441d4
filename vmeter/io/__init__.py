"""vmeter.io: MCAP recordings of a virtual meter (the only package that knows topics and schemas).

* :mod:`vmeter.io.writer`: :class:`Recorder` (meter blocks, or one stream's messages for an
  importer) and :func:`default_recording_path`;
* :mod:`vmeter.io.reader`: :func:`open_recording`, :class:`Recording` (streaming reads) and
  :func:`info`;
* :mod:`vmeter.io.fields`: the one mapping of MeterBlock attributes to message fields;
* :mod:`vmeter.io.schema`: topic names, protobuf schemas and message classes, the packed-array
  codec of the full-rate streams;
* :mod:`vmeter.io._mcap`: the reader's bounded MCAP record parsers (files are written by
  :class:`mcap.writer.Writer`);
* :mod:`vmeter.io._scan`: the reader's checking and indexing pass.

The reader's and the writer's names load their modules on first use
(:func:`lazy_loader.attach`): ``vmeter.io.record_run``, on the path of every ``vmeter run``
(``--no-record`` too), must not import the reader, the writer and the MCAP/protobuf parts
(a large part of that command's time budget, measured with ``python -X importtime``).

``docs/design/recording.md`` gives the format and why each part is what it is.
"""

import lazy_loader

from vmeter.errors import RecordingError as RecordingError

__getattr__, _lazy_dir, _lazy_all = lazy_loader.attach(__name__, submod_attrs={
    "reader": ["Recording", "RecoveredRecordingWarning", "info", "open_recording"],
    "writer": ["Recorder", "default_recording_path"],
})
__all__ = sorted([*_lazy_all, "RecordingError"])


def __dir__():
    return sorted(set(globals()) | set(__all__))
