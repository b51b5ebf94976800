"""An MCAP ``Writer`` whose ``add_message`` costs one ``struct.pack`` instead of six.

The mcap package's ``add_message`` builds a ``Message`` object and writes it field by field
through small helpers: about half of the recorder's time per message. This subclass does the
same bookkeeping (statistics, the chunk's message index and time range, chunk rollover) and
appends the record's bytes in one go, so the file is byte for byte what the stock writer
makes (``tests/test_recorder.py`` checks that). It reaches into the writer's private state,
so it is used only with the mcap releases it was checked against (``TESTED``, the range
pyproject pins); with any other release, or if the private names are gone, ``fast`` is False
and the stock method writes.

Why not the stock writer: on mcap 1.6.0 (the newest release) the recorder's whole writer-thread
work per message (``McapLog.write``: decode, JSON, census, scene, ``add_message``) runs at
about 0.78x this writer's rate in-process, and the recorder process saturates about a fifth
lower in ``bench/recorder_throughput.py``. ``python -m recorder.fastwrite`` measures the
in-process figures again (``--reps N``).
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


def _compare(reps: int) -> None:
    """Messages per second, stock vs this writer: ``add_message`` alone (150-byte payloads on
    8 channels, 2 MiB zstd chunks) and the recorder's ``McapLog.write`` (Heartbeats of 48
    senders on ``radio/tx``), ``reps`` alternating rounds each, medians and every value."""
    import io
    import random
    import statistics
    import tempfile
    import time
    from pathlib import Path

    from mcap.writer import CompressionType

    from mesh.codec import encode
    from mesh.keys import Keys
    from mesh.messages import Heartbeat
    from recorder.record import McapLog

    def bare(cls, n=300_000):
        w = cls(io.BytesIO(), compression=CompressionType.ZSTD, chunk_size=2 * 1024 * 1024)
        w.start(profile="", library="bench")
        sid = w.register_schema("s", "jsonschema", b"{}")
        chans = [w.register_channel(f"/t{i}", "json", sid) for i in range(8)]
        r = random.Random(1)
        datas = [r.randbytes(150) for _ in range(1000)]
        t0 = time.perf_counter()
        for i in range(n):
            w.add_message(chans[i & 7], log_time=1_000_000 + i, data=datas[i % 1000],
                          publish_time=i, sequence=i)
        w.finish()
        return n / (time.perf_counter() - t0)

    keys = Keys("bench")
    msgs = [(keys.radio_tx(i % 48), encode(Heartbeat(id=i % 48, seq=i // 48 + 1, t=1.0 + i * 1e-4,
                                                      x=1.0, y=2.0, vx=0.1, vy=0.2, heading=0.3)))
            for i in range(100_000)]

    def recorder(cls):
        with tempfile.TemporaryDirectory() as d:
            lg = McapLog(Path(d) / "bench.mcap", "bench", writer=cls)
            t0 = time.perf_counter()
            for i, (k, b) in enumerate(msgs):
                lg.write(1_000_000_000 + i * 100_000, k, b)
            rate = len(msgs) / (time.perf_counter() - t0)
            lg.finish(0)
        return rate

    print(f"mcap {version('mcap')}")
    for name, f in (("add_message", bare), ("McapLog.write", recorder)):
        res: dict[str, list[float]] = {"stock": [], "fast": []}
        for _ in range(reps):
            res["stock"].append(f(Writer))
            res["fast"].append(f(FastWriter))
        med = {k: statistics.median(v) for k, v in res.items()}
        for k, v in res.items():
            print(f"{name:14s} {k:5s} median {med[k]:8.0f} msg/s  all {[round(x) for x in v]}")
        print(f"{name:14s} stock/fast {med['stock'] / med['fast']:.3f}")


if __name__ == "__main__":
    import argparse
    p = argparse.ArgumentParser(description="stock mcap Writer vs FastWriter, in-process")
    p.add_argument("--reps", type=int, default=5)
    _compare(p.parse_args().reps)
