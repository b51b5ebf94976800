"""Every receiver's radio input, rebuilt from what the recording holds: the broadcasts on
``radio/tx`` and the broker's delivery log on ``radio/log``.

The recorder does not keep ``radio/rx/<j>`` (one batch per receiver per broker flush: the
same packet bytes again, once per receiver). The broker's ``RadioLog`` says, in delivery
order, that packet ``sseq`` of sender ``src`` went to ``dst`` in that receiver's batch
``bseq`` with channel delay ``delay``; the packet's bytes are the recorded broadcast of
``(src, sseq)``, re-encoded exactly (``wire.to_wire``). A batch's entries are contiguous in
the log (the broker builds batches receiver by receiver), so a batch is complete once an
entry of another batch follows it. Every field of the rebuilt ``RadioBatch`` is the one the
receiver got (each packet's header too: sender and sequence number from the log, the send
stamp from the broadcast) except ``t``, the broker's flush stamp, which no recorded message carries: it
is estimated as the moment the last of its packets was due (sender stamp + delay, never
before the broadcast reached the recorder, never before the receiver's previous batch, never
after the log entry), which receivers do not use.

What cannot be rebuilt is named: a batch whose packet was never recorded (a radio/tx gap),
and batches next to a missing radio/log message (``uncertain``). A broker that restarted
numbers its log and batches from 1 again: batches are keyed by broker instance too.
Pure: JSON dicts in, batches out.
"""

from __future__ import annotations

import collections
import json
from dataclasses import dataclass, field

from mesh.codec import encode
from mesh.messages import RadioBatch
from recorder.wire import from_json, to_wire

HORIZON_S = 120.0       # broadcasts kept for deliveries this much later (delays up to 60 s)


@dataclass
class Batch:
    instance: int           # broker instance (0, then 1 after its first restart, ...)
    to: int
    seq: int
    src: list = field(default_factory=list)
    sseq: list = field(default_factory=list)
    delay: list = field(default_factory=list)
    pk: list = field(default_factory=list)      # packet bytes, None where not recorded
    sent: list = field(default_factory=list)    # each packet's send stamp (its ``t``)
    due: float = 0.0                            # wall s: the estimated flush time
    log_ns: int = 0                             # receive time of the log message closing it
    uncertain: bool = False                     # next to a missing radio/log message

    @property
    def packets(self) -> int:
        return len(self.src)

    @property
    def missing(self) -> list[tuple[int, int]]:
        """(sender, seq) of the packets whose broadcast is not in the recording."""
        return [(s, q) for s, q, p in zip(self.src, self.sseq, self.pk) if p is None]

    def data(self) -> bytes | None:
        """The batch's bytes as the receiver got them (``t`` estimated); None if a packet is
        missing."""
        if any(p is None for p in self.pk):
            return None
        return encode(RadioBatch(seq=self.seq, t=self.due, to=self.to, pk=list(self.pk),
                                 delay=list(self.delay), src=list(self.src),
                                 sseq=list(self.sseq), sent=list(self.sent)))


