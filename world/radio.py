"""The radio channel as a pure, seeded step: who hears a batch of broadcasts, and when.

It is the channel, not a coordinator: it never reads or changes what agents say, it only
decides delivery. Range-limited (nothing beyond ``range``, or the sender's own range in a team of
classes, so links can be asymmetric), lossy (base loss plus a loss that
grows with distance squared), delayed (fixed + uniform jitter). Fault effects (partitions,
burst loss, extra delay, reduced range) are overlays with a time window. No Zenoh in here:
the broker (world/broker/) moves the bytes.

Why it is shaped like this:
- The neighbour graph is computed once per truth snapshot (``RouteTable``: every directed
  link within reach, from a KD-tree), not once per packet; a batch of packets is routed with
  a handful of array operations, so the broker's cost grows with deliveries, not with
  Python calls.
- Loss and jitter draws are a counter-based stream: a hash of (run seed, sender, sender's
  sequence number, receiver, purpose). The same seed gives the same deliveries whatever
  order packets arrive in, in whatever batches; there is no generator whose state depends on
  arrival order.
- The per-link math (reach, loss, delay, draws) is ``world/model/radio.py``'s, the same
  functions the twin compiles: here they run on the arrays of one snapshot's links.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from world.config import RadioConfig
from world.model.radio import (as_u64, delivered, in_reach, link_delay_ms, link_draws,
                               link_loss, radio_key, with_extra_loss)
from world.spatial import Snapshot

def counter_uniforms(key: int, sender, seq, receiver) -> tuple[np.ndarray, np.ndarray]:
    """Two independent uniform [0, 1) draws (loss, jitter) per (sender, seq, receiver)
    element: a pure function of the run's ``key`` and those counters
    (``world.model.radio.link_draws``, the twin's too)."""
    return link_draws(np.uint64(key), as_u64(sender), as_u64(seq), as_u64(receiver))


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

    def members(self, ids: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Which of the agents (ids, positions) the effect covers, as a bool array."""
        if self.agents is None and self.region is None:
            return np.ones(len(ids), dtype=bool)
        out = np.zeros(len(ids), dtype=bool)
        if self.agents is not None:
            out |= np.isin(ids, np.fromiter(self.agents, dtype=np.int64, count=len(self.agents)))
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            out |= ((pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0)
                    & (pos[:, 1] <= y1))
        return out

    def as_dict(self) -> dict:
        return {"start": self.start, "end": self.end,
                "agents": sorted(self.agents) if self.agents else None,
                "region": list(self.region) if self.region else None,
                "partition": self.partition, "loss": self.loss, "delay_ms": self.delay_ms,
                "range": self.range}


@dataclass
class RadioCounters:
    """Per-packet accounting. ``sent`` counts broadcasts routed; each would-be receiver of a
    broadcast lands in exactly one of delivered / dropped_range / dropped_loss /
    dropped_fault, so ``delivered`` is still counted per packet and receiver."""
    sent: int = 0
    delivered: int = 0
    dropped_range: int = 0
    dropped_loss: int = 0
    dropped_fault: int = 0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Deliveries:
    """The outcome of routing a batch of packets: delivery k takes packet ``packet[k]``
    (an index into the batch) to agent ``receiver[k]`` after ``delay_s[k]``."""
    packet: np.ndarray
    receiver: np.ndarray
    delay_s: np.ndarray

    def __len__(self) -> int:
        return len(self.packet)


class RouteTable:
    """Every directed link of one snapshot within ``reach`` metres, grouped by sender (CSR):
    built once per snapshot from its KD-tree, O(n log n + n d)."""

    def __init__(self, snap: Snapshot, reach: float):
        self.reach = reach
        self.ids = np.asarray(snap.ids, dtype=np.int64)
        self.pos = snap.pos
        n = len(self.ids)
        if n > 1 and snap.tree is not None:
            pairs = snap.tree.query_pairs(reach, output_type="ndarray").astype(np.int64)
        else:
            pairs = np.zeros((0, 2), dtype=np.int64)
        src = np.concatenate([pairs[:, 0], pairs[:, 1]])
        dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
        order = np.lexsort((dst, src))              # by sender, then receiver index
        self.src, self.dst = src[order], dst[order]
        d = self.pos[self.src] - self.pos[self.dst]
        self.dist = np.hypot(d[:, 0], d[:, 1])
        self.offsets = np.searchsorted(self.src, np.arange(n + 1))
        lookup = np.full(int(self.ids.max()) + 1 if n else 0, -1, dtype=np.int64)
        lookup[self.ids] = np.arange(n)
        self._lookup = lookup

    def index_of(self, agents: np.ndarray) -> np.ndarray:
        """Snapshot index of each agent id (-1 when it is not in the snapshot)."""
        agents = np.asarray(agents, dtype=np.int64)
        out = np.full(len(agents), -1, dtype=np.int64)
        ok = (agents >= 0) & (agents < len(self._lookup))
        out[ok] = self._lookup[agents[ok]]
        return out

    def links(self, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For senders at snapshot indices ``k`` (one per packet): (packet index, link index)
        of every link leaving each of them."""
        starts = self.offsets[k]
        lens = self.offsets[k + 1] - starts
        total = int(lens.sum())
        pkt = np.repeat(np.arange(len(k)), lens)
        first = np.repeat(np.cumsum(lens) - lens, lens)
        return pkt, np.arange(total) - first + np.repeat(starts, lens)


class RadioModel:
    """Range-limited, lossy, delayed broadcast channel (pure: state = effects + counters)."""

    def __init__(self, cfg: RadioConfig, seed: int):
        self.cfg = cfg
        self._ranges = np.asarray(cfg.ranges, dtype=float).reshape(-1)   # per sender id
        self.key = radio_key(seed)
        self.effects: list[RadioEffect] = []
        self.counters = RadioCounters()
        self._table: RouteTable | None = None
        self._table_snap: Snapshot | None = None

    def active(self, now: float) -> list[RadioEffect]:
        self.effects = [e for e in self.effects if e.end > now]
        return [e for e in self.effects if e.start <= now]

    def table(self, snap: Snapshot, reach: float) -> RouteTable:
        t = self._table
        if t is None or self._table_snap is not snap or t.reach < reach:
            t = self._table = RouteTable(snap, reach)
            self._table_snap = snap
        return t

    def route(self, senders, seqs, snap: Snapshot, now: float) -> Deliveries:
        """Receivers of a batch of broadcasts (``senders[k]`` sent its packet ``seqs[k]``)
        against the snapshot, at run time ``now`` (for fault windows)."""
        senders = np.asarray(senders, dtype=np.int64)
        seqs = np.asarray(seqs, dtype=np.int64)
        cfg, c = self.cfg, self.counters
        c.sent += len(senders)
        effects = self.active(now)
        factors = [e.range for e in effects if e.range != 1.0]
        reach_max = max(cfg.range, *self._ranges) if len(self._ranges) else cfg.range
        reach_max *= max([1.0] + factors)
        tab = self.table(snap, reach_max)
        k = tab.index_of(senders)
        live = k >= 0                          # a sender not in the snapshot reaches nobody
        pkt_all = np.flatnonzero(live)
        others = len(tab.ids) - 1
        pkt, link = tab.links(k[pkt_all])
        pkt = pkt_all[pkt]
        src_k, dst_k, dist = tab.src[link], tab.dst[link], tab.dist[link]
        # per-packet reach: the sender's range scaled by the effects it is in
        if len(self._ranges):
            ok = (senders >= 0) & (senders < len(self._ranges))
            reach = np.where(ok, self._ranges[np.clip(senders, 0, len(self._ranges) - 1)],
                             cfg.range)
        else:
            reach = np.full(len(senders), cfg.range)
        mem = [e.members(tab.ids, tab.pos) for e in effects]
        for e, m in zip(effects, mem):
            if e.range != 1.0:
                reach[live] *= np.where(m[k[live]], e.range, 1.0)
        r_pkt = reach[pkt]
        inside = in_reach(dist, r_pkt)
        in_range = np.bincount(pkt[inside], minlength=len(senders))
        c.dropped_range += int(others * live.sum() - in_range[live].sum())
        pkt, src_k, dst_k, dist, r_pkt = (pkt[inside], src_k[inside], dst_k[inside],
                                          dist[inside], r_pkt[inside])
        # loss grows with distance as a fraction of the (effective) range
        p = link_loss(dist, r_pkt, cfg.base_loss, cfg.edge_loss)
        extra = np.zeros(len(pkt))
        cut = np.zeros(len(pkt), dtype=bool)
        for e, m in zip(effects, mem):
            si, sj = m[src_k], m[dst_k]
            if e.partition:
                cut |= si != sj
            touched = si | sj
            if e.loss:
                p = with_extra_loss(p, touched, e.loss)
            if e.delay_ms:
                extra += np.where(touched, e.delay_ms, 0.0)
        c.dropped_fault += int(cut.sum())
        keep = ~cut
        pkt, dst_k, p, extra = pkt[keep], dst_k[keep], p[keep], extra[keep]
        receivers = tab.ids[dst_k]
        u_loss, u_jitter = counter_uniforms(self.key, senders[pkt], seqs[pkt], receivers)
        ok = delivered(u_loss, p)
        c.dropped_loss += int((~ok).sum())
        pkt, receivers, extra = pkt[ok], receivers[ok], extra[ok]
        delay = link_delay_ms(cfg.delay_ms + extra, cfg.jitter_ms, u_jitter[ok])
        c.delivered += len(pkt)
        return Deliveries(pkt, receivers, delay / 1000.0)

    def route_one(self, sender: int, seq: int, snap: Snapshot, now: float
                  ) -> list[tuple[int, float]]:
        """(receiver, delay s) of one broadcast: ``route`` for a batch of one."""
        d = self.route([sender], [seq], snap, now)
        return list(zip(d.receiver.tolist(), d.delay_s.tolist()))


class PerfectRadio(RadioModel):
    """No loss, no delay, no range: every live agent hears every broadcast at once (the
    all-to-all reference, and the radio to rule out when a mechanism misbehaves)."""

    def route(self, senders, seqs, snap: Snapshot, now: float) -> Deliveries:
        senders = np.asarray(senders, dtype=np.int64)
        ids = np.asarray(snap.ids, dtype=np.int64)
        self.counters.sent += len(senders)
        pkt = np.repeat(np.arange(len(senders)), len(ids))
        rec = np.tile(ids, len(senders))
        live = np.isin(senders, ids)
        keep = (rec != senders[pkt]) & live[pkt]
        pkt, rec = pkt[keep], rec[keep]
        self.counters.delivered += len(pkt)
        return Deliveries(pkt, rec, np.zeros(len(pkt)))


def make_model(cfg: RadioConfig, seed: int) -> RadioModel:
    """The channel a run asked for (``RadioConfig.model``: ``physical`` or ``perfect``)."""
    return (PerfectRadio if cfg.model == "perfect" else RadioModel)(cfg, seed)
