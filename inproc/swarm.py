"""The whole swarm in one process, in lockstep, on a simulated clock, as fast as the CPU
allows: the world core and the plugins a real run assembles, the radio broker's core, and
every agent's own core, exchanging the same bytes a real run puts on the bus.

Why: the real swarm (a world process, a broker process, n agent processes, Zenoh over TCP)
runs in real time; algorithm checks and scenario sweeps need the same code paths without
the processes or the wait. What runs is exactly what runs in a real run: ``WorldCore``
(world/core.py) with the pure plugins of world/assemble.py in their order (coordination, the
chaos plugin, the collision judge, the central planner, the baseline's goal; the broker in
the radio plugin's place: inproc/radio.py), ``BrokerCore`` (world/broker/core.py), and one
``AgentCore`` (agent/core.py) per agent, built from the flags a spawned agent gets. What is
left out is only what needs a process: security, recording, the live view, fuzz floods.

One control period, fixed order (the shells' order, with no network in between):

    physics steps (each after the deliveries due by its start) -> world tick: truth, every
    agent's Obs (encoded) -> the broker's snapshot -> missions every 2 s -> each running
    agent's tick on its inbox -> its Cmd to the world core, its Heartbeat to the broker
    (``accept``) and the coordination tap, its Status to the world -> broker ``flush`` ->
    the fault plan (its requests are executed at the next tick, as over the bus)

A delivery lands in its receiver's inbox at its due time (the broker is flushed at every due
time between physics steps), so an agent hears what was sent in an earlier tick, never in
its own: the one-tick radio round of a real run, without its scheduling noise. Clocks: the
messages' ``t`` fields are a fixed synthetic epoch plus simulated time (the codec checks
them), so a run is a pure function of its configs and seed.
"""

from __future__ import annotations

import collections
import logging
import threading
import time

from agent.__main__ import config_from_argv
from agent.core import AgentCore
from agent.node import INBOX, MISSION_INBOX, OBS_INBOX
from mesh.codec import Rejections, encode
from mesh.keys import Keys
from mesh.messages import Cmd, Status
from mesh.procs import respawn_flags
from mesh.transport import LEASE_MS
from world.access import Security
from world.assemble import plugins_for
from world.broker.core import LOG_EVERY, snapshot_from_truth
from world.core import WorldCore
from world.node import MISSION_EVERY
from world.plugin import RunInfo
from world.radiolink import RadioLink
from world.summary import build_summary
from inproc.bus import InprocBus
from inproc.radio import InprocRadio

log = logging.getLogger("inproc")
EPOCH = 1_700_000_000.0     # s: the synthetic wall clock at simulated time 0
LEASE_S = LEASE_MS / 1000.0   # s: a hung agent's session expires at the router after this
RESPAWN_S = 1.0             # s of run time a respawned agent takes to come up (a new
                            # process: interpreter, imports, session; 0.89 and 0.99 s in a
                            # real run of examples/chaos/alloc_liars.toml)


class Inbox:
    """One agent's queued inputs, bounded as the process's are (oldest lost, counted)."""

    def __init__(self):
        self.obs: collections.deque = collections.deque(maxlen=OBS_INBOX)
        self.missions: collections.deque = collections.deque(maxlen=MISSION_INBOX)
        self.rx: collections.deque = collections.deque(maxlen=INBOX)
        self.overflow = 0

    def put(self, q: collections.deque, item) -> None:
        if len(q) == q.maxlen:
            self.overflow += 1
        q.append(item)

    @staticmethod
    def drain(q: collections.deque) -> list:
        out = list(q)
        q.clear()
        return out


