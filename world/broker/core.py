"""The radio broker's logic on plain data: broadcasts in, one batch per receiver out.

Every broadcast is validated (malformed, unknown or spoofed senders are rejected and
counted), what arrived since the last flush is routed as one batch through the radio model
against the latest truth snapshot, delayed deliveries are held until due, and each flush
gives, per receiver, one ``RadioBatch`` with every packet due for it and each packet's header
as this validation read it (sender, sequence number, send stamp): receivers decide late and
superseded packets from it without decoding them. No queue on this path
turns overload into stale data: a packet older than its channel delay plus one control
period (when it reaches the broker, or when it is due) is dropped and counted ``late``,
never delivered. Clocks are passed in, so tests and in-process runs drive it without a
network; ``world/broker/process.py`` is the Zenoh shell.
"""

from __future__ import annotations

import numpy as np

from mesh.codec import MAX_LIST, MAX_MESSAGE_BYTES, Rejections, encode, take
from mesh.messages import Heartbeat, RadioBatch, RadioLog, RadioStats, Truth
from world.radio import RadioEffect, RadioModel
from world.spatial import Snapshot

BATCH_BYTES = 192 * 1024          # a batch is split before it nears the message size limit
LATENCY_KEEP = 4_000_000          # latency samples kept for the run's percentiles
HOLD_S = 0.002                    # due packets wait at most this long to share a batch
LOG_MAX = 4096                    # deliveries per RadioLog message
HEADER_BYTES = 40                 # a packet's share of a batch beside its bytes (bin header,
                                  # delay, sender, sequence number, send stamp)
LOG_EVERY = 0.1                   # s between RadioLog messages (or when one is full)


def lat_summary(a: np.ndarray) -> dict:
    if len(a) == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, (50, 99))
    return {"n": int(len(a)), "p50": round(float(p50), 3), "p99": round(float(p99), 3),
            "max": round(float(a.max()), 3)}


class Samples:
    """The first ``LATENCY_KEEP`` latency samples of a run (ms, float32), grown by doubling."""

    def __init__(self):
        self._a = np.empty(1 << 16, dtype=np.float32)
        self._n = 0

    def add(self, a: np.ndarray) -> None:
        n = self._n
        if n >= LATENCY_KEEP:
            return
        a = a[:LATENCY_KEEP - n]
        if n + len(a) > len(self._a):
            grown = np.empty(max(len(self._a) * 2, n + len(a)), dtype=np.float32)
            grown[:n] = self._a[:n]
            self._a = grown
        self._a[n:n + len(a)] = a
        self._n = n + len(a)

    def values(self) -> np.ndarray:
        return self._a[:self._n]


