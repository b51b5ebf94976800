"""``recover BROKEN -o FIXED``: rewrite the readable part of a broken recording as a valid file.

Schemas, channels, messages and metadata of every complete chunk are copied in order into a
new file with a summary section (ids are remapped; nothing is decoded or changed). A
``recovered`` metadata record says from where, how many messages, and what was unreadable.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from recorder import VERSION
from recorder.logfile import Log, LogError


def recover(src: str | Path, dst: str | Path) -> dict:
    log = Log(src)
    dst = Path(dst)
    if dst.resolve() == Path(src).resolve():
        raise LogError(f"{dst}: recover writes a new file; -o must differ from the input")
    schema_map: dict[int, int] = {}
    chan_map: dict[int, int] = {}
    n = 0
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"swarm-mesh recorder {VERSION} (recover)")
        for rec in log.records():
            if isinstance(rec, Schema) and rec.id not in schema_map:
                schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in chan_map:
                chan_map[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                      schema_map.get(rec.schema_id, 0),
                                                      dict(rec.metadata))
            elif isinstance(rec, Message) and rec.channel_id in chan_map:
                w.add_message(chan_map[rec.channel_id], log_time=rec.log_time, data=rec.data,
                              publish_time=rec.publish_time, sequence=rec.sequence)
                n += 1
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
            elif isinstance(rec, Attachment):
                w.add_attachment(rec.log_time, rec.create_time, rec.name, rec.media_type,
                                 rec.data)
        report = {"source": str(src), "messages": n, "complete_source": log.complete,
                  "problem": log.problem or ""}
        w.add_metadata("recovered", {k: str(v) for k, v in report.items()})
        now = time.time_ns()
        w.add_attachment(now, now, "recovered.json", "application/json",
                         json.dumps(report, indent=1).encode())
        w.finish()
    return report