class Agents:
    """The supervisor of the in-process agents, with the interface the chaos plugin uses
    (mesh/procs.py: ``AgentProcesses``): ``execute`` kill / stop / cont / respawn, ``procs``
    (who runs), ``exits``, ``stopped``. A kill takes the agent's core away (its liveliness
    goes down at once, its body leaves at the next period); a respawn brings a fresh core up
    ``respawn_s`` later with the request's flags and ``--rejoin``."""

    def __init__(self, swarm: "Swarm"):
        self.swarm = swarm
        self.procs: dict[int, AgentCore] = {}
        self.exits: dict[int, list[int]] = {}
        self.stopped: set[int] = set()
        self.pids_ever: list[int] = []               # no processes in-process
        self.extra: dict[int, list[str]] = {}
        self.coming: list[tuple[float, int]] = []    # (run time, id) of respawns under way
        self.leases: dict[int, float] = {}            # hung agent -> when its lease runs out

    def argv(self, i: int) -> list[str]:
        s = self.swarm
        return ["--id", str(i), "--run", s.keys.run, "--seed", str(s.cfg.seed),
                "--rate", str(s.cfg.rate), *s.cfg.agent_args, *self.extra.get(i, [])]

    def spawn(self, i: int) -> None:
        s = self.swarm
        self.procs[i] = AgentCore(config_from_argv(self.argv(i)))
        s.inbox[i] = Inbox()
        s.last_tick[i] = None
        s.liveliness(i, "up")

    def _gone(self, i: int, rc: int) -> None:
        if self.procs.pop(i, None) is not None:
            self.exits.setdefault(i, []).append(rc)
            self.stopped.discard(i)
            self.leases.pop(i, None)
            self.swarm.inbox.pop(i, None)
            if i in self.swarm.alive:
                self.swarm.liveliness(i, "down")

    def execute(self, op: str, i: int, extra: list[str]) -> bool:
        if op == "kill":
            if i not in self.procs:
                return False
            self._gone(i, -9)
            return True
        if op == "stop":
            if i not in self.procs:
                return False
            if i not in self.stopped:
                self.stopped.add(i)
                self.leases[i] = self.swarm.core.sim_t + LEASE_S
            return True
        if op == "cont":
            if i not in self.procs:
                return False
            self.stopped.discard(i)
            self.leases.pop(i, None)
            if i not in self.swarm.alive:          # its session comes back
                self.swarm.liveliness(i, "up")
            return True
        if any(j == i for _, j in self.coming):          # respawn
            return False
        self._gone(i, -9)
        self.extra[i] = respawn_flags(extra)
        self.coming.append((self.swarm.core.sim_t + self.swarm.respawn_s, i))
        return True

    def poll(self) -> None:
        """Respawns whose new agent is up by now; hung agents whose session lease ran out
        (the router drops a silent session: its liveliness goes down, its body stays)."""
        now = self.swarm.core.sim_t
        for i, t in list(self.leases.items()):
            if t <= now + 1e-9:
                del self.leases[i]
                if i in self.swarm.alive:
                    self.swarm.liveliness(i, "down")
        for t, i in sorted(self.coming):
            if t <= now + 1e-9:
                self.coming.remove((t, i))
                self.spawn(i)

    def running(self) -> list[int]:
        return sorted(self.procs)


class Context:
    """What a plugin's ``start`` gets (world/node.py: ``Context``), in-process."""

    def __init__(self, swarm: "Swarm"):
        self._s = swarm
        self.info: RunInfo = swarm.info
        self.bus: InprocBus = swarm.bus
        self.agents: Agents = swarm.agents
        self.rejections: Rejections = swarm.rejections

    def child_link(self, user=None) -> list[str]:
        return []

    def spawn(self, name, argv, *, term=False):
        raise RuntimeError(f"in-process runs start no processes ({name})")

    def request_stop(self, reason: str) -> None:
        self._s.request_stop(reason)

    def wall(self) -> float:
        return self._s.wall()


