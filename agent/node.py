"""The agent process shell: Zenoh session, liveliness, inboxes and the sensor-paced loop.

Per tick: drain sensor and radio inboxes (validating every message), update the neighbour
table, run the mission's behaviour, publish the velocity command and one radio broadcast.
A tick starts when a sensor reading arrives (sense, decide, act on fresh data; the whole
swarm then speaks at about the same moment, so the radio broker batches what each receiver
hears), or one control period after the last tick if none came. Never subscribes to world
truth. If the world goes away it holds still and waits; the client session reconnects when
the router is back.

The radio inbox never turns overload into stale decisions: per tick the agent drains every
batch that arrived, drops a packet older than its channel delay plus two control periods
(one for the network, one for waiting in the inbox: counted ``late``), and keeps only the
newest packet per sender.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass, field

import zenoh

from mesh.codec import MAX_ID, CodecError, Rejections, decode, encode, take
from mesh.keys import Keys
from mesh.messages import Cmd, Heartbeat, Mission, Obs, RadioBatch, Status
from mesh.params import MODE_PARAMS, ParamError, override
from mesh.rng import stream
from mesh.transport import Transport
from agent.behaviour import Decision, View
from agent.registry import MODES
from agent.neighbours import NeighbourTable

log = logging.getLogger("agent")
INBOX = 1024                # radio batches held between ticks (newest kept)
CONNECT_WARN_S = 3.0        # s without a router before the agent says so (keeps trying)


@dataclass
class AgentConfig:
    id: int
    run: str = "main"
    seed: int = 0
    rate: float = 20.0              # Hz
    neighbour_timeout: float = 0.6  # s of silence before a neighbour is dropped
    hold_after: float = 0.5         # s without sensor data before holding still
    status_every: float = 1.0       # s
    stall_rejoin: float = 1.0       # s: a loop gap this long (the process was stopped or
                                    # starved) makes the agent re-listen before it acts
    mode: str | None = None         # override the mission's mode
    lockstep: bool = False          # replay mode: tick on ReplayStep queries (agent/lockstep.py)
    params: dict = field(default_factory=dict)   # mission parameters the command line sets
                                                 # over the mission's (e.g. --consensus wmsr)
    rejoin: bool = False            # restarted: listen before moving, start from the neighbours
    byzantine: str | None = None    # chaos: broadcast lies with this strategy (agent/byzantine.py)
    byzantine_value: float | None = None   # chaos: the heading colluders push (rad)
    byzantine_bid: str = "max"      # chaos: an allocation liar's bid (agent/adversary.py)


class AgentNode:
    def __init__(self, cfg: AgentConfig, transport: Transport):
        self.cfg = cfg
        self.transport = transport
        self.keys = Keys(cfg.run)
        self.stop_event = threading.Event()
        self.rejections = Rejections(f"agent{cfg.id}.rejected")
        self.rx: collections.deque = collections.deque(maxlen=INBOX)   # (arrival t, batch)
        self.rx_overflow = 0
        self.obs_in: collections.deque = collections.deque(maxlen=64)  # newest readings
        self.mission_in: collections.deque = collections.deque(maxlen=16)
        self.obs_overflow = 0
        self.obs_ready = threading.Event()
        self.rx_account = {"batches": 0, "packets": 0, "late": 0, "superseded": 0,
                           "batch_gaps": 0}
        self._batch_seq = 0
        self.neighbours = NeighbourTable(cfg.id, cfg.neighbour_timeout)
        self.rng = stream(cfg.seed, "agent", cfg.id, "decide")
        self.behaviour = None
        self.behaviour_mode = None
        self.mission: Mission | None = None
        self.max_id = MAX_ID + 1
        self.seq = 0
        self.lat_ms: list[float] = []
        self.outputs: list = []         # (seq, vx, vy, heading) when recording decisions
        self.rx_taken = 0               # radio packets taken from the inbox (Cmd.rx_n)
        self.lockstep = None            # agent.lockstep.Lockstep when driven by a replay
        self.byzantine = None           # agent.byzantine.Byzantine when told to lie (chaos)
        self.adversary = None           # agent.adversary.Adversary: lies about claims or maps
        self.rejoin_until = None        # restarted: listen before speaking (agent/resilient.py)
        self.stalls = 0                 # loop stalls that triggered a re-listen
        if cfg.rejoin:
            self.rejoin_until = -1.0
        from agent.adversary import STRATEGIES as ADVERSARIES
        if cfg.byzantine in ADVERSARIES:
            from agent.adversary import Adversary
            self.adversary = Adversary(cfg.byzantine, seed=cfg.seed, agent_id=cfg.id,
                                       bid=cfg.byzantine_bid)
        elif cfg.byzantine:
            from agent.byzantine import Byzantine
            self.byzantine = Byzantine(seed=cfg.seed, agent_id=cfg.id, strategy=cfg.byzantine,
                                       value=cfg.byzantine_value)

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
        pub_cmd = session.declare_publisher(keys.cmd(cfg.id), express=True)
        pub_tx = session.declare_publisher(keys.radio_tx(cfg.id), express=True)
        pub_status = session.declare_publisher(keys.status(cfg.id))
        if cfg.lockstep:    # replay: ticks come from ReplayStep queries, not the wall clock
            from agent.lockstep import Lockstep
            self.lockstep = Lockstep(self, session)
            pub_cmd, pub_tx, pub_status = self.lockstep.publishers()
        log.info("agent %d up (run %s)", cfg.id, cfg.run)
        try:
            self._loop(pub_cmd, pub_tx, pub_status)
        finally:
            for s in subs:
                s.undeclare()
            token.undeclare()
            session.close()
        return 0

    def _take_obs(self) -> Obs | None:
        """Validate every queued reading (so each bad one is counted); keep the newest good."""
        newest = None
        while self.obs_in:
            o = take(self.obs_in.popleft(), Obs, self.rejections, "obs", sender=self.cfg.id)
            if o is None:
                continue
            if newest is None or o.seq >= newest.seq:
                newest = o
        if newest is not None:
            self.max_id = newest.n
        return newest

    def _take_mission(self) -> None:
        m = None
        while self.mission_in:
            cand = take(self.mission_in.popleft(), Mission, self.rejections, "mission",
                        sender=self.cfg.id)
            if cand is not None:
                m = cand
        if m is None:
            return
        mode = self.cfg.mode or m.mode
        if self.cfg.params:                  # command-line overrides (e.g. --consensus wmsr --F 2)
            try:
                m.params = override(m.params, self.cfg.params, MODE_PARAMS.get(mode, ()))
            except ParamError as e:           # flown with the mission's values, counted
                self.rejections.add("range", f"command-line parameter: {e}", "mission")
        self.mission = m
        if mode != self.behaviour_mode:
            cls = MODES.get(mode)
            if cls is None:
                self.rejections.add("range", f"unknown mode {mode!r}", "mission")
                return
            self.behaviour = cls(self.cfg.id, stream(self.cfg.seed, "agent", self.cfg.id, mode))
            self.behaviour_mode = mode
            if self.adversary is not None:      # chaos: its claims or map tiles are lies
                self.behaviour.compromise(self.adversary)

    def _drain_rx(self, now: float) -> None:
        """Every batch that arrived since the last tick: validate, drop late packets, keep
        the newest packet per sender, then update the neighbour table with those."""
        period = 1.0 / self.cfg.rate
        acc = self.rx_account
        newest: dict[int, tuple] = {}
        delay: dict[int, float] = {}
        while self.rx:
            t_recv, raw = self.rx.popleft()
            b = take(raw, RadioBatch, self.rejections, "rx", max_id=self.max_id,
                     sender=self.cfg.id, field="to")
            if b is None:
                continue
            if len(b.delay) != len(b.pk):
                self.rejections.add("schema", f"batch of {len(b.pk)} packets, "
                                              f"{len(b.delay)} delays", "rx")
                continue
            acc["batches"] += 1
            if self._batch_seq and b.seq > self._batch_seq + 1:
                acc["batch_gaps"] += b.seq - self._batch_seq - 1
            if b.seq > self._batch_seq or b.seq == 1:       # 1: a restarted broker
                self._batch_seq = b.seq
            self.rx_taken += len(b.pk)
            acc["packets"] += len(b.pk)
            for data, delay_ms in zip(b.pk, b.delay):
                try:
                    hb = decode(data, expect=Heartbeat, max_id=self.max_id)
                except CodecError as e:
                    self.rejections.reject(e, "rx")
                    continue
                if hb.id == self.cfg.id:
                    self.rejections.add("spoofed", "packet claims our own id", "rx")
                    continue
                if now - hb.t > delay_ms / 1000.0 + 2 * period:
                    acc["late"] += 1
                    continue
                old = newest.get(hb.id)
                if old is not None:
                    acc["superseded"] += 1
                    if (old[0].seq, old[0].t) >= (hb.seq, hb.t):
                        continue
                newest[hb.id] = (hb, t_recv)
                delay[hb.id] = delay_ms / 1000.0
        for i in sorted(newest):
            hb, t_recv = newest[i]
            # heard at the tick that takes it: one clock per tick keeps decisions replayable
            if self.neighbours.update(hb, now, delay[i]) and len(self.lat_ms) < 2000:
                self.lat_ms.append(max(0.0, t_recv - hb.t) * 1000.0)

    def decide(self, obs: Obs, now: float) -> Decision:
        view = View(self.cfg.id, now, obs.x, obs.y, obs.vx, obs.vy, obs.scan, obs.scan_range,
                    self.neighbours, self.mission, self.rng, sensed=obs.ext,
                    period=1.0 / self.cfg.rate)
        return self.behaviour.step(view)

    def _behaviour_report(self) -> dict:
        """What the behaviour reports in Status ext (e.g. its map, for scoring by the world)."""
        return self.behaviour.report() if self.behaviour is not None else {}

    def _rejoining(self, now: float, pub_cmd, obs: Obs) -> bool:
        """A restarted agent holds still and silent until it has heard its neighbours (or
        for at most ``rejoin.LISTEN_MAX`` s), then starts from their robust (median) heading
        instead of a random one: it rejoins without pulling anyone. True once done."""
        from agent.resilient import rejoin_heading, LISTEN_MAX, LISTEN_MIN
        if self.rejoin_until < 0:
            self.rejoin_until = now + LISTEN_MAX
            self.rejoin_from = now
        heard = [n.heading for n in self.neighbours.values()]
        if (heard and now - self.rejoin_from >= LISTEN_MIN) or now >= self.rejoin_until:
            h = rejoin_heading(heard)
            if h is not None:
                self.behaviour.heading = h
            self.rejoin_until = None
            return True
        pub_cmd.put(encode(Cmd(id=self.cfg.id, seq=self.seq, t=now, vx=0.0, vy=0.0,
                               obs_seq=obs.seq, rx_n=self.rx_taken)))
        return False

    def _resilience_report(self, now: float) -> dict:
        """What a resilient swarm reports in Status ext: the local robustness this agent
        sees, the neighbours it dropped lately (id, wall time: the world turns them into
        detection latencies), and whether it was told to lie."""
        out = {}
        stats = self.behaviour.robustness if self.behaviour is not None else None
        if stats:
            out["robust"] = stats
        dropped = [[i, round(t, 3)] for i, t in self.neighbours.dropped if now - t < 10.0]
        if dropped:
            out["dropped"] = dropped[-64:]
        del self.neighbours.dropped[:-64]
        if self.stalls:
            out["stalls"] = self.stalls
        if self.byzantine is not None:
            out["byzantine"] = self.byzantine.strategy
        if self.adversary is not None:
            out["byzantine"] = self.adversary.strategy
        return out

    def _loop(self, pub_cmd, pub_tx, pub_status) -> None:
        cfg = self.cfg
        period = 1.0 / cfg.rate
        last_obs: Obs | None = None
        last_obs_t = 0.0
        last_status = time.time()
        status_seq = 0
        heading = 0.0
        last_tick_m = None
        while not self.stop_event.is_set():
            now = time.time() if self.lockstep is None else self.lockstep.next_tick()
            if now is None:
                break
            tick_m = time.monotonic()
            if (self.lockstep is None and last_tick_m is not None and self.rejoin_until is None
                    and tick_m - last_tick_m > cfg.stall_rejoin):
                # we were frozen (SIGSTOP, a starved CPU): our heading and neighbour table are
                # seconds old; listen again and start from the neighbours' median, as after a
                # restart, instead of flying the stale state into the flock
                log.warning("agent %d: loop stalled %.1f s; re-listening before acting",
                            cfg.id, tick_m - last_tick_m)
                self.neighbours.table.clear()
                self.rejoin_until = -1.0
                self.stalls += 1
            last_tick_m = tick_m
            self.obs_ready.clear()          # a reading that arrives from now on wakes the next tick
            self._take_mission()
            o = self._take_obs()
            if o is not None:
                last_obs, last_obs_t = o, now
            self._drain_rx(now)
            self.neighbours.expire(now)
            fresh = last_obs is not None and now - last_obs_t <= cfg.hold_after
            if self.rejoin_until is not None and fresh and self.behaviour is not None:
                fresh = self._rejoining(now, pub_cmd, last_obs)
            if fresh and self.behaviour is not None and self.mission is not None:
                d = self.decide(last_obs, now)
                if not (math.isfinite(d.vx) and math.isfinite(d.vy)
                        and (d.est is None or all(map(math.isfinite, d.est)))):
                    d = Decision(0.0, 0.0, heading)
                heading = d.heading
                # the heartbeat carries the behaviour's filtered estimate when it keeps one
                bx, by, bvx, bvy = d.est if d.est is not None else (
                    last_obs.x, last_obs.y, last_obs.vx, last_obs.vy)
                if self.byzantine is not None:      # chaos: a compromised agent lies
                    lie = self.byzantine.step(now, heading,
                                              [n.heading for n in self.neighbours.values()],
                                              bx, by)
                    heading, bx, by = lie.heading, lie.x, lie.y
                self.seq += 1
                pub_cmd.put(encode(Cmd(id=cfg.id, seq=self.seq, t=now, vx=d.vx, vy=d.vy,
                                       obs_seq=last_obs.seq, rx_n=self.rx_taken)))
                pub_tx.put(encode(Heartbeat(id=cfg.id, seq=self.seq, t=time.time(),
                                            x=bx, y=by, vx=bvx, vy=bvy,
                                            heading=heading, ext=d.ext)))
            if (now - last_status >= cfg.status_every if self.lockstep is None
                    else self.lockstep.status_due):
                status_seq += 1
                rej = self.rejections.snapshot()
                if self.rx_overflow or self.obs_overflow:
                    rej["overflow"] = self.rx_overflow + self.obs_overflow
                pub_status.put(encode(Status(id=cfg.id, seq=status_seq, t=now,
                                             neighbours=self.neighbours.ids(), rejected=rej,
                                             lat_ms=self.lat_ms[:1000], heading=heading,
                                             rx=dict(self.rx_account),
                                             ext={"gaps": self.neighbours.gaps,
                                                  "sent": self.seq,
                                                  **self._behaviour_report(),
                                                  **self._resilience_report(now)})))
                self.lat_ms = []
                last_status = now
            if self.lockstep is not None:
                continue
            # the next tick: when the next sensor reading arrives, at the latest one period
            # after this tick began (no reading: hold still, keep reporting)
            self.obs_ready.wait(max(0.0, tick_m + 1.5 * period - time.monotonic()))
