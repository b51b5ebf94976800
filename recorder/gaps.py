"""Sequence-gap accounting per sender: how many messages a stream skipped on the way to us.

A sender numbers its messages 1, 2, 3, ...; a jump from 5 to 8 is two messages the recorder
never saw, and a stream whose first message we see is 7 began with six we missed (lost on
the network or dropped by congestion control). A number that goes back is
either a restart (the sender came back and counts from 1 again: counted as a restart, not a
loss) or a duplicate/out-of-order arrival. Pure bookkeeping, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class StreamCount:
    first: int = 0
    last: int = 0
    received: int = 0
    gaps: int = 0
    restarts: int = 0
    reordered: int = 0


class GapTracker:
    def __init__(self):
        self.streams: dict[tuple[str, object], StreamCount] = {}

    def observe(self, stream: str, sender, seq: int, from_one: bool = True) -> int:
        """Take one sequence number; returns how many were skipped just before it.
        ``from_one``: the sender numbers this stream from 1, so a first number above 1 means
        we missed its beginning (not so for numbers that are someone else's clock)."""
        s = self.streams.get((stream, sender))
        if s is None:
            head = max(0, seq - 1) if from_one else 0
            self.streams[(stream, sender)] = StreamCount(first=seq, last=seq, received=1,
                                                         gaps=head)
            return head
        s.received += 1
        if seq == s.last + 1:
            s.last = seq
            return 0
        if seq > s.last:
            skipped = seq - s.last - 1
            s.gaps += skipped
            s.last = seq
            return skipped
        if seq <= 1 or seq < s.last // 2:
            s.restarts += 1
            s.last = seq
        else:
            s.reordered += 1
        return 0

    @property
    def total_gaps(self) -> int:
        return sum(s.gaps for s in self.streams.values())

    def by_stream(self) -> dict[str, dict]:
        """``{stream: {"gaps", "received", "senders", "restarts", "reordered"}}``."""
        out: dict[str, dict] = {}
        for (stream, _), s in self.streams.items():
            o = out.setdefault(stream, {"gaps": 0, "received": 0, "senders": 0, "restarts": 0,
                                        "reordered": 0})
            o["gaps"] += s.gaps
            o["received"] += s.received
            o["senders"] += 1
            o["restarts"] += s.restarts
            o["reordered"] += s.reordered
        return out

    def per_sender(self) -> dict[str, dict]:
        """``{"stream/sender": {first, last, received, gaps, ...}}`` for the file's metadata."""
        return {f"{stream}/{sender}" if sender is not None else stream: vars(s).copy()
                for (stream, sender), s in sorted(self.streams.items(), key=lambda kv: str(kv[0]))}
