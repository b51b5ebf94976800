"""Sequence-gap accounting per sender: how many messages a stream skipped on the way to us.

A sender numbers its messages 1, 2, 3, ...; a jump from 5 to 8 is two messages the recorder
never saw, and a stream whose first message we see is 7 began with six we missed (lost on
the network or dropped by congestion control). A number that fills an earlier hole arrived
late (reordered: it is no longer missing); one that goes back further is either a restart
(the sender came back and counts from 1 again: counted as a restart, not a loss) or a
duplicate. What a stream lost after its last message seen only its sender can say: its
final word (the broker's ``routed_upto``, the world's run length, the summary's
``status_seq``) closes the stream (``close``), and the messages missing after the last one
seen count as its ``tail``. Pure bookkeeping, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

MAX_HOLES = 4096        # missing numbers remembered per stream (a late one is then not lost)


@dataclass
class StreamCount:
    first: int = 0
    last: int = 0
    received: int = 0
    gaps: int = 0           # missing numbers, the tail included
    tail: int = 0           # of which after the last number seen
    restarts: int = 0
    reordered: int = 0
    holes: set = field(default_factory=set, repr=False)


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
            s = self.streams[(stream, sender)] = StreamCount(first=seq, last=seq, received=1,
                                                             gaps=head)
            if head <= MAX_HOLES:
                s.holes.update(range(1, seq))
            return head
        s.received += 1
        if seq == s.last + 1:
            s.last = seq
            return 0
        if seq > s.last:
            skipped = seq - s.last - 1
            s.gaps += skipped
            if len(s.holes) + skipped <= MAX_HOLES:
                s.holes.update(range(s.last + 1, seq))
            s.last = seq
            return skipped
        if seq in s.holes:
            s.holes.discard(seq)
            s.gaps -= 1
            s.reordered += 1
        elif seq <= 1 or seq < s.last // 2:
            s.restarts += 1
            s.last = seq
            s.holes.clear()
        else:
            s.reordered += 1
        return 0

    def resume(self, stream: str, sender, seq: int) -> None:
        """Take ``seq`` as the start of a new stretch of a stream whose sender was away
        (nothing was sent to it meanwhile, so nothing between is missing)."""
        s = self.streams.get((stream, sender))
        if s is None:
            self.streams[(stream, sender)] = StreamCount(first=seq, last=seq, received=1)
            return
        s.received += 1
        s.last = seq
        s.holes.clear()

    def close(self, stream: str, sender, last_sent: int) -> int:
        """The sender says its last message was ``last_sent``: count what never came after
        the last one we saw (once; returns that tail)."""
        s = self.streams.get((stream, sender))
        if s is None:
            s = self.streams[(stream, sender)] = StreamCount()
        tail = max(0, int(last_sent) - s.last)
        s.gaps += tail - s.tail
        s.tail = tail
        return tail

    @property
    def total_gaps(self) -> int:
        return sum(s.gaps for s in self.streams.values())

    def missing(self, stream: str) -> dict:
        """``{sender: missing numbers}`` of one stream (senders that lost nothing left out)."""
        return {snd: s.gaps for (st, snd), s in self.streams.items() if st == stream and s.gaps}

    def describe(self, stream: str, limit: int = 8) -> list[str]:
        """Which numbers of a stream are missing, per sender, in words (at most ``limit``
        numbers named per sender): ``["agent 3: seq 17, 18", "seq 233 (of 400)"]``."""
        out = []
        for (st, snd), s in sorted(self.streams.items(), key=lambda kv: str(kv[0][1])):
            if st != stream or not s.gaps:
                continue
            nums = sorted(s.holes)
            parts = [", ".join(map(str, nums[:limit])) + (" ..." if len(nums) > limit else "")
                     ] if nums else []
            if s.tail:
                parts.append(f"{s.last + 1}..{s.last + s.tail} (after the last one seen)")
            if len(nums) + s.tail < s.gaps:
                parts.append(f"{s.gaps - len(nums) - s.tail} more")
            who = (f"agent {snd}: " if isinstance(snd, int) else f"{snd}: ") \
                if snd is not None else ""
            out.append(f"{who}seq {'; '.join(p for p in parts if p)}")
        return out

    def by_stream(self) -> dict[str, dict]:
        """``{stream: {"gaps", "tail", "received", "senders", "restarts", "reordered"}}``."""
        out: dict[str, dict] = {}
        for (stream, _), s in self.streams.items():
            o = out.setdefault(stream, {"gaps": 0, "tail": 0, "received": 0, "senders": 0,
                                        "restarts": 0, "reordered": 0})
            o["gaps"] += s.gaps
            o["tail"] += s.tail
            o["received"] += s.received
            o["senders"] += 1
            o["restarts"] += s.restarts
            o["reordered"] += s.reordered
        return out

    def per_sender(self) -> dict[str, dict]:
        """``{"stream/sender": {first, last, received, gaps, ...}}`` for the file's metadata."""
        out = {}
        for (stream, sender), s in sorted(self.streams.items(), key=lambda kv: str(kv[0])):
            d = {k: v for k, v in vars(s).items() if k != "holes"}
            out[f"{stream}/{sender}" if sender is not None else stream] = d
        return out
