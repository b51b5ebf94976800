"""The neighbour table: what an agent knows about the agents it has heard from.

Entries expire when a neighbour has been silent for longer than ``timeout`` (crashed, hung,
out of range or partitioned): the agent then stops using its last word. Time is passed in,
so the table is a pure data structure.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Neighbour:
    id: int
    seq: int
    sent_t: float       # sender's stamp
    heard_t: float      # our receive time
    x: float
    y: float
    vx: float
    vy: float
    heading: float
    ext: dict
    delay: float = 0.0  # s, the channel delay the radio gave this packet

    def staleness(self, now: float, grace: float) -> float:
        """How much older this report is than a fresh one would be (s): its age beyond its
        channel delay and ``grace`` (the receiver's own tick period)."""
        return max(0.0, now - self.sent_t - self.delay - grace)


class NeighbourTable:
    def __init__(self, own_id: int, timeout: float = 0.6):
        self.own = own_id
        self.timeout = timeout
        self.table: dict[int, Neighbour] = {}
        self.dropped: list[tuple[int, float]] = []   # (id, time) of expiries, for reports
        self.gaps = 0                                 # missing sequence numbers seen
        self.stale = 0                                # out-of-order / duplicate packets

    def update(self, hb, now: float, delay: float = 0.0) -> bool:
        """Take one heartbeat; False if it is our own, stale or a duplicate."""
        if hb.id == self.own:
            return False
        old = self.table.get(hb.id)
        if old is not None:
            if hb.seq <= old.seq:
                # older or repeated packet -- unless the sender restarted (seq from 0 again,
                # with a later stamp), which is a rejoin, not a replay
                if hb.t <= old.sent_t:
                    self.stale += 1
                    return False
            elif hb.seq > old.seq + 1:
                self.gaps += hb.seq - old.seq - 1
        self.table[hb.id] = Neighbour(hb.id, hb.seq, hb.t, now, hb.x, hb.y, hb.vx, hb.vy,
                                      hb.heading, hb.ext, delay)
        return True

    def expire(self, now: float) -> list[int]:
        gone = [i for i, n in self.table.items() if now - n.heard_t > self.timeout]
        for i in gone:
            del self.table[i]
            self.dropped.append((i, now))
        return gone

    def ids(self) -> list[int]:
        return sorted(self.table)

    def values(self) -> list[Neighbour]:
        return [self.table[i] for i in sorted(self.table)]