class RadioRebuild:
    """Feed ``tx`` and ``log`` in file order; each returns the batches that became ready,
    and ``finish`` the rest. A batch is ready once closed with every packet's broadcast
    found, or ``wait_s`` of recording later with those still missing (the recorder's queues
    may write a broadcast shortly after the log entry that names it). Batches come out in
    the order they became ready: sort by ``(instance, to, seq)`` for one receiver's stream.
    ``receivers`` limits the work to those receivers."""

    def __init__(self, receivers: set[int] | None = None, horizon_s: float = HORIZON_S,
                 wait_s: float = 5.0):
        self.receivers = receivers
        self.horizon_ns = int(horizon_s * 1e9)
        self.wait_ns = int(wait_s * 1e9)
        self._tx: dict[tuple[int, int], list] = {}   # (src, sseq) -> [ns, t, json, wire bytes]
        self._order: collections.deque = collections.deque()
        self._open: Batch | None = None
        self._open_key: tuple | None = None
        self._waiting: dict[tuple[int, int], list] = {}     # (src, sseq) -> [(batch, k)]
        self._pending: collections.deque = collections.deque()  # batches still missing some
        self._last_due: dict[tuple[int, int], float] = {}
        self.instance = 0
        self._log_seq = 0
        self.log_gaps: list[tuple[int, int]] = []       # (instance, missing log seq)
        self.entries = 0
        self.now_ns = 0

    def tx(self, log_ns: int, raw: bytes) -> list[Batch]:
        """One recorded ``/radio/tx`` message (its JSON bytes)."""
        self.now_ns = max(self.now_ns, log_ns)
        try:
            d = json.loads(raw)
            key = (int(d["id"]), int(d["seq"]))
            t = float(d["t"])
        except (ValueError, KeyError, TypeError):
            return []
        self._tx[key] = [log_ns, t, raw, None]
        self._order.append((log_ns, key))
        cut = log_ns - self.horizon_ns
        while self._order and self._order[0][0] < cut:
            old_ns, k = self._order.popleft()
            v = self._tx.get(k)
            if v is not None and v[0] == old_ns:
                del self._tx[k]
        for b, k in self._waiting.pop(key, ()):
            self._fill(b, k, self.packet(*key))
        return self._release()

    def packet(self, src: int, sseq: int) -> tuple[bytes, float, int] | None:
        """(exact bytes, sender stamp, receive ns) of a recorded broadcast, or None."""
        v = self._tx.get((src, sseq))
        if v is None:
            return None
        if v[3] is None:
            v[3] = to_wire(from_json(v[2]))
        return v[3], v[1], v[0]

    def log(self, log_ns: int, d: dict) -> list[Batch]:
        """One recorded ``/radio/log`` message (JSON fields)."""
        self.now_ns = max(self.now_ns, log_ns)
        seq = d.get("seq")
        gap = False
        if isinstance(seq, int) and not isinstance(seq, bool):
            if seq <= self._log_seq and (seq <= 1 or seq < self._log_seq // 2):
                self.instance += 1          # a restarted broker numbers from 1 again
                self._close()
                self._log_seq = seq
            else:
                gap = bool(self._log_seq) and seq > self._log_seq + 1
                if gap:
                    self.log_gaps += [(self.instance, q) for q in range(self._log_seq + 1, seq)]
                self._log_seq = max(self._log_seq, seq)
        self._entries(log_ns, d, gap)
        return self._release()

    def _entries(self, log_ns: int, d: dict, gap: bool) -> None:
        cols = [d.get(k) for k in ("src", "sseq", "dst", "bseq", "delay")]
        if not all(isinstance(c, list) for c in cols) or len({len(c) for c in cols}) != 1:
            return
        if gap and self._open is not None:
            self._open.uncertain = True
        first = True
        for src, sseq, dst, bseq, delay in zip(*cols):
            key = (self.instance, dst, bseq)
            if key != self._open_key:
                self._close()
                self._open_key = key
                want = self.receivers is None or dst in self.receivers
                self._open = Batch(self.instance, dst, bseq, uncertain=gap and first) \
                    if want else None
            first = False
            self.entries += 1
            b = self._open
            if b is None:
                continue
            b.src.append(src)
            b.sseq.append(sseq)
            b.delay.append(delay)
            b.pk.append(None)
            b.sent.append(None)
            b.log_ns = log_ns
            p = self.packet(src, sseq)
            if p is None:
                self._waiting.setdefault((src, sseq), []).append((b, len(b.pk) - 1))
            else:
                self._fill(b, len(b.pk) - 1, p)

    @staticmethod
    def _fill(b: Batch, k: int, p) -> None:
        b.pk[k] = p[0]
        b.sent[k] = p[1]
        b.due = max(b.due, p[1] + b.delay[k] / 1000.0, p[2] / 1e9)

    def _close(self) -> None:
        b, self._open, self._open_key = self._open, None, None
        if b is not None:
            self._pending.append(b)

    def _release(self, everything: bool = False) -> list[Batch]:
        """Closed batches, in order, that have all their packets or waited long enough."""
        out = []
        while self._pending:
            b = self._pending[0]
            if b.missing and not everything and self.now_ns - b.log_ns < self.wait_ns:
                break
            self._pending.popleft()
            for key in b.missing:           # given up on: this batch waits no more
                lst = [(x, k) for x, k in self._waiting.get(key, ()) if x is not b]
                if lst:
                    self._waiting[key] = lst
                else:
                    self._waiting.pop(key, None)
            b.due = min(b.due, b.log_ns / 1e9) if b.due else b.log_ns / 1e9
            key = (b.instance, b.to)            # a receiver's batches left in order
            b.due = self._last_due[key] = max(b.due, self._last_due.get(key, 0.0))
            out.append(b)
        return out

    def finish(self) -> list[Batch]:
        self._close()
        return self._release(everything=True)