class BrokerCore:
    """Radio routing on plain data. ``accept`` takes one broadcast as it came off the bus,
    ``flush`` routes everything accepted since the last flush and returns the batches due
    now. Clocks: ``now`` is wall time (the senders' stamps are wall time), ``sim_now`` the
    run time of the latest snapshot (fault windows are in run time)."""

    def __init__(self, model: RadioModel, n_agents: int, period_s: float,
                 rejections: Rejections | None = None, batch_bytes: int = BATCH_BYTES,
                 hold_s: float = 0.0):
        self.model = model
        self.n = n_agents
        self.period = period_s
        self.rejections = rejections or Rejections("world.broker.rejected")
        self.batch_bytes = batch_bytes
        self.hold = hold_s                  # publish due packets at most every hold_s
        self._next_publish = 0.0
        self.snapshot: Snapshot | None = None
        self.sim_now = 0.0
        self.enabled = True
        cfg = model.cfg
        self.bound_in = (cfg.delay_ms + cfg.jitter_ms) / 1000.0 + period_s
        # (data, id, seq, t_sent, t_heard): t_heard when the bus handed it to the broker
        self._in: list[tuple[bytes, int, int, float, float]] = []
        # routed, not yet published: packet store + one array chunk per routing pass
        self._data: list[bytes] = []                             # packet bytes, by index
        self._meta: list[np.ndarray] = []          # (sender, seq, t sent, t heard) chunks
        self._base = 0                                           # index of _data[0]
        self._pend: list[tuple] = []       # (due ms, receiver, packet index, delay s) chunks
        self._npend = 0
        self._batch_seq = np.zeros(n_agents + 1, dtype=np.int64)
        self.last_seq: dict[int, int] = {}
        self.late_in = 0          # arrived at the broker already older than any deadline
        self.late_out = 0         # due, but older than its delay + one period when due
        self.unrouted = 0         # arrived before the first snapshot or after the freeze
        self.batches = 0
        self.bytes_out = 0
        self._lat = Samples()              # sender stamp -> publish, ms
        # its two parts: sender stamp -> the bus hands it to the broker (the sender's put,
        # the router, the broker's Zenoh thread), and from there -> publish (inbox wait,
        # validation, routing, batching, the hold)
        self._to_broker = Samples()
        self._in_broker = Samples()
        self._recent: list[np.ndarray] = []
        self._log: list[np.ndarray] = []   # (src, sseq, dst, bseq, delay ms) rows, published
        self._nlog = 0
        self.log_seq = 0

    # -- in
    def accept(self, key_id: int | None, data: bytes, now: float,
               heard: float | None = None) -> bool:
        """One broadcast off ``radio/tx/<key_id>``, handed over by the bus at ``heard`` (wall
        time; default ``now``); False if rejected, late or not routable."""
        hb = take(data, Heartbeat, self.rejections, f"radio/tx/{key_id}", max_id=self.n,
                  sender=key_id if key_id is not None else -1)
        if hb is None:
            return False
        if self.snapshot is None or not self.enabled:
            self.unrouted += 1
            return False
        if now - hb.t > self.bound_in:
            self.late_in += 1
            return False
        self._in.append((data, hb.id, hb.seq, hb.t, now if heard is None else heard))
        return True

    def add_effect(self, e: RadioEffect) -> None:
        self.model.effects.append(e)

    # -- out
    def flush(self, now: float) -> list[tuple[int, bytes]]:
        """Route what arrived, then every receiver's due packets as (receiver, RadioBatch
        bytes), receivers and packets in a fixed order (by receiver, then sender, seq).
        With ``hold`` > 0 the due packets are published at most every ``hold`` seconds, so
        the broadcasts of a swarm that speaks at about the same moment share batches."""
        if self._in and self.snapshot is not None:
            self._route(now)
        if now < self._next_publish or not self._npend:
            return []
        out = self._due_batches(now)
        if out:
            self._next_publish = now + self.hold
        return out

    def _route(self, now: float) -> None:
        pk = self._in
        self._in = []
        meta = np.array([p[1:] for p in pk], dtype=np.float64)
        senders, seqs = meta[:, 0].astype(np.int64), meta[:, 1].astype(np.int64)
        for _, i, q, _, _ in pk:
            if q > self.last_seq.get(i, -1):
                self.last_seq[i] = q
        d = self.model.route(senders, seqs, self.snapshot, self.sim_now)
        if not len(d):
            return
        first = self._base + len(self._data)
        self._data += [p[0] for p in pk]
        self._meta.append(meta)
        due = np.maximum(meta[d.packet, 2] + d.delay_s, now)
        self._pend.append((np.floor(due * 1000.0).astype(np.int64), d.receiver,
                           d.packet + first, d.delay_s))
        self._npend += len(d)

    def _due_batches(self, now: float) -> list[tuple[int, bytes]]:
        due_ms, rec, pkt, delay = (np.concatenate(c) for c in zip(*self._pend))
        ready = due_ms <= int(np.floor(now * 1000.0))
        if not ready.any():
            return []
        keep = ~ready
        self._pend = [(due_ms[keep], rec[keep], pkt[keep], delay[keep])] if keep.any() else []
        self._npend = int(keep.sum())
        rec, pkt, delay = rec[ready], pkt[ready], delay[ready]
        meta = np.concatenate(self._meta)                  # rows for packets _base, ...
        row = pkt - self._base
        src, sseq, sent_t = meta[row, 0].astype(np.int64), meta[row, 1].astype(np.int64), meta[row, 2]
        heard = meta[row, 3]
        age = now - sent_t
        late = age > delay + self.period
        self.late_out += int(late.sum())
        ok = ~late
        rec, pkt, delay, src, sseq, sent_t, age, heard = (
            a[ok] for a in (rec, pkt, delay, src, sseq, sent_t, age, heard))
        if not len(rec):
            self._drop_published()
            return []
        order = np.lexsort((sseq, src, rec))               # by receiver, sender, seq
        rec, pkt, delay, src, sseq, sent_t, age = (a[order] for a in (rec, pkt, delay, src,
                                                                      sseq, sent_t, age))
        bounds = np.flatnonzero(np.diff(rec)) + 1
        starts = np.concatenate(([0], bounds))
        ends = np.concatenate((bounds, [len(rec)]))
        data, base = self._data, self._base
        delay_ms = np.round(delay * 1000.0, 3)
        bseq = np.empty(len(rec), dtype=np.int64)
        out: list[tuple[int, bytes]] = []
        heads = (src.tolist(), sseq.tolist(), sent_t.tolist())     # each packet's header
        for a, b, r in zip(starts.tolist(), ends.tolist(), rec[starts].tolist()):
            pks = [data[k - base] for k in pkt[a:b].tolist()]
            dl = delay_ms[a:b].tolist()
            size = sum(map(len, pks)) + HEADER_BYTES * len(pks)
            if size <= self.batch_bytes and len(pks) <= MAX_LIST:
                out.append(self._batch(r, pks, dl, now, [h[a:b] for h in heads]))
                bseq[a:b] = self._batch_seq[r]
                continue
            lo, acc = 0, 0                                 # split below the size limit
            for k, p in enumerate(pks):
                if k > lo and (acc + len(p) + HEADER_BYTES > self.batch_bytes
                               or k - lo >= MAX_LIST):
                    out.append(self._batch(r, pks[lo:k], dl[lo:k], now,
                                           [h[a + lo:a + k] for h in heads]))
                    bseq[a + lo:a + k] = self._batch_seq[r]
                    lo, acc = k, 0
                acc += len(p) + HEADER_BYTES
            out.append(self._batch(r, pks[lo:], dl[lo:], now, [h[a + lo:b] for h in heads]))
            bseq[a + lo:b] = self._batch_seq[r]
        self._record((age * 1000.0).astype(np.float32))
        self._to_broker.add(((heard - sent_t) * 1000.0).astype(np.float32))
        self._in_broker.add(((now - heard) * 1000.0).astype(np.float32))
        self._log.append(np.column_stack([src, sseq, rec, bseq]).astype(np.float64))
        self._log[-1] = np.column_stack([self._log[-1], delay_ms])
        self._nlog += len(rec)
        self._drop_published()
        return out

    def _drop_published(self) -> None:
        """Forget packet bytes no pending delivery refers to any more."""
        if self._pend:
            lowest = int(min(c[2].min() for c in self._pend if len(c[2])))
        else:
            lowest = self._base + len(self._data)
        cut = lowest - self._base
        if cut > 0:
            del self._data[:cut]
            meta = np.concatenate(self._meta)[cut:] if self._meta else np.zeros((0, 4))
            self._meta = [meta] if len(meta) else []
            self._base = lowest

    def _batch(self, r: int, pks: list, delays: list, now: float,
               head: list) -> tuple[int, bytes]:
        self._batch_seq[r] += 1
        self.batches += 1
        src, sseq, sent = head
        data = encode(RadioBatch(seq=int(self._batch_seq[r]), t=now, to=r, pk=pks, delay=delays,
                                 src=src, sseq=sseq, sent=sent))
        if len(data) > MAX_MESSAGE_BYTES:          # cannot happen with batch_bytes < limit
            raise ValueError(f"batch of {len(data)} bytes")
        self.bytes_out += len(data)
        return r, data

    # -- accounting
    def _record(self, a: np.ndarray) -> None:
        self._recent.append(a)
        self._lat.add(a)

    def pending(self) -> int:
        return len(self._in) + self._npend

    def next_due(self, now: float) -> float | None:
        """When ``flush`` next has something to do (None: nothing waits)."""
        if self._in:
            return now
        if not self._npend:
            return None
        first = min(int(c[0].min()) for c in self._pend if len(c[0])) / 1000.0
        return max(first, self._next_publish)

    def take_log(self, now: float, force: bool = False) -> list[RadioLog]:
        """The deliveries published since the last call, as RadioLog messages of at most
        ``LOG_MAX`` entries (only full ones unless ``force``)."""
        if self._nlog < LOG_MAX and not (force and self._nlog):
            return []
        rows = np.concatenate(self._log)
        out = []
        while len(rows) >= LOG_MAX or (force and len(rows)):
            part, rows = rows[:LOG_MAX], rows[LOG_MAX:]
            self.log_seq += 1
            ints = part[:, :4].astype(np.int64)
            out.append(RadioLog(seq=self.log_seq, t=now, src=ints[:, 0].tolist(),
                                sseq=ints[:, 1].tolist(), dst=ints[:, 2].tolist(),
                                bseq=ints[:, 3].tolist(), delay=part[:, 4].tolist()))
        self._log = [rows] if len(rows) else []
        self._nlog = len(rows)
        return out

    def counters(self) -> dict:
        """Per packet and receiver, each lands in exactly one of delivered, dropped_range,
        dropped_loss, dropped_fault, late_out; ``late_in`` counts broadcasts that reached
        the broker already too old to route (never routed, not in ``sent``)."""
        c = self.model.counters.as_dict()
        c["delivered"] -= self.late_out
        c.update(late_in=self.late_in, late_out=self.late_out, unrouted=self.unrouted,
                 batches=self.batches, bytes_out=self.bytes_out,
                 rejected=self.rejections.snapshot())
        return c

    def stats(self, seq: int, now: float, final: bool = False) -> RadioStats:
        recent = np.concatenate(self._recent) if self._recent else np.zeros(0, np.float32)
        self._recent = []
        return RadioStats(seq=seq, t=now, sim_t=self.sim_now, final=int(final),
                          counters=self.counters(),
                          latency_ms={**lat_summary(self._lat.values()),
                                      "to_broker": lat_summary(self._to_broker.values()),
                                      "in_broker": lat_summary(self._in_broker.values())},
                          recent_ms=lat_summary(recent),
                          routed_upto={str(i): q for i, q in sorted(self.last_seq.items())}
                          if final else {},
                          ext={"effects": [e.as_dict() for e in self.model.effects]})

    def freeze(self) -> None:
        """The run is over: route nothing more; the counters are final."""
        self.enabled = False


def snapshot_from_truth(t: Truth) -> Snapshot:
    pos = np.column_stack([t.x, t.y]) if t.ids else np.zeros((0, 2))
    vel = np.column_stack([t.vx, t.vy]) if t.ids else np.zeros((0, 2))
    return Snapshot(t.sim_t, list(t.ids), pos, vel)
