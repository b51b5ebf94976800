"""The world process's shell: the Zenoh session (the swarm's embedded router), inboxes,
pacing, the agents' processes, the summary. It only moves bytes; the simulation is
``WorldCore`` (world/core.py) and everything else a run does is a plugin
(world/plugin.py), assembled in world/assemble.py.

Per physics step: drain the agents' commands into the core, step it. Per control tick:
drain Status reports, hand the core who is alive, tick it, publish its truth (the radio
broker routes against it) and then every agent's reading; deliver the plugins' bus
messages; telemetry and the live line once a second, missions every 2 s. The run ends at the
scenario's duration, when a plugin asks (``request_stop``), or on SIGINT/SIGTERM.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
import zenoh

from mesh import PROTOCOL_VERSION
from mesh import params as P
from mesh.codec import CodecError, Rejections, encode, take
from mesh.keys import Keys
from mesh.messages import ArenaInfo, Cmd, Status, Summary, Telemetry
from mesh.runconfig import RunConfig as RunConfigStruct
from mesh.summary import check_summary
from mesh.tasks import task_kind
from mesh.procs import AgentProcesses, die_with_parent, settle_heap, term_with_parent
from mesh.transport import Transport, undeclare_quietly
from world.classes import roster_for
from world.config import PhysicsConfig, RadioConfig, RunConfig, Scenario
from world.core import WorldCore, scenario_params
from world.plugin import Plugin, RunInfo, Setup
from world.summary import build_summary

log = logging.getLogger("world")
ARENA_EVERY = 1.0         # s between ArenaInfo messages (recorders, viewers)
MISSION_EVERY = 2.0       # s between mission re-sends (a late joiner learns its task)
INBOX_PER_AGENT = 64      # queued samples per agent before the oldest is lost (counted)


def resolved_config(cfg: RunConfig, sc: Scenario, phys: PhysicsConfig,
                    radio: RadioConfig) -> dict:
    """The run's resolved configuration as ``ArenaInfo.config`` carries it
    (mesh/runconfig.py): the run, scenario, physics and radio settings, every parameter
    group resolved from the scenario's ``[params]`` (the values the run uses, so a recording
    is re-scored with them) and, in a team of classes, the roster; as JSON types, checked
    against its declaration (a world bug otherwise, said at start)."""
    scenario = dataclasses.asdict(sc)
    for resolved_elsewhere in ("params", "classes"):
        scenario.pop(resolved_elsewhere)
    out = {"run": dataclasses.asdict(cfg), "scenario": scenario,
           "physics": dataclasses.asdict(phys), "radio": dataclasses.asdict(radio),
           "protocol": PROTOCOL_VERSION,
           "params": P.resolve(P.GROUPS.values(), scenario_params(sc))}
    roster = roster_for(sc, phys, cfg.agents)
    if roster.declared:               # who has which class (the recorder's scene colours them)
        out["classes"] = roster.describe()
    out = json.loads(json.dumps(out, default=str))
    RunConfigStruct.check("config", out)
    return out


class Bus:
    """The plugins' window on the bus: subscriptions whose messages arrive decoded and
    checked (malformed, unknown ids and senders spoofing another's key are rejected and
    counted) on the main thread, when the shell pumps; and publishing."""

    def __init__(self, session: zenoh.Session, keys: Keys, n: int, rejections: Rejections):
        self.session, self.keys, self.n, self.rejections = session, keys, n, rejections
        self._subs: list[tuple] = []

    def subscribe(self, key: str, cls, handler, *, sender_in_key: bool = False,
                  size: int = 4096) -> None:
        """``handler(msg, key)`` for each valid ``cls`` message on ``key`` (a key
        expression); with ``sender_in_key`` the message's ``id`` must be the key's."""
        q: collections.deque = collections.deque(maxlen=size)

        def on_sample(sample: zenoh.Sample) -> None:
            if len(q) == q.maxlen:
                self.rejections.add("overflow", "plugin inbox full", str(sample.key_expr))
            q.append((str(sample.key_expr), sample.payload.to_bytes()))
        sub = self.session.declare_subscriber(key, on_sample)
        self._subs.append((sub, q, cls, handler, sender_in_key))

    def tap(self, key: str, size: int) -> "Tap":
        """Raw bytes on ``key`` (a key expression) in a ring of ``size`` (the oldest lost
        when full), drained by the plugin on the main thread: no callback competes with
        physics for the GIL, nothing is decoded that the plugin does not read."""
        return Tap(self.session.declare_subscriber(key, zenoh.handlers.RingChannel(size)))

    def take(self, key: str, data: bytes, cls, sender_in_key: bool = False):
        """Decode one message; None (counted) if bad or, with ``sender_in_key``, spoofed."""
        return take(data, cls, self.rejections, key, max_id=self.n,
                    sender=self.keys.agent_id_from(key) if sender_in_key else None)

    def pump(self) -> None:
        for _, q, cls, handler, own in self._subs:
            while q:
                key, data = q.popleft()
                m = self.take(key, data, cls, own)
                if m is not None:
                    handler(m, key)

    def publish(self, key: str, msg) -> None:
        try:
            self.session.put(key, encode(msg))
        except zenoh.ZError as e:
            log.warning("%s not published: %s", key, e)

    def close(self) -> None:
        undeclare_quietly([s[0] for s in self._subs])


class Tap:
    """A ring of raw samples (``Bus.tap``): ``drain()`` gives [(key, bytes)] in arrival order."""

    def __init__(self, sub):
        self._sub = sub

    def drain(self) -> list[tuple[str, bytes]]:
        out = []
        while (sample := self._sub.try_recv()) is not None:
            out.append((str(sample.key_expr), sample.payload.to_bytes()))
        return out

    def close(self) -> None:
        undeclare_quietly([self._sub])


class Context:
    """What a plugin's ``start`` gets: the run as configured, the bus, processes, and the
    only way to end the run."""

    def __init__(self, world: "World"):
        self._w = world
        self.info: RunInfo = world.info
        self.bus: Bus = world.bus
        self.agents: AgentProcesses = world.agents
        self.rejections: Rejections = world.rejections

    def child_link(self, user: str | None = None) -> list[str]:
        return self._w.child_link(user)

    def resolved_config(self) -> dict:
        return self._w.resolved_config()

    def spawn(self, name: str, argv: list[str], *, term: bool = False) -> subprocess.Popen:
        """Start a helper process of the run (its log beside the agents'); it gets SIGKILL,
        or SIGTERM with ``term``, when the world dies."""
        log_dir = self.info.log_dir
        out = open(Path(log_dir) / f"{name}.log", "ab") if log_dir else subprocess.DEVNULL
        p = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL,
                             preexec_fn=term_with_parent if term else die_with_parent,
                             env={**os.environ, "PYTHONUNBUFFERED": "1"})
        if out is not subprocess.DEVNULL:
            out.close()
        log.info("%s pid %d", name, p.pid)
        return p

    def request_stop(self, reason: str) -> None:
        self._w.request_stop(reason)

    @staticmethod
    def wall() -> float:
        """The run's clock for stamps plugins compare with the agents' (wall time here; the
        in-process swarm's simulated clock there)."""
        return time.time()


class World:
    def __init__(self, run: RunConfig, scenario: Scenario, phys: PhysicsConfig,
                 radio: RadioConfig, transport: Transport, plugins: list[Plugin] = ()):
        self.cfg, self.sc, self.phys, self.radio_cfg = run, scenario, phys, radio
        self.transport = transport
        self.plugins = list(plugins)
        self.keys = Keys(run.run)
        self.n = run.agents
        self.rejections = Rejections("world.rejected")
        self.stop_event = threading.Event()
        self.stop_reason: str | None = None
        self.alive: set[int] = set()
        self.liveliness_events: list[dict] = []
        self.status: dict[int, Status] = {}
        self.agent_flags: list = []
        self.startup_s = 0.0
        self._config: dict | None = None     # resolved_config, once
        self._lock = threading.Lock()       # liveliness callback vs the main thread only

    # ---------------------------------------------------------------- the shell's edges
    def _on_alive(self, sample: zenoh.Sample) -> None:
        i = self.keys.agent_id_from(str(sample.key_expr))
        if i is None or not 0 <= i < self.n:
            self.rejections.add("unknown_id", "liveliness token", str(sample.key_expr))
            return
        up = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            (self.alive.add if up else self.alive.discard)(i)
            self.liveliness_events.append({"agent": i, "event": "up" if up else "down",
                                           "t": time.time()})
        log.info("agent %d %s", i, "up" if up else "down")

    def _inbox(self, q: collections.deque):
        """A callback that only queues the sample (the main loop decodes it): nothing slow
        runs on Zenoh's threads, and a full queue loses its oldest, counted."""
        def on_sample(sample: zenoh.Sample) -> None:
            if len(q) == q.maxlen:
                self.rejections.add("overflow", "world inbox full", str(sample.key_expr))
            q.append((str(sample.key_expr), sample.payload.to_bytes()))
        return on_sample

    def _drain_cmds(self) -> None:
        now = time.time()
        q = self._cmd_in
        while q:
            key, data = q.popleft()
            c = self.bus.take(key, data, Cmd, sender_in_key=True)
            if c is not None:
                self.core.command(c.id, c.vx, c.vy, now)

    def _drain_status(self) -> None:
        q = self._status_in
        while q:
            key, data = q.popleft()
            s = self.bus.take(key, data, Status, sender_in_key=True)
            if s is not None:
                self.status[s.id] = s

    def request_stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
            log.info("run ends: %s", reason)
        self.stop_event.set()

    # ---------------------------------------------------------------- helpers
    def child_link(self, user: str | None = None) -> list[str]:
        """How a process the world starts on its own host reaches the world's router: the
        endpoint it listens on (over loopback), the TLS root certificate when it listens on
        TLS, the link queue it gave itself, and ``user``'s credentials on a secure bus."""
        ep = self.transport.listen[0].replace("0.0.0.0", "127.0.0.1")
        argv = ["--connect", ep]
        for k, v in self.transport.extra.items():
            if k.startswith(("transport/link/tx/queue", "transport/link/tls/root_ca")):
                argv += ["--cfg", f"{k}:{v}"]
        if user is not None and self.creds_dir is not None:
            argv += ["--credentials", str(Path(self.creds_dir) / f"{user}.cred")]
        return argv

    @property
    def creds_dir(self):
        return self.setup.credentials_dir

    def agent_argv(self, i: int) -> list[str]:
        argv = ["--id", str(i), *self.child_link(), "--run", self.keys.run,
                "--seed", str(self.cfg.seed), "--rate", str(self.cfg.rate)]
        argv += list(self.cfg.agent_args)
        for extra in self.agent_flags:
            argv += extra(i)
        return argv

    def resolved_config(self) -> dict:
        """The run's resolved configuration (``resolved_config`` above), once."""
        if self._config is None:
            self._config = resolved_config(self.cfg, self.sc, self.phys, self.radio_cfg)
        return self._config

    def _arena_info(self) -> ArenaInfo:
        sc, core = self.sc, self.core
        extra: dict = {}
        for p in self.plugins:
            extra.update(p.describe())
        return ArenaInfo(t=time.time(), size=[float(v) for v in sc.arena],
                         obstacles=[[[float(a), float(b)] for a, b in poly]
                                    for poly in sc.obstacles],
                         radio_range=float(self.radio_cfg.range), radius=float(self.phys.radius),
                         config=self.resolved_config(),
                         starts=[[float(x), float(y)] for x, y in core.spawn],
                         goals=[[float(g[0]), float(g[1])] if g is not None else None
                                for g in core.goals] if core.goals else [],
                         tasks=[[float(v) for v in t[:3]] for t in extra.get("tasks", [])],
                         task_kinds=[list(task_kind(t)) for t in extra.get("tasks", [])]
                         if any(len(t) >= 5 for t in extra.get("tasks", [])) else [])

    def _progress(self, line: str) -> None:
        if sys.stderr.isatty():
            sys.stderr.write("\r\x1b[2K" + line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    # ---------------------------------------------------------------- main
    def run(self) -> dict:
        cfg, sc, keys = self.cfg, self.sc, self.keys
        setup = self.setup = Setup(self.transport.extra)
        for p in self.plugins:
            p.configure(setup)
        self.agent_flags = setup.agent_flags
        log.info("config: %s", json.dumps(self.resolved_config(), default=str))
        session = self.session = self.transport.open()
        self.core = core = WorldCore(cfg, sc, self.phys, self.radio_cfg, self.plugins)
        log_dir = Path(cfg.log_dir) / f"{keys.run}-{int(time.time())}"
        quota = None
        if cfg.agent_cpu_quota:
            from mesh.cpuquota import CpuQuota
            quota = CpuQuota(keys.run, cfg.agent_cpu_quota)
        self.agents = AgentProcesses(self.agent_argv, log_dir if cfg.spawn else None,
                                     cfg.python, nice=cfg.agent_nice, quota=quota)
        self.info = RunInfo(cfg, sc, self.phys, self.radio_cfg, keys, core.spawn, core.goals,
                            log_dir if cfg.spawn else None, core.arena.free_at)
        self.bus = Bus(session, keys, self.n, self.rejections)
        self._pub_obs = {i: session.declare_publisher(
            keys.obs(i), express=True, congestion_control=zenoh.CongestionControl.DROP)
            for i in range(self.n)}
        self._pub_mission = {i: session.declare_publisher(keys.mission(i))
                             for i in range(self.n)}
        self._pub_truth = session.declare_publisher(keys.truth)
        self._pub_tel = session.declare_publisher(keys.telemetry)
        self._cmd_in = collections.deque(maxlen=max(4096, INBOX_PER_AGENT * self.n))
        self._status_in = collections.deque(maxlen=max(4096, 16 * self.n))
        subs = [session.declare_subscriber(keys.cmd("*"), self._inbox(self._cmd_in)),
                session.declare_subscriber(keys.status("*"), self._inbox(self._status_in)),
                session.liveliness().declare_subscriber(keys.alive("*"), self._on_alive,
                                                        history=True)]
        started: list[Plugin] = []
        try:
            ctx = Context(self)
            for p in self.plugins:                    # in the assembled order
                p.start(ctx)
                started.append(p)
            self._last_arena = 0.0
            self._publish_arena()
            if cfg.spawn:
                for i in range(self.n):
                    self.agents.spawn(i)
            self._wait_for_agents()
            settle_heap()
            wall_s = self._loop()
            summary = self._summary(wall_s)
            self._publish_summary(summary)
            for p in self.plugins:
                summary.update(p.finish(summary))
            return summary
        finally:
            self.agents.shutdown()
            for p in reversed(started):
                p.stop()
            self.bus.close()
            undeclare_quietly(subs)
            session.close()

    def _publish_arena(self) -> None:
        if time.monotonic() - self._last_arena >= ARENA_EVERY:
            self.bus.publish(self.keys.arena, self._arena_info())
            self._last_arena = time.monotonic()

    def _publish_missions(self) -> None:
        for i, pub in self._pub_mission.items():
            pub.put(encode(self.core.mission_for(i)))

    def _housekeeping(self) -> None:
        """What the main thread does between physics steps now and then."""
        self.agents.poll()
        self._drain_status()
        self.bus.pump()
        self._publish_arena()

    def _wait_for_agents(self) -> None:
        t0 = time.monotonic()
        last_note = 0.0
        while not self.stop_event.is_set():
            with self._lock:
                up = len(self.alive)
            if up >= self.n:
                break
            if time.monotonic() - t0 > self.cfg.start_timeout:
                log.warning("only %d/%d agents alive after %.0f s; starting anyway", up, self.n,
                            self.cfg.start_timeout)
                break
            if time.monotonic() - last_note > 0.5:
                self._publish_missions()
                last_note = time.monotonic()
                if self.cfg.progress:
                    self._progress(f"waiting for agents: {up}/{self.n} alive")
            self._housekeeping()
            time.sleep(0.02)
        self.startup_s = time.monotonic() - t0
        log.info("%d/%d agents alive after %.2f s", len(self.alive), self.n, self.startup_s)

    def _loop(self) -> float:
        cfg, core = self.cfg, self.core
        duration = cfg.duration if cfg.duration is not None else self.sc.duration
        self.tick_ms: list[float] = []
        last_tel = last_mission = 0.0
        wall0 = time.monotonic()
        self.started_wall = time.time()
        while not self.stop_event.is_set():
            tick_start = time.perf_counter()
            self._drain_cmds()
            if core.tick_due():
                with self._lock:
                    alive = set(self.alive)
                core.membership(alive, self.agents.stopped)
            core.step(time.time())
            if core.tick_due():
                self._drain_status()
                self.bus.pump()
                with self._lock:
                    liveliness = tuple(self.liveliness_events)
                wall = time.time()
                out = core.tick(wall, self.status, liveliness)
                self._pub_truth.put(encode(out.truth))      # truth first: the radio routes by it
                for o in out.obs:
                    self._pub_obs[o.id].put(encode(o))
                if wall - last_mission > MISSION_EVERY:
                    self._publish_missions()
                    last_mission = wall
                if wall - last_tel >= 1.0:
                    self._telemetry(out, wall, time.monotonic() - wall0)
                    last_tel = wall
                self._publish_arena()
            else:                      # agents whose sensor phase is this step
                for o in core.sense_due(time.time()):
                    self._pub_obs[o.id].put(encode(o))
            if core.k % 10 == 0:       # exit codes need no 100 Hz polling
                self.agents.poll()
            self.tick_ms.append((time.perf_counter() - tick_start) * 1000.0)
            if duration is not None and core.sim_t >= duration - 1e-9:
                self.request_stop(f"the scenario's {duration:g} s are over")
                break
            # sleep to the deadline of the next physics step (catch up without sleeping)
            delay = wall0 + core.k * core.dt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        if self.stop_reason is None:
            self.stop_reason = "interrupted"
        if cfg.progress and sys.stderr.isatty():
            sys.stderr.write("\n")
        return time.monotonic() - wall0

    def _telemetry(self, out, wall: float, elapsed: float) -> None:
        core = self.core
        rtf = core.sim_t / max(1e-9, elapsed)
        live: dict = {}
        for p in self.plugins:
            live.update(p.live())
        deg = core.degree_samples[-1] if core.degree_samples else 0.0
        self._pub_tel.put(encode(Telemetry(
            seq=core.seq, t=wall, sim_t=core.sim_t, order=min(1.0, core.order), degree=deg,
            deliveries=int(live.get("delivered", 0)), alive=len(core.alive), rtf=rtf,
            ext={k: v for k, v in live.items() if k != "line"})))
        if self.cfg.progress:
            self._progress(f"t={core.sim_t:6.1f}s order={core.order:.3f} degree={deg:4.1f} "
                           f"alive={len(core.alive)}/{self.n} rtf={rtf:.2f} "
                           f"{live.get('line', '')}rejected={self.rejections.total}")

    # ---------------------------------------------------------------- the summary
    def _summary(self, wall_s: float) -> dict:
        with self._lock:
            liveliness = list(self.liveliness_events)
            alive = set(self.alive)
        self._drain_status()
        self.bus.pump()
        return build_summary(self.core, self.cfg, self.sc, self.keys.run, self.plugins,
                             self.rejections, wall_s=wall_s, startup_s=self.startup_s,
                             ended_by=self.stop_reason, agent_pids=list(self.agents.pids_ever),
                             alive=alive, statuses=dict(self.status), liveliness=liveliness,
                             tick_ms=self.tick_ms)

    def _publish_summary(self, summary: dict) -> None:
        """The final summary on ``world/summary`` (as JSON types), for the recording. It must
        match its declared sections (mesh/summary.py): one that does not is a world bug,
        logged as an error and not published (every receiver would reject it); the
        ``--summary`` file is written all the same."""
        try:
            data = json.loads(json.dumps(summary, default=str))
            check_summary(data)
            self.session.put(self.keys.summary, encode(Summary(t=time.time(), data=data)))
        except CodecError as e:
            log.error("summary not published: it does not match its declared sections "
                      "(mesh/summary.py): %s", e)
        except (TypeError, ValueError, zenoh.ZError) as e:
            log.warning("summary not published: %s", e)
