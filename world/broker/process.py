"""The radio broker process (``python -m world.broker``): the Zenoh shell around
``BrokerCore``.

It runs as its own process, started and watched by the world (``world/radiolink.py``), so
its work never waits for the world's interpreter (physics, the judge, sensing) and theirs
never waits for it. Every broadcast arrives on ``radio/tx/<id>``; per receiver and flush the
core's batches go out on ``radio/rx/<j>``.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import threading
import time

import zenoh

from mesh.codec import CodecError, encode, take
from mesh.keys import Keys
from mesh.messages import Control, Truth
from mesh.procs import settle_heap, stop_on_signals
from mesh.transport import add_transport_args, transport_from_args, undeclare_quietly
from world.broker.core import HOLD_S, LOG_EVERY, BrokerCore, snapshot_from_truth
from world.config import RadioConfig
from world.radio import make_model

log = logging.getLogger("world.broker")
IDLE_WAKE_S = 0.05                # the loop wakes at least this often (truth, control)
TX_INBOX = 1 << 16                # broadcasts waiting for the loop (newest kept)
STATS_EVERY = 1.0                 # s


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
        self.inbox.append((str(sample.key_expr), sample.payload.to_bytes(), time.time()))
        self._wake.set()

    def run(self) -> int:
        core, keys = self.core, self.keys
        session = self.transport.open(retry_s=30.0)
        RC = zenoh.handlers.RingChannel
        sub_tx = session.declare_subscriber(keys.radio_tx("*"), self._on_tx)
        sub_truth = session.declare_subscriber(keys.truth, RC(4))
        sub_ctl = session.declare_subscriber(keys.control("radio"), RC(1024))
        sub_me = session.declare_subscriber(keys.control("broker"), RC(64))
        # every receiver's publisher up front: declared lazily, the swarm's first flush
        # would wait for n declarations at once, the radio's worst lag of the run
        pubs: dict[int, zenoh.Publisher] = {
            r: session.declare_publisher(keys.radio_rx(r),
                                         congestion_control=zenoh.CongestionControl.DROP)
            for r in range(core.n)}
        pub_stats = session.declare_publisher(keys.radio_stats)
        pub_log = session.declare_publisher(keys.radio_log)
        token = session.liveliness().declare_token(keys.radio_alive)
        agent_id = keys.agent_id_from
        inbox = self.inbox
        last_stats = last_log = 0.0
        frozen_at: float | None = None
        final_sent = False
        try:
            settle_heap()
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
                    key, data, heard = inbox.popleft()
                    core.accept(agent_id(key), data, now, heard)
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
        t = take(sample.payload.to_bytes(), Truth, self.core.rejections, "world/truth",
                 max_id=self.core.n)
        if t is None:
            return
        self.core.snapshot = snapshot_from_truth(t)
        self.core.sim_now = t.sim_t

    def _control(self, sample) -> Control | None:
        return take(sample.payload.to_bytes(), Control, self.core.rejections,
                    str(sample.key_expr), max_id=self.core.n)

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

    stop_on_signals(proc.stop_event)
    return proc.run()
