"""The radio channel as a pure, seeded step: who hears a broadcast, and when.

It is the channel, not a coordinator: it never reads or changes what agents say, it only
decides delivery. Range-limited (nothing beyond ``range``), lossy (base loss plus a loss that
grows with distance squared), delayed (fixed + uniform jitter). Fault effects (partitions,
burst loss, extra delay, reduced range) are overlays with a time window. No Zenoh in here:
the broker adapter moves the bytes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from world.config import RadioConfig
from world.spatial import Snapshot


@dataclass
class RadioEffect:
    """A temporary change of the channel, e.g. injected by the faults process.

    ``agents``: the effect applies to links with an endpoint in this set (None = all links);
    ``region``: or with an endpoint inside (x0, y0, x1, y1). ``partition`` cuts links that cross
    the boundary of the set/region; ``loss`` is an extra loss probability; ``delay_ms`` extra
    delay; ``range`` a multiplier of the radio range.
    """
    start: float
    end: float
    agents: frozenset[int] | None = None
    region: tuple[float, float, float, float] | None = None
    partition: bool = False
    loss: float = 0.0
    delay_ms: float = 0.0
    range: float = 1.0

    def member(self, agent: int, pos: np.ndarray) -> bool:
        if self.agents is not None and agent in self.agents:
            return True
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            return x0 <= pos[0] <= x1 and y0 <= pos[1] <= y1
        return self.agents is None and self.region is None


@dataclass
class RadioCounters:
    sent: int = 0
    delivered: int = 0
    dropped_range: int = 0
    dropped_loss: int = 0
    dropped_fault: int = 0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class RadioModel:
    """Range-limited, lossy, delayed broadcast channel."""

    def __init__(self, cfg: RadioConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.effects: list[RadioEffect] = []
        self.counters = RadioCounters()

    def active(self, now: float) -> list[RadioEffect]:
        self.effects = [e for e in self.effects if e.end > now]
        return [e for e in self.effects if e.start <= now]

    def route(self, sender: int, snap: Snapshot, now: float) -> list[tuple[int, float]]:
        """Receivers of one broadcast by ``sender``: a list of (receiver id, delay in s)."""
        c = self.counters
        c.sent += 1
        k = snap.index.get(sender)
        if k is None:
            return []
        effects = self.active(now)
        reach = self.cfg.range
        for e in effects:
            if e.range != 1.0 and e.member(sender, snap.pos[k]):
                reach *= e.range
        others = len(snap.ids) - 1
        cands = snap.within(sender, reach)
        c.dropped_range += others - len(cands)
        out = []
        base_delay = self.cfg.delay_ms
        jitter = self.cfg.jitter_ms
        for j, d in cands:
            p = self.cfg.loss_at(d * self.cfg.range / reach if reach > 0 else d)
            extra_delay = 0.0
            cut = False
            if effects:
                pj = snap.pos[snap.index[j]]
                for e in effects:
                    si, sj = e.member(sender, snap.pos[k]), e.member(j, pj)
                    if e.partition and si != sj:
                        cut = True
                    if si or sj:
                        p = min(1.0, p + e.loss)
                        extra_delay += e.delay_ms
            if cut:
                c.dropped_fault += 1
                continue
            if self.rng.random() < p:
                c.dropped_loss += 1
                continue
            delay = base_delay + extra_delay + (self.rng.random() * jitter if jitter > 0 else 0.0)
            out.append((j, delay / 1000.0))
        c.delivered += len(out)
        return out


class PerfectRadio(RadioModel):
    """Every live agent hears every broadcast at once: the all-to-all reference."""

    def route(self, sender: int, snap: Snapshot, now: float) -> list[tuple[int, float]]:
        self.counters.sent += 1
        out = [(j, 0.0) for j in snap.ids if j != sender]
        self.counters.delivered += len(out)
        return out
