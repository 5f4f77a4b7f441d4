"""Test helper: copy an MCAP recording keeping only some topics (a lab log of a real meter or
a floor survey), written with the mcap library's own reader and writer."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer


def strip_recording(src, dst, topics, *, config: dict | None = None,
                    keep_design: bool = True) -> Path:
    """Copy ``src`` to ``dst`` with only ``topics``; the ``vmeter`` metadata's config replaced
    by ``config`` (default: the design and a ``source`` entry only, no run, meter or drive)."""
    dst = Path(dst)
    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = list(reader.iter_attachments()) if keep_design else []
        old = json.loads(meta.get("vmeter", {}).get("config_json", "{}"))
        cfg = config if config is not None else {
            "design": old.get("design"),
            "source": {"file": str(src), "format": "mcap (stripped by the test)",
                       "mapping": {t: t for t in topics}}}
        with open(dst, "wb") as out:
            w = Writer(out, compression=CompressionType.ZSTD)
            w.start(profile="", library="test-strip")
            sid, cid = {}, {}
            for ch in summary.channels.values():
                if ch.topic not in topics:
                    continue
                sch = summary.schemas[ch.schema_id]
                if sch.id not in sid:
                    sid[sch.id] = w.register_schema(sch.name, sch.encoding, sch.data)
                cid[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid[sch.id],
                                                dict(ch.metadata))
            for name, m in meta.items():
                if name == "vmeter":
                    m = {**m, "config_json": json.dumps(cfg)}
                    if "crc32" in m:  # a reader that checks the metadata's CRC (io split)
                        from vmeter.io.writer import metadata_crc

                        m["crc32"] = metadata_crc(m)
                w.add_metadata(name, m)
            for a in atts:
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
            for _schema, ch, msg in reader.iter_messages(topics=list(topics)):
                w.add_message(cid[ch.id], msg.log_time, msg.data, msg.publish_time,
                              msg.sequence)
            w.finish()
    return dst