class Swarm:
    """``Swarm(run, sc, phys, radio, plan=None).run() -> summary``."""

    def __init__(self, run, sc, phys, radio, plan=None, respawn_s: float = RESPAWN_S):
        self.cfg, self.sc, self.phys, self.radio_cfg = run, sc, phys, radio
        self.keys = Keys(run.run)
        self.n = run.agents
        self.respawn_s = respawn_s
        self.rejections = Rejections("world.rejected")
        self.stop_event = threading.Event()
        self.stop_reason: str | None = None
        # the plugins a real run assembles, less the process-bound ones; the broker's core
        # in the radio plugin's place
        self.radio = InprocRadio()
        self._last_log = 0.0
        self.plugins = [self.radio if isinstance(p, RadioLink) else p
                        for p in plugins_for(run, sc, phys, self.keys, insecure=True)
                        if not isinstance(p, Security)]
        self.core = WorldCore(run, sc, phys, radio, self.plugins)
        self.info = RunInfo(run, sc, phys, radio, self.keys, self.core.spawn, self.core.goals,
                            None, self.core.arena.free_at)
        self.bus = InprocBus(self.keys, self.n, self.rejections)
        self.agents = Agents(self)
        self.inbox: dict[int, Inbox] = {}
        self.last_tick: dict[int, float | None] = {}
        self.status: dict[int, Status] = {}
        self.alive: set[int] = set()
        self.liveliness_events: list[dict] = []
        self.tick_ms: list[float] = []
        self.plan = plan
        self.faults = None
        self._last_flush_due = None

    # ---------------------------------------------------------------- clocks, membership
    def wall(self) -> float:
        return EPOCH + self.core.sim_t

    def liveliness(self, i: int, event: str) -> None:
        (self.alive.add if event == "up" else self.alive.discard)(i)
        self.liveliness_events.append({"agent": i, "event": event, "t": self.wall()})

    def request_stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
            log.info("run ends: %s", reason)
        self.stop_event.set()

    # ---------------------------------------------------------------- the radio
    def _deliver(self, upto: float) -> None:
        """Flush the broker at every due time up to ``upto`` (wall): each batch lands in
        its receiver's inbox stamped with the time it was published."""
        b = self.radio.core
        for _ in range(10_000):
            due = b.next_due(upto)
            if due is None or due > upto + 1e-9:
                return
            # due times are whole ms (the core floors them): publish just past the mark
            t = min(upto, due + 5e-4) if due < upto else upto
            out = b.flush(t)
            for r, data in out:
                box = self.inbox.get(r)
                if box is not None:
                    box.put(box.rx, (t, data))
            if not out and due >= upto:
                return

    # ---------------------------------------------------------------- one control tick
    def _missions(self) -> None:
        for i, box in self.inbox.items():
            box.put(box.missions, encode(self.core.mission_for(i)))

    def _tick(self, last_mission: list) -> None:
        core, keys, bus = self.core, self.keys, self.bus
        start = time.perf_counter()
        bus.pump()
        wall = self.wall()
        out = core.tick(wall, self.status, tuple(self.liveliness_events))
        b = self.radio.core
        b.snapshot = snapshot_from_truth(out.truth)      # truth first: the radio routes by it
        b.sim_now = out.truth.sim_t
        for o in out.obs:
            box = self.inbox.get(o.id)
            if box is not None:
                box.put(box.obs, encode(o))
        if wall - last_mission[0] > MISSION_EVERY:
            self._missions()
            last_mission[0] = wall
        self.tick_ms[-1] += (time.perf_counter() - start) * 1000.0   # the world's own work
        for i in self.agents.running():
            if i in self.agents.stopped:
                continue
            a, box = self.agents.procs[i], self.inbox[i]
            last = self.last_tick[i]
            if last is not None and a.rejoin_until is None and wall - last > a.cfg.stall_rejoin:
                a.relisten()                 # it was stopped: re-listen before acting
            self.last_tick[i] = wall
            res = a.tick(wall, box.drain(box.obs), box.drain(box.missions), box.drain(box.rx),
                         overflow=box.overflow)
            if res.cmd is not None:
                c = bus.take(keys.cmd(i), res.cmd, Cmd, sender_in_key=True)
                if c is not None:
                    core.command(c.id, c.vx, c.vy, wall)
            if res.tx is not None:
                b.accept(i, res.tx, wall)
                bus.publish_raw(keys.radio_tx(i), res.tx)     # the coordination tap hears it
            if res.status is not None:
                s = bus.take(keys.status(i), res.status, Status, sender_in_key=True)
                if s is not None:
                    self.status[s.id] = s
        self._deliver(wall)
        # the broker's delivery log, as the broker process publishes it (the world's tally)
        for msg in b.take_log(wall, force=wall - self._last_log >= LOG_EVERY):
            bus.publish(keys.radio_log, msg)
            self._last_log = wall
        if self.faults is not None:
            self.faults.heard(self.alive, {i: s.heading for i, s in self.status.items()})
            self.faults.advance(core.sim_t)

    # ---------------------------------------------------------------- main
    def run(self) -> dict:
        cfg, core = self.cfg, self.core
        duration = cfg.duration if cfg.duration is not None else self.sc.duration
        t0 = time.perf_counter()
        ctx = Context(self)
        for p in self.plugins:                    # in the assembled order
            p.start(ctx)
        if self.plan is not None:
            from inproc.chaos import InprocFaults
            self.faults = InprocFaults(self.plan, self.bus, self.keys, self.wall)
        for i in range(self.n):
            self.agents.spawn(i)
        self._missions()                          # what the world sends while agents start
        last_mission = [0.0]
        try:
            while not self.stop_event.is_set():
                self._deliver(self.wall())
                start = time.perf_counter()
                if core.tick_due():
                    self.agents.poll()
                    core.membership(self.alive, self.agents.stopped)
                core.step(self.wall())
                self.tick_ms.append((time.perf_counter() - start) * 1000.0)
                if core.tick_due():
                    self._tick(last_mission)
                if duration is not None and core.sim_t >= duration - 1e-9:
                    self.request_stop(f"the scenario's {duration:g} s are over")
                    break
        except KeyboardInterrupt:
            self.request_stop("interrupted")
        if self.stop_reason is None:
            self.stop_reason = "interrupted"
        wall_s = time.perf_counter() - t0
        self.bus.pump()
        summary = build_summary(core, cfg, self.sc, self.keys.run, self.plugins,
                                self.rejections, wall_s=wall_s, startup_s=0.0,
                                ended_by=self.stop_reason, agent_pids=[],
                                alive=set(self.alive), statuses=dict(self.status),
                                liveliness=list(self.liveliness_events),
                                tick_ms=self.tick_ms)
        for p in self.plugins:
            summary.update(p.finish(summary))
        for p in self.plugins:
            p.stop()
        self.bus.close()
        return summary


def run_swarm(run, sc, phys, radio, plan=None, **kw) -> dict:
    return Swarm(run, sc, phys, radio, plan, **kw).run()
