"""One agent's tick on plain data: bytes and a clock in, bytes out. No Zenoh, no threads.

Why: the Zenoh process (agent/node.py), the replay lockstep (agent/lockstep.py) and the
in-process swarm (inproc/) must run exactly the same code, including the codec's checks, so
a decision made in one is the decision made in the others. The shells only move bytes and
keep the clocks; everything an agent decides and reports is here.

Per tick, fixed order: take the newest mission (command-line parameters over it; a new mode
builds its behaviour, a compromised agent's behaviour lies), take every queued sensor reading
(each validated, the newest kept), drain every radio batch that arrived (each batch validated;
then from each packet's header, which the broker wrote when it validated the packet, a packet
older than its channel delay plus two control periods is dropped ``late`` and only the newest
packet per sender is kept, the others ``superseded``, before any packet is decoded; only the
kept ones are), expire silent neighbours, rejoin after a restart or a stall (hold still and
silent until the neighbours were heard, then start from their median heading), decide, the
Byzantine lie when told to, Cmd + Heartbeat out, and Status every ``status_every`` s (or when
the replay says so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable

from mesh.codec import MAX_ID, CodecError, Rejections, decode, encode, take
from mesh.messages import Cmd, Heartbeat, Mission, Obs, RadioBatch, Status
from mesh.params import MODE_PARAMS, ParamError, override
from mesh.rng import stream
from agent.behaviour import Decision, View
from agent.registry import MODES
from agent.neighbours import NeighbourTable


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


@dataclass
class TickOut:
    """What one tick publishes: each None when this tick sends none."""
    cmd: bytes | None = None        # agent/<i>/cmd
    tx: bytes | None = None         # radio/tx/<i>
    status: bytes | None = None     # agent/<i>/status


class AgentCore:
    """Everything one agent knows and decides. ``tick(now, obs, missions, rx)`` with the raw
    bytes that arrived since the last tick; ``wall`` stamps the heartbeat (the sender's
    clock: wall time in a process, the simulated clock in-process)."""

    def __init__(self, cfg: AgentConfig, wall: Callable[[], float] | None = None,
                 started: float | None = None):
        self.cfg = cfg
        self.wall = wall
        self.rejections = Rejections(f"agent{cfg.id}.rejected")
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
        self.rx_taken = 0               # radio packets taken from the inbox (Cmd.rx_n)
        self.byzantine = None           # agent.byzantine.Byzantine when told to lie (chaos)
        self.adversary = None           # agent.adversary.Adversary: lies about claims or maps
        self.rejoin_until = None        # restarted: listen before speaking (agent/resilient.py)
        self.rejoin_from = 0.0
        self.stalls = 0                 # loop stalls that triggered a re-listen
        self.last_obs: Obs | None = None
        self.last_obs_t = 0.0
        self.last_status = started      # None: the first tick's clock
        self.status_seq = 0
        self.heading = 0.0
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

    # ---------------------------------------------------------------- inputs
    def take_obs(self, raws: Iterable[bytes]) -> Obs | None:
        """Validate every queued reading (so each bad one is counted); keep the newest good."""
        newest = None
        for raw in raws:
            o = take(raw, Obs, self.rejections, "obs", sender=self.cfg.id)
            if o is None:
                continue
            if newest is None or o.seq >= newest.seq:
                newest = o
        if newest is not None:
            self.max_id = newest.n
        return newest

    def take_mission(self, raws: Iterable[bytes]) -> None:
        m = None
        for raw in raws:
            cand = take(raw, Mission, self.rejections, "mission", sender=self.cfg.id)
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

    def drain_rx(self, now: float, batches: Iterable[tuple[float, bytes]]) -> None:
        """Every batch that arrived since the last tick ((arrival time, bytes)): from each
        packet's header alone (the broker's, who validated the packet; only the broker may
        publish a batch) drop the late ones and keep the newest per sender; decode only
        those, then update the neighbour table with them."""
        period2 = 2.0 / self.cfg.rate
        acc = self.rx_account
        me = self.cfg.id
        newest: dict[int, list] = {}      # sender -> [seq, t, packet, delay s, arrival]
        for t_recv, raw in batches:
            b = take(raw, RadioBatch, self.rejections, "rx", max_id=self.max_id,
                     sender=me, field="to")
            if b is None:
                continue
            pk, src = b.pk, b.src
            n = len(pk)
            if not len(b.delay) == len(src) == len(b.sseq) == len(b.sent) == n:
                self.rejections.add("schema", f"batch of {n} packets, {len(b.delay)} delays, "
                                              f"{len(src)} headers", "rx")
                continue
            acc["batches"] += 1
            if self._batch_seq and b.seq > self._batch_seq + 1:
                acc["batch_gaps"] += b.seq - self._batch_seq - 1
            if b.seq > self._batch_seq or b.seq == 1:       # 1: a restarted broker
                self._batch_seq = b.seq
            self.rx_taken += n
            acc["packets"] += n
            for i, q, t, data, delay_ms in zip(src, b.sseq, b.sent, pk, b.delay):
                if i == me:
                    self.rejections.add("spoofed", "packet claims our own id", "rx")
                    continue
                delay = delay_ms / 1000.0
                if now - t > delay + period2:
                    acc["late"] += 1
                    continue
                old = newest.get(i)
                if old is not None:
                    acc["superseded"] += 1
                    if (old[0], old[1]) >= (q, t):
                        continue
                newest[i] = [q, t, data, delay, t_recv]
        for i in sorted(newest):
            q, t, data, delay, t_recv = newest[i]
            try:
                hb = decode(data, expect=Heartbeat, max_id=self.max_id)
            except CodecError as e:
                self.rejections.reject(e, "rx")
                continue
            if (hb.id, hb.seq, hb.t) != (i, q, t):    # the broker read it otherwise: a forgery
                self.rejections.add("spoofed", f"packet of {hb.id} under the header of {i}",
                                    "rx")
                continue
            # heard at the tick that takes it: one clock per tick keeps decisions replayable
            if self.neighbours.update(hb, now, delay) and len(self.lat_ms) < 2000:
                self.lat_ms.append(max(0.0, t_recv - hb.t) * 1000.0)

    def relisten(self) -> None:
        """The shell saw the loop stall (SIGSTOP, a starved CPU): the heading and neighbour
        table are seconds old; listen again and start from the neighbours' median, as after
        a restart, instead of flying the stale state into the flock."""
        self.neighbours.table.clear()
        self.rejoin_until = -1.0
        self.stalls += 1

    # ---------------------------------------------------------------- deciding
    def decide(self, obs: Obs, now: float) -> Decision:
        view = View(self.cfg.id, now, obs.x, obs.y, obs.vx, obs.vy, obs.scan, obs.scan_range,
                    self.neighbours, self.mission, self.rng, sensed=obs.ext,
                    period=1.0 / self.cfg.rate)
        return self.behaviour.step(view)

    def _rejoining(self, now: float, obs: Obs, out: TickOut) -> bool:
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
        out.cmd = encode(Cmd(id=self.cfg.id, seq=self.seq, t=now, vx=0.0, vy=0.0,
                             obs_seq=obs.seq, rx_n=self.rx_taken))
        return False

    def _behaviour_report(self) -> dict:
        """What the behaviour reports in Status ext (e.g. its map, for scoring by the world)."""
        return self.behaviour.report() if self.behaviour is not None else {}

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

    def tick(self, now: float, obs: Iterable[bytes] = (), missions: Iterable[bytes] = (),
             rx: Iterable[tuple[float, bytes]] = (), *, status: bool | None = None,
             overflow: int = 0) -> TickOut:
        """One tick at clock ``now`` on what arrived since the last: sensor readings,
        missions, radio batches ((arrival time, bytes)). ``status``: report now (None: when
        ``status_every`` s have passed); ``overflow``: inbox samples the shell lost so far."""
        cfg = self.cfg
        out = TickOut()
        if self.last_status is None:
            self.last_status = now
        self.take_mission(missions)
        o = self.take_obs(obs)
        if o is not None:
            self.last_obs, self.last_obs_t = o, now
        self.drain_rx(now, rx)
        self.neighbours.expire(now)
        last_obs = self.last_obs
        fresh = last_obs is not None and now - self.last_obs_t <= cfg.hold_after
        if self.rejoin_until is not None and fresh and self.behaviour is not None:
            fresh = self._rejoining(now, last_obs, out)
        if fresh and self.behaviour is not None and self.mission is not None:
            d = self.decide(last_obs, now)
            if not (math.isfinite(d.vx) and math.isfinite(d.vy)
                    and (d.est is None or all(map(math.isfinite, d.est)))):
                d = Decision(0.0, 0.0, self.heading)
            heading = self.heading = d.heading
            # the heartbeat carries the behaviour's filtered estimate when it keeps one
            bx, by, bvx, bvy = d.est if d.est is not None else (
                last_obs.x, last_obs.y, last_obs.vx, last_obs.vy)
            if self.byzantine is not None:      # chaos: a compromised agent lies
                lie = self.byzantine.step(now, heading,
                                          [n.heading for n in self.neighbours.values()],
                                          bx, by)
                heading, bx, by = lie.heading, lie.x, lie.y
                self.heading = heading
            self.seq += 1
            out.cmd = encode(Cmd(id=cfg.id, seq=self.seq, t=now, vx=d.vx, vy=d.vy,
                                 obs_seq=last_obs.seq, rx_n=self.rx_taken))
            out.tx = encode(Heartbeat(id=cfg.id, seq=self.seq,
                                      t=self.wall() if self.wall is not None else now,
                                      x=bx, y=by, vx=bvx, vy=bvy, heading=heading, ext=d.ext))
        if now - self.last_status >= cfg.status_every if status is None else status:
            self.status_seq += 1
            rej = self.rejections.snapshot()
            if overflow:
                rej["overflow"] = overflow
            out.status = encode(Status(id=cfg.id, seq=self.status_seq, t=now,
                                       neighbours=self.neighbours.ids(), rejected=rej,
                                       lat_ms=self.lat_ms[:1000], heading=self.heading,
                                       rx=dict(self.rx_account),
                                       ext={"gaps": self.neighbours.gaps,
                                            "sent": self.seq,
                                            **self._behaviour_report(),
                                            **self._resilience_report(now)}))
            self.lat_ms = []
            self.last_status = now
        return out
