"""An MCAP ``Writer`` whose ``add_message`` costs one ``struct.pack`` instead of six.

The mcap package's ``add_message`` builds a ``Message`` object and writes it field by field
through small helpers: about half of the recorder's time per message. This subclass does the
same bookkeeping (statistics, the chunk's message index and time range, chunk rollover) and
appends the record's bytes in one go, so the file is byte for byte what the stock writer
makes (``tests/test_recorder.py`` checks that). It reaches into the writer's private state,
so it is used only with the mcap releases it was checked against (``TESTED``, the range
pyproject pins); with any other release, or if the private names are gone, ``fast`` is False
and the stock method writes.
"""

from __future__ import annotations

import struct
from importlib.metadata import PackageNotFoundError, version

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

_HEAD = struct.Struct("<BQHIQQ")    # opcode, record length, channel, sequence, log, publish
_PRIVATE = ("_Writer__statistics", "_Writer__chunk_builder", "_Writer__chunk_size",
            "_Writer__finalize_chunk")
TESTED = ("1.5.", "1.6.")           # mcap releases the byte-for-byte test passed on


def tested_mcap() -> bool:
    try:
        return version("mcap").startswith(TESTED)
    except PackageNotFoundError:
        return False


class FastWriter(Writer):
    def start(self, *a, **kw):
        super().start(*a, **kw)
        cb = getattr(self, "_Writer__chunk_builder", None)
        self.fast = (tested_mcap() and all(hasattr(self, n) for n in _PRIVATE)
                     and cb is not None
                     and hasattr(getattr(cb, "record_writer", None), "_buffer"))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0):
        if not getattr(self, "fast", False):
            return super().add_message(channel_id, log_time, data, publish_time, sequence)
        st = self._Writer__statistics
        if st.message_count == 0:
            st.message_start_time = log_time
        elif log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        cb = self._Writer__chunk_builder
        if cb.num_messages == 0:
            cb.message_start_time = log_time
        elif log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        idx = cb.message_indices.get(channel_id)
        if not idx:
            idx = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id,
                                                                records=[])
        buf = cb.record_writer._buffer
        idx.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time,
                             publish_time))
        buf.write(data)
        if buf.tell() > self._Writer__chunk_size:
            self._Writer__finalize_chunk()
