"""The agent process shell: Zenoh session, liveliness, inboxes and the sensor-paced loop.

Per tick: hand what arrived (sensor readings, missions, radio batches) to the agent's core
(agent/core.py: validation, neighbour table, behaviour, the lies of a compromised agent) and
publish the velocity command, the radio broadcast and, about once a second, the Status it
returns. A tick starts when a sensor reading arrives (sense, decide, act on fresh data; the
whole swarm then speaks at about the same moment, so the radio broker batches what each
receiver hears), or one control period after the last tick if none came. Never subscribes
to world truth. If the world goes away it holds still and waits; the client session
reconnects when the router is back.

The radio inbox never turns overload into stale decisions: per tick the agent drains every
batch that arrived, drops a packet older than its channel delay plus two control periods
(one for the network, one for waiting in the inbox: counted ``late``), and keeps only the
newest packet per sender (agent/core.py). What stays here is what a process has: the
sockets, the wall clock, and the loop stall that makes the agent re-listen.
"""

from __future__ import annotations

import collections
import logging
import threading
import time

import zenoh

from mesh.procs import settle_heap
from mesh.keys import Keys
from mesh.transport import Transport
from agent.core import AgentConfig, AgentCore

__all__ = ["AgentConfig", "AgentNode", "INBOX"]

log = logging.getLogger("agent")
INBOX = 1024                # radio batches held between ticks (newest kept)
OBS_INBOX = 64              # sensor readings held between ticks
MISSION_INBOX = 16
CONNECT_WARN_S = 3.0        # s without a router before the agent says so (keeps trying)


def drain(q: collections.deque) -> list:
    out = []
    while q:
        out.append(q.popleft())
    return out


class AgentNode:
    def __init__(self, cfg: AgentConfig, transport: Transport):
        self.cfg = cfg
        self.transport = transport
        self.keys = Keys(cfg.run)
        self.stop_event = threading.Event()
        self.core = AgentCore(cfg, wall=time.time)
        self.rejections = self.core.rejections
        self.rx: collections.deque = collections.deque(maxlen=INBOX)   # (arrival t, batch)
        self.rx_overflow = 0
        self.obs_in: collections.deque = collections.deque(maxlen=OBS_INBOX)
        self.mission_in: collections.deque = collections.deque(maxlen=MISSION_INBOX)
        self.obs_overflow = 0
        self.obs_ready = threading.Event()

    # -- zenoh callbacks: keep them trivial, decode in the loop
    def _on_rx(self, sample: zenoh.Sample) -> None:
        if len(self.rx) == INBOX:
            self.rx_overflow += 1
        self.rx.append((time.time(), sample.payload.to_bytes()))

    def _on_obs(self, sample: zenoh.Sample) -> None:
        if len(self.obs_in) == self.obs_in.maxlen:         # a flood: the oldest is lost, counted
            self.obs_overflow += 1
        self.obs_in.append(sample.payload.to_bytes())
        self.obs_ready.set()

    def _on_mission(self, sample: zenoh.Sample) -> None:
        if len(self.mission_in) == self.mission_in.maxlen:
            self.obs_overflow += 1
        self.mission_in.append(sample.payload.to_bytes())

    def run(self) -> int:
        cfg, keys = self.cfg, self.keys
        session = self.transport.open(retry_s=-1, should_stop=self.stop_event.is_set,
                                      warn_after_s=CONNECT_WARN_S)
        token = session.liveliness().declare_token(keys.alive(cfg.id))
        subs = [session.declare_subscriber(keys.radio_rx(cfg.id), self._on_rx),
                session.declare_subscriber(keys.obs(cfg.id), self._on_obs),
                session.declare_subscriber(keys.mission(cfg.id), self._on_mission)]
        log.info("agent %d up (run %s)", cfg.id, cfg.run)
        try:
            if cfg.lockstep:    # replay: ticks come from ReplayStep queries, not the wall clock
                from agent.lockstep import Lockstep
                Lockstep(self.core, session, keys, self.stop_event).run()
            else:
                pubs = (session.declare_publisher(keys.cmd(cfg.id), express=True),
                        session.declare_publisher(keys.radio_tx(cfg.id), express=True),
                        session.declare_publisher(keys.status(cfg.id)))
                settle_heap()
                self._loop(*pubs)
        finally:
            for s in subs:
                s.undeclare()
            token.undeclare()
            session.close()
        return 0

    def _loop(self, pub_cmd, pub_tx, pub_status) -> None:
        cfg, core = self.cfg, self.core
        period = 1.0 / cfg.rate
        core.last_status = time.time()
        last_tick_m = None
        while not self.stop_event.is_set():
            now = time.time()
            tick_m = time.monotonic()
            if (last_tick_m is not None and core.rejoin_until is None
                    and tick_m - last_tick_m > cfg.stall_rejoin):
                # we were frozen (SIGSTOP, a starved CPU): re-listen before acting
                log.warning("agent %d: loop stalled %.1f s; re-listening before acting",
                            cfg.id, tick_m - last_tick_m)
                core.relisten()
            last_tick_m = tick_m
            self.obs_ready.clear()          # a reading that arrives from now on wakes the next tick
            out = core.tick(now, drain(self.obs_in), drain(self.mission_in), drain(self.rx),
                            overflow=self.rx_overflow + self.obs_overflow)
            if out.cmd is not None:
                pub_cmd.put(out.cmd)
            if out.tx is not None:
                pub_tx.put(out.tx)
            if out.status is not None:
                pub_status.put(out.status)
            # the next tick: when the next sensor reading arrives, at the latest one period
            # after this tick began (no reading: hold still, keep reporting)
            self.obs_ready.wait(max(0.0, tick_m + 1.5 * period - time.monotonic()))
