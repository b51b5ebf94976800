"""The radio broker: moves bytes between agents through the radio model, nothing more.

It runs as its own process (``python -m world.broker``, started and watched by the world), so
its work never waits for the world's interpreter (physics, the judge, sensing) and theirs
never waits for it. Every broadcast arrives on ``radio/tx/<id>``; the broker validates it
(malformed, unknown or spoofed senders are rejected and counted), routes what arrived since
the last flush as one batch through the radio model against the latest truth snapshot
(``world/truth``), holds delayed deliveries until they are due, and publishes, per receiver
and flush, one ``RadioBatch`` on ``radio/rx/<j>`` with every packet due for it.

No queue on this path is allowed to turn overload into stale data: a packet older than its
channel delay plus one control period (when it reaches the broker, or when it is due) is
dropped and counted ``late``, never delivered; the inbox keeps the newest samples only.

``BrokerCore`` is the whole logic on plain data (bytes in, batches out, clocks passed in):
tests drive it without a network. ``main`` is the Zenoh shell.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import logging
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh

from mesh.codec import MAX_LIST, MAX_MESSAGE_BYTES, CodecError, Rejections, decode, encode
from mesh.keys import Keys
from mesh.messages import Control, Heartbeat, RadioBatch, RadioLog, RadioStats, Truth
from mesh.transport import add_transport_args, transport_from_args, undeclare_quietly
from world.config import RadioConfig
from world.radio import RadioEffect, RadioModel, make_model
from world.spatial import Snapshot

log = logging.getLogger("world.broker")
BATCH_BYTES = 192 * 1024          # a batch is split before it nears the message size limit
LATENCY_KEEP = 4_000_000          # latency samples kept for the run's percentiles
IDLE_WAKE_S = 0.05                # the loop wakes at least this often (truth, control)
HOLD_S = 0.002                    # due packets wait at most this long to share a batch
TX_INBOX = 1 << 16                # broadcasts waiting for the loop (newest kept)
STATS_EVERY = 1.0                 # s
LOG_EVERY = 0.1                   # s between RadioLog messages (or when one is full)
LOG_MAX = 4096                    # deliveries per RadioLog message


def lat_summary(a: np.ndarray) -> dict:
    if len(a) == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, (50, 99))
    return {"n": int(len(a)), "p50": round(float(p50), 3), "p99": round(float(p99), 3),
            "max": round(float(a.max()), 3)}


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
        self._in: list[tuple[bytes, int, int, float]] = []     # (data, id, seq, t_sent)
        # routed, not yet published: packet store + one array chunk per routing pass
        self._data: list[bytes] = []                             # packet bytes, by index
        self._meta: list[np.ndarray] = []                        # (sender, seq, t) chunks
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
        self._lat = np.empty(1 << 16, dtype=np.float32)
        self._nlat = 0
        self._recent: list[np.ndarray] = []
        self._log: list[np.ndarray] = []   # (src, sseq, dst, bseq, delay ms) rows, published
        self._nlog = 0
        self.log_seq = 0

    # -- in
    def accept(self, key_id: int | None, data: bytes, now: float) -> bool:
        """One broadcast off ``radio/tx/<key_id>``; False if rejected, late or not routable."""
        try:
            hb = decode(data, expect=Heartbeat, max_id=self.n)
        except CodecError as e:
            self.rejections.reject(e, f"radio/tx/{key_id}")
            return False
        if hb.id != key_id:
            self.rejections.add("spoofed", f"packet says id {hb.id}", f"radio/tx/{key_id}")
            return False
        if self.snapshot is None or not self.enabled:
            self.unrouted += 1
            return False
        if now - hb.t > self.bound_in:
            self.late_in += 1
            return False
        self._in.append((data, hb.id, hb.seq, hb.t))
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
        meta = np.array([(p[1], p[2], p[3]) for p in pk], dtype=np.float64)
        senders, seqs = meta[:, 0].astype(np.int64), meta[:, 1].astype(np.int64)
        for _, i, q, _ in pk:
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
        age = now - sent_t
        late = age > delay + self.period
        self.late_out += int(late.sum())
        ok = ~late
        rec, pkt, delay, src, sseq, age = (a[ok] for a in (rec, pkt, delay, src, sseq, age))
        if not len(rec):
            self._drop_published()
            return []
        order = np.lexsort((sseq, src, rec))               # by receiver, sender, seq
        rec, pkt, delay, src, sseq, age = (a[order] for a in (rec, pkt, delay, src, sseq, age))
        bounds = np.flatnonzero(np.diff(rec)) + 1
        starts = np.concatenate(([0], bounds))
        ends = np.concatenate((bounds, [len(rec)]))
        data, base = self._data, self._base
        delay_ms = np.round(delay * 1000.0, 3)
        bseq = np.empty(len(rec), dtype=np.int64)
        out: list[tuple[int, bytes]] = []
        for a, b, r in zip(starts.tolist(), ends.tolist(), rec[starts].tolist()):
            pks = [data[k - base] for k in pkt[a:b].tolist()]
            dl = delay_ms[a:b].tolist()
            size = sum(map(len, pks)) + 16 * len(pks)
            if size <= self.batch_bytes and len(pks) <= MAX_LIST:
                out.append(self._batch(r, pks, dl, now))
                bseq[a:b] = self._batch_seq[r]
                continue
            lo, acc = 0, 0                                 # split below the size limit
            for k, p in enumerate(pks):
                if k > lo and (acc + len(p) + 16 > self.batch_bytes or k - lo >= MAX_LIST):
                    out.append(self._batch(r, pks[lo:k], dl[lo:k], now))
                    bseq[a + lo:a + k] = self._batch_seq[r]
                    lo, acc = k, 0
                acc += len(p) + 16
            out.append(self._batch(r, pks[lo:], dl[lo:], now))
            bseq[a + lo:b] = self._batch_seq[r]
        self._record((age * 1000.0).astype(np.float32))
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
            meta = np.concatenate(self._meta)[cut:] if self._meta else np.zeros((0, 3))
            self._meta = [meta] if len(meta) else []
            self._base = lowest

    def _batch(self, r: int, pks: list, delays: list, now: float) -> tuple[int, bytes]:
        self._batch_seq[r] += 1
        self.batches += 1
        data = encode(RadioBatch(seq=int(self._batch_seq[r]), t=now, to=r, pk=pks, delay=delays))
        if len(data) > MAX_MESSAGE_BYTES:          # cannot happen with batch_bytes < limit
            raise ValueError(f"batch of {len(data)} bytes")
        self.bytes_out += len(data)
        return r, data

    # -- accounting
    def _record(self, a: np.ndarray) -> None:
        self._recent.append(a)
        n = self._nlat
        if n >= LATENCY_KEEP:
            return
        a = a[:LATENCY_KEEP - n]
        if n + len(a) > len(self._lat):
            grown = np.empty(max(len(self._lat) * 2, n + len(a)), dtype=np.float32)
            grown[:n] = self._lat[:n]
            self._lat = grown
        self._lat[n:n + len(a)] = a
        self._nlat = n + len(a)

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
                          latency_ms=lat_summary(self._lat[:self._nlat]),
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


class BrokerProcess:
    """The Zenoh shell around ``BrokerCore``, one decision thread. Broadcasts land in a
    bounded inbox (newest kept, overflow counted) filled by a trivial callback that also
    wakes the loop; truth and control requests wait in Zenoh ring channels. The loop sleeps
    until a broadcast arrives or something held or delayed falls due, so it costs nothing
    when the swarm is quiet and never polls."""

    def __init__(self, core: BrokerCore, keys: Keys, transport):
        self.core = core
        self.keys = keys
        self.transport = transport
        self.stop_event = threading.Event()
        self.stats_seq = 0
        self.inbox: collections.deque = collections.deque(maxlen=TX_INBOX)
        self._wake = threading.Event()

    def _on_tx(self, sample) -> None:
        if len(self.inbox) == TX_INBOX:                     # the oldest is lost: counted
            self.core.rejections.add("overflow", "broker inbox full", "radio/tx")
        self.inbox.append((str(sample.key_expr), sample.payload.to_bytes()))
        self._wake.set()

    def run(self) -> int:
        core, keys = self.core, self.keys
        session = self.transport.open(retry_s=30.0)
        RC = zenoh.handlers.RingChannel
        sub_tx = session.declare_subscriber(keys.radio_tx("*"), self._on_tx)
        sub_truth = session.declare_subscriber(keys.truth, RC(4))
        sub_ctl = session.declare_subscriber(keys.control("radio"), RC(1024))
        sub_me = session.declare_subscriber(keys.control("broker"), RC(64))
        pubs: dict[int, zenoh.Publisher] = {}
        pub_stats = session.declare_publisher(keys.radio_stats)
        pub_log = session.declare_publisher(keys.radio_log)
        token = session.liveliness().declare_token(keys.radio_alive)
        agent_id = keys.agent_id_from
        inbox = self.inbox
        last_stats = last_log = 0.0
        frozen_at: float | None = None
        final_sent = False
        try:
            self._publish_stats(pub_stats, time.time())        # "up": the world waits for it
            while not self.stop_event.is_set():
                now = time.time()
                due = core.next_due(now)
                wait = IDLE_WAKE_S if due is None else due - now
                if wait > 0:
                    self._wake.wait(min(wait, IDLE_WAKE_S))
                self._wake.clear()
                newest = None
                while (s := sub_truth.try_recv()) is not None:
                    newest = s
                if newest is not None:
                    self._take_truth(newest)
                while (s := sub_ctl.try_recv()) is not None:
                    self._take_radio_control(s)
                while (s := sub_me.try_recv()) is not None:
                    op = self._take_own_control(s)
                    if op == "freeze" and frozen_at is None:
                        frozen_at = time.time()
                    elif op == "stop":
                        self.stop_event.set()
                now = time.time()
                while inbox:
                    key, data = inbox.popleft()
                    core.accept(agent_id(key), data, now)
                for r, data in core.flush(time.time()):
                    pub = pubs.get(r)
                    if pub is None:
                        pub = pubs[r] = session.declare_publisher(
                            keys.radio_rx(r), congestion_control=zenoh.CongestionControl.DROP)
                    pub.put(data)
                now = time.time()
                drained = frozen_at is not None and (core.pending() == 0
                                                     or now - frozen_at > 2.0)
                for msg in core.take_log(now, force=drained or now - last_log >= LOG_EVERY):
                    pub_log.put(encode(msg))
                    last_log = now
                if drained and not final_sent:
                    self._publish_stats(pub_stats, now, final=True)
                    final_sent = True               # published once; wait to be stopped
                elif now - last_stats >= STATS_EVERY and frozen_at is None:
                    self._publish_stats(pub_stats, now)
                    last_stats = now
        finally:
            undeclare_quietly([sub_tx, sub_truth, sub_ctl, sub_me, token, pub_log, pub_stats,
                               *pubs.values()])
            session.close()
        return 0

    def _publish_stats(self, pub, now: float, final: bool = False) -> None:
        self.stats_seq += 1
        try:
            pub.put(encode(self.core.stats(self.stats_seq, now, final)))
        except zenoh.ZError as e:
            log.warning("radio stats not published: %s", e)

    def _take_truth(self, sample) -> None:
        try:
            t = decode(sample.payload.to_bytes(), expect=Truth, max_id=self.core.n)
        except CodecError as e:
            self.core.rejections.reject(e, "world/truth")
            return
        self.core.snapshot = snapshot_from_truth(t)
        self.core.sim_now = t.sim_t

    def _control(self, sample) -> Control | None:
        try:
            return decode(sample.payload.to_bytes(), expect=Control, max_id=self.core.n)
        except CodecError as e:
            self.core.rejections.reject(e, str(sample.key_expr))
            return None

    def _take_radio_control(self, sample) -> None:
        from world.control import radio_effect      # the one parser of radio requests
        c = self._control(sample)
        if c is None:
            return
        if c.op != "radio":
            self.core.rejections.add("range", f"radio op {c.op!r}", str(sample.key_expr))
            return
        try:
            e = radio_effect(c, self.core.sim_now)
        except CodecError as err:
            self.core.rejections.reject(err, str(sample.key_expr))
            return
        self.core.add_effect(e)
        log.info("radio effect %s", e)

    def _take_own_control(self, sample) -> str | None:
        c = self._control(sample)
        if c is None:
            return None
        if c.op == "freeze":
            self.core.freeze()
        elif c.op != "stop":
            self.core.rejections.add("range", f"broker op {c.op!r}", str(sample.key_expr))
            return None
        return c.op


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m world.broker", description=__doc__.split("\n\n")[0])
    p.add_argument("--run", default="main")
    p.add_argument("--agents", type=int, required=True, help="agent slots of the run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=20.0, help="control rate in Hz (late bound)")
    p.add_argument("--radio", default="{}", help="RadioConfig as JSON")
    p.add_argument("--hold-ms", type=float, default=HOLD_S * 1000.0,
                   help="due packets wait at most this long to share a batch (default %(default)s)")
    p.add_argument("-v", "--verbose", action="store_true")
    add_transport_args(p, role="client")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s broker %(levelname)s %(message)s")
    cfg = RadioConfig(**json.loads(args.radio))
    core = BrokerCore(make_model(cfg, args.seed), args.agents, 1.0 / args.rate,
                      hold_s=args.hold_ms / 1000.0)
    proc = BrokerProcess(core, Keys(args.run), transport_from_args(args, role="client"))

    def on_signal(signum, frame):
        proc.stop_event.set()
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return proc.run()


if __name__ == "__main__":
    sys.exit(main())


class BrokerLink:
    """The world's side of the broker process: start it before any agent and wait until it
    is up, keep its latest account, restart it if it dies (its account so far is kept),
    freeze it at the end and hand back its final account, stop it."""

    def __init__(self, world, ready_timeout: float = 30.0):
        self.world = world
        self.ready_timeout = ready_timeout
        self.proc = None
        self.stats: RadioStats | None = None        # latest account of the live broker
        self.final: RadioStats | None = None
        self.earlier: list[RadioStats] = []         # last accounts of brokers that died
        self.restarts = 0
        self._up = threading.Event()
        self._final = threading.Event()
        self._sub = None
        self._ctl = None
        self._ctl_seq = 0

    def _on_stats(self, sample) -> None:
        try:
            s = decode(sample.payload.to_bytes(), expect=RadioStats)
        except CodecError as e:
            self.world.rejections.reject(e, str(sample.key_expr))
            return
        self.stats = s
        self._up.set()
        if s.final:
            self.final = s
            self._final.set()

    def argv(self) -> list[str]:
        w = self.world
        return [w.cfg.python or sys.executable, "-m", "world.broker", "--run", w.keys.run,
                "--agents", str(w.n), "--seed", str(w.cfg.seed), "--rate", str(w.cfg.rate),
                "--radio", json.dumps(dataclasses.asdict(w.radio_cfg)),
                *w.child_link("broker")]

    def start(self) -> None:
        from world.supervisor import _die_with_parent
        w = self.world
        if self._sub is None:
            self._sub = w.session.declare_subscriber(w.keys.radio_stats, self._on_stats)
            self._ctl = w.session.declare_publisher(w.keys.control("broker"))
        self._up.clear()
        log_dir = getattr(w.supervisor, "log_dir", None)
        out = open(log_dir / "broker.log", "ab") if log_dir else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.argv(), stdout=out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        if out is not subprocess.DEVNULL:
            out.close()
        deadline = time.monotonic() + self.ready_timeout
        while not self._up.wait(0.05):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the radio broker did not come up (exit code "
                                 f"{self.proc.poll()}); see {log_dir or 'its log'}")
        log.info("radio broker pid %d up", self.proc.pid)

    def poll(self) -> None:
        """Call from the main thread: restart a broker that died."""
        if self.proc is not None and self.proc.poll() is not None and self.final is None:
            rc = self.proc.returncode
            sys.stderr.write(f"\n*** the radio broker (pid {self.proc.pid}) exited with {rc}; "
                             f"restarting it: no packets are routed meanwhile ***\n")
            if self.stats is not None:
                self.earlier.append(self.stats)
                self.stats = None
            self.restarts += 1
            self.start()

    def _control(self, op: str) -> None:
        self._ctl_seq += 1
        self._ctl.put(encode(Control(seq=self._ctl_seq, t=time.time(), op=op, agents=[],
                                     args={}, origin="world")))

    def freeze(self, timeout: float = 5.0) -> RadioStats | None:
        """Stop routing and wait for the final account (None if it never came)."""
        if self.proc is None:
            return None
        deadline = time.monotonic() + timeout
        while not self._final.wait(0.2):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                log.warning("no final account from the radio broker")
                return None
            self._control("freeze")
        return self.final

    def counters(self) -> dict:
        """The run's per-packet counters: the final (or latest) account plus those of any
        broker instance that died; ``rejected`` (by reason) summed the same way."""
        out: dict = {"rejected": {}}
        for s in [*self.earlier, self.final or self.stats]:
            if s is None:
                continue
            for k, v in s.counters.items():
                if isinstance(v, int) and not isinstance(v, bool):
                    out[k] = out.get(k, 0) + v
                elif k == "rejected" and isinstance(v, dict):
                    for reason, x in v.items():
                        if isinstance(x, int):
                            out["rejected"][reason] = out["rejected"].get(reason, 0) + x
        return out

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            try:
                self._control("stop")
            except zenoh.ZError:
                pass
            try:
                self.proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        undeclare_quietly([h for h in (self._sub, self._ctl) if h is not None])
