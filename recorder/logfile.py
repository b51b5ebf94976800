"""Reading a recording back, whole or broken: one sequential pass in file (= receive) order.

A recorder that was SIGKILLed leaves no summary section and maybe half a chunk at the end.
This reader does not need the summary: it walks the records from the start, validating each
chunk's CRC (a corrupt chunk is skipped whole and named), and stops at the first record it
cannot read, saying where and why (``problem``).
Everything in complete chunks before that point is readable; ``recover`` writes it into a
valid file. Anything that is not MCAP at all is a ``LogError`` with a one-line reason.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from mcap.records import (Attachment, Channel, Chunk, Footer, Header, Message, Metadata,
                          Schema)
from mcap.stream_reader import StreamReader, breakup_chunk

MAGIC = b"\x89MCAP0\r\n"


class LogError(Exception):
    """A recording that cannot be read at all (missing, empty, not MCAP)."""


@dataclass
class Entry:
    topic: str
    log_time: int           # ns, receive time
    publish_time: int       # ns, sender's stamp
    sequence: int
    data: bytes

    def json(self) -> dict:
        from recorder.wire import from_json
        return from_json(self.data)


class Log:
    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise LogError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise LogError(f"{self.path}: is a directory, not a recording")
        size = self.path.stat().st_size
        if size == 0:
            raise LogError(f"{self.path}: empty file (0 bytes), not a recording")
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
        if head != MAGIC:
            raise LogError(f"{self.path}: not an MCAP file (it does not start with the MCAP "
                           f"magic bytes)")
        self.size = size
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict] = {}
        self.attachments: list[Attachment] = []
        self.complete = False
        self.problem: str | None = None
        self.header: Header | None = None
        self.skipped_chunks: list[str] = []
        self.orphans = 0            # messages whose channel record was lost with a bad chunk

    # -- the one pass
    def records(self) -> Iterator:
        self.problem = None
        self.skipped_chunks = []
        self.orphans = 0
        with open(self.path, "rb") as f:
            reader = StreamReader(f, validate_crcs=False, emit_chunks=True,
                                  record_size_limit=1 << 30)
            it = iter(reader.records)
            while True:
                try:
                    rec = next(it)
                except StopIteration:
                    break
                except Exception as e:   # truncated, garbage record framing ...
                    at = f.tell()
                    self.problem = (f"unreadable after byte {at} of {self.size} "
                                    f"({type(e).__name__}: {str(e)[:120] or 'truncated'})")
                    break
                if isinstance(rec, Chunk):
                    try:                 # a chunk that fails its CRC or zstd is skipped whole
                        inner = breakup_chunk(rec, validate_crc=True)
                    except Exception as e:
                        self.skipped_chunks.append(
                            f"chunk of {rec.message_start_time}..{rec.message_end_time} ns "
                            f"({type(e).__name__})")
                        continue
                    for r in inner:
                        yield from self._take(r)
                    continue
                yield from self._take(rec)
        if self.header is None:
            raise LogError(f"{self.path}: no MCAP header after the magic bytes "
                           f"({self.problem or 'nothing readable'}): not a recording")
        if self.skipped_chunks and not self.problem:
            self.problem = (f"{len(self.skipped_chunks)} corrupt chunk(s) skipped: "
                            + "; ".join(self.skipped_chunks[:3]))

    def _take(self, rec) -> Iterator:
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
        elif isinstance(rec, Metadata):
            self.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Header):
            self.header = rec
        elif isinstance(rec, Footer):
            self.complete = True
        yield rec

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Entry]:
        """Messages in file order, optionally only those whose channel topic is in ``topics``."""
        want = set(topics) if topics is not None else None
        chans = self.channels
        for rec in self.records():
            if isinstance(rec, Message):
                ch = chans.get(rec.channel_id)
                if ch is None:          # its channel was defined in a skipped chunk
                    self.orphans += 1
                    continue
                if want is None or ch.topic in want:
                    yield Entry(ch.topic, rec.log_time, rec.publish_time, rec.sequence, rec.data)
            elif isinstance(rec, Attachment):
                self.attachments.append(rec)

    def meta_json(self, name: str, field: str = "json"):
        m = self.metadata.get(name)
        if not m or field not in m:
            return None
        try:
            return json.loads(m[field])
        except ValueError:
            return m[field]

    def status_line(self) -> str:
        if self.complete and not self.problem:
            return "complete"
        if self.complete:
            return (f"DAMAGED: {self.problem}"
                    + (f"; {self.orphans} messages on channels defined there were dropped"
                       if self.orphans else ""))
        why = self.problem or "no footer"
        return (f"INCOMPLETE: the recorder did not finish this file; {why}; everything up to "
                f"the last complete chunk was read (python -m recorder recover FILE -o FIXED)")
