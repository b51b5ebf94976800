"""The world process: physics, sensors, the radio channel, supervision and truth metrics.

Fixed pipeline per physics step: commands -> physics; per control tick: truth snapshot ->
sensors -> radio snapshot -> metrics -> telemetry. It is also the swarm's embedded Zenoh
router. Agents never see what the world publishes as truth.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import logging
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from mesh import PROTOCOL_VERSION
from mesh.codec import CodecError, Rejections, decode, encode
from mesh.keys import Keys
from mesh.messages import Cmd, Mission, Obs, Status, Summary, Telemetry, Truth
from mesh.rng import stream
from mesh.transport import Transport, undeclare_quietly
from world.broker import BrokerLink
from world.config import PhysicsConfig, RadioConfig, RunConfig, Scenario
from world.metrics import order_parameter, percentiles, steady_mean
from world.physics import Arena
from world.shortest import shortest_path
from world.spatial import Snapshot
from world.supervisor import Supervisor

log = logging.getLogger("world")
GOAL_TOLERANCE = 0.3          # m
LAG_WARN_PERIODS = 3          # radio lag (p99) beyond this many control periods: warn
SERIES_EVERY = 0.5            # s between order-parameter series samples


class World:
    def __init__(self, run: RunConfig, scenario: Scenario, phys: PhysicsConfig,
                 radio: RadioConfig, transport: Transport):
        self.cfg = run
        self.sc = scenario
        self.phys = phys
        self.radio_cfg = radio
        self.transport = transport
        self.keys = Keys(run.run)
        self.n = run.agents
        self.rejections = Rejections("world.rejected")
        self.stop_event = threading.Event()
        self.alive: set[int] = set()
        self.alive_since: dict[int, float] = {}
        self.liveliness_events: list[dict] = []
        self.cmds: dict[int, tuple[float, float, float]] = {}   # id -> (vx, vy, recv time)
        self.radio_enabled = False        # the run has started: radio traffic counts
        self.lag_warned = False
        self._recent_lat: list[float] = []  # agent-measured radio latency since last second
        self.status: dict[int, Status] = {}
        self.agent_latency_ms: list[float] = []
        self.sim_t = 0.0
        self.started_wall: float | None = None
        self.hooks_tick: list = []        # callables(world, snapshot) per control tick
        self.hooks_step: list = []        # callables(world, dt) after every physics step
        self.hooks_end: list = []         # callables(world, summary) before the summary is final
        self.on_start: list = []          # callables(world) once the arena exists
        self.on_end: list = []            # callables(world, summary) once it is final and
                                          # published, session still open (the recorder)
        self.goals: list | None = None    # per-agent goals from the layout, if any
        self.tasks: list = []             # tasks placed by the coordination hooks (x, y, s)
        self.summary_extra: dict = {}
        self.agent_argv_extra: list = []  # callables(i) -> extra flags for agent i (issue 4)
        self.creds = None                 # mesh.security.CredentialSet when the bus is secure
        from world.judge import attach as attach_judge   # fcl collision judge (issue 7)
        self.on_start.append(attach_judge)
        from world.central import install as install_central   # centralized baseline (7)
        self.on_start.append(install_central)
        self.hooks_obs: list = []         # callables(world, id, snapshot index, snap) -> dict
                                          # merged into that agent's Obs.ext (extra sensors)
        self._lock = threading.Lock()

    # ---------------------------------------------------------------- callbacks (zenoh threads)
    def _take(self, sample: zenoh.Sample, cls):
        """Decode one sample of an agent's key; None (counted) if bad or spoofed."""
        key = str(sample.key_expr)
        try:
            m = decode(sample.payload.to_bytes(), expect=cls, max_id=self.n)
        except CodecError as e:
            self.rejections.reject(e, key)
            return None
        if m.id != self.keys.agent_id_from(key):
            self.rejections.add("spoofed", f"{cls.KIND} says id {m.id}", key)
            return None
        return m

    def _inbox(self, q: collections.deque):
        """A subscriber callback that only queues the sample (the main loop decodes it):
        nothing slow runs on Zenoh's threads, and a full queue loses its oldest, counted."""
        def on_sample(sample: zenoh.Sample) -> None:
            if len(q) == q.maxlen:
                self.rejections.add("overflow", "world inbox full", str(sample.key_expr))
            q.append(sample)
        return on_sample

    def _drain_cmds(self) -> None:
        now = time.time()
        q = self._cmd_in
        while q:
            c = self._take(q.popleft(), Cmd)
            if c is not None:
                self.cmds[c.id] = (c.vx, c.vy, now)

    def _drain_status(self) -> None:
        q = self._status_in
        while q:
            s = self._take(q.popleft(), Status)
            if s is None:
                continue
            with self._lock:
                self.status[s.id] = s
                if self.started_wall is not None:
                    self.agent_latency_ms.extend(s.lat_ms[:1000])
                    self._recent_lat.extend(s.lat_ms[:1000])

    def _on_alive(self, sample: zenoh.Sample) -> None:
        i = self.keys.agent_id_from(str(sample.key_expr))
        if i is None or not 0 <= i < self.n:
            self.rejections.add("unknown_id", "liveliness token", str(sample.key_expr))
            return
        now = time.time()
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(i)
                self.alive_since[i] = now
                self.liveliness_events.append({"agent": i, "event": "up", "t": now})
            else:
                self.alive.discard(i)
                self.liveliness_events.append({"agent": i, "event": "down", "t": now})
        log.info("agent %d %s", i, "up" if sample.kind == zenoh.SampleKind.PUT else "down")

    # ---------------------------------------------------------------- helpers
    def run_time(self) -> float:
        return self.sim_t

    def child_link(self, user: str | None = None) -> list[str]:
        """How a process the world starts on its own host reaches the world's router: the
        endpoint it listens on (over loopback), the TLS root certificate when it listens on
        TLS, the deeper link queue it gave itself, and ``user``'s credentials on a secure bus."""
        ep = self.transport.listen[0].replace("0.0.0.0", "127.0.0.1")
        argv = ["--connect", ep]
        for k, v in self.transport.extra.items():
            if k.startswith(("transport/link/tx/queue", "transport/link/tls/root_ca")):
                argv += ["--cfg", f"{k}:{v}"]
        if user is not None and self.creds is not None:
            argv += ["--credentials", str(self.creds.file_for(user))]
        return argv

    def agent_argv(self, i: int) -> list[str]:
        argv = ["--id", str(i), *self.child_link(), "--run", self.keys.run,
                "--seed", str(self.cfg.seed), "--rate", str(self.cfg.rate)]
        argv += list(self.cfg.agent_args)
        for extra in self.agent_argv_extra:
            argv += extra(i)
        return argv

    def mission_for(self, i: int) -> Mission:
        sc = self.sc
        goal = self.goals[i] if self.goals else sc.goal
        return Mission(id=i, mode=sc.mode, arena=list(sc.arena),
                       obstacles=[[list(p) for p in o] for o in sc.obstacles] if sc.grant_map else [],
                       goal=list(goal) if goal else None, radius=self.phys.radius,
                       vmax=sc.speed, params={"eta": sc.eta, "speed": sc.speed, **sc.params})

    # ---------------------------------------------------------------- main
    def run(self) -> dict:
        cfg, sc, phys = self.cfg, self.sc, self.phys
        log.info("config: %s", json.dumps(self.resolved_config()))
        session = self.transport.open()
        self.session = session
        keys = self.keys
        rng_spawn = stream(cfg.seed, "world", "spawn")
        rng_sense = stream(cfg.seed, "world", "sensors")
        self.arena = arena = Arena(sc, phys)
        from world.layouts import LAYOUTS
        if sc.layout not in LAYOUTS:
            raise SystemExit(f"unknown layout {sc.layout!r}; known: {sorted(LAYOUTS)}")
        spawn, self.goals = LAYOUTS[sc.layout](sc, self.n, rng_spawn, arena)
        for i, p in enumerate(spawn):
            arena.add_agent(i, p)
        self.spawn = spawn
        self.last_pos = {i: p for i, p in enumerate(spawn)}
        pub_obs = {i: session.declare_publisher(keys.obs(i), express=True,
                                                congestion_control=zenoh.CongestionControl.DROP)
                   for i in range(self.n)}
        pub_mission = {i: session.declare_publisher(keys.mission(i)) for i in range(self.n)}
        pub_truth = session.declare_publisher(keys.truth)
        pub_tel = session.declare_publisher(keys.telemetry)
        self._cmd_in = collections.deque(maxlen=max(4096, 64 * self.n))
        self._status_in = collections.deque(maxlen=max(4096, 16 * self.n))
        subs = [session.declare_subscriber(keys.cmd("*"), self._inbox(self._cmd_in)),
                session.declare_subscriber(keys.status("*"), self._inbox(self._status_in)),
                session.liveliness().declare_subscriber(keys.alive("*"), self._on_alive,
                                                        history=True)]
        self.subs = subs
        log_dir = Path("runs") / "logs" / f"{keys.run}-{int(time.time())}"
        self.supervisor = sup = Supervisor(self.agent_argv, log_dir if cfg.spawn else None,
                                           cfg.python, nice=cfg.agent_nice)
        from world.coordination import install as install_coordination
        install_coordination(self)        # tasks / coverage / mapping hooks, by scenario
        for hook in self.on_start:
            hook(self)
        self.broker = BrokerLink(self)
        try:
            self.broker.start()            # the radio is up before any agent speaks
            if cfg.spawn:
                for i in range(self.n):
                    sup.spawn(i)
            self._wait_for_agents(pub_mission)
            summary = self._loop(arena, rng_sense, pub_obs, pub_mission, pub_truth, pub_tel)
            self._publish_summary(summary)
            for hook in self.on_end:
                hook(self, summary)
            return summary
        finally:
            sup.shutdown()
            self.broker.stop()
            undeclare_quietly(subs)
            session.close()

    def _wait_for_agents(self, pub_mission) -> None:
        t0 = time.monotonic()
        timeout = self.cfg.start_timeout
        last_note = 0.0
        while not self.stop_event.is_set():
            with self._lock:
                up = len(self.alive)
            if up >= self.n:
                break
            if time.monotonic() - t0 > timeout:
                log.warning("only %d/%d agents alive after %.0f s; starting anyway", up, self.n,
                            timeout)
                break
            if time.monotonic() - last_note > 0.5:
                for i, pub in pub_mission.items():
                    pub.put(encode(self.mission_for(i)))
                last_note = time.monotonic()
                if self.cfg.progress:
                    self._progress(f"waiting for agents: {up}/{self.n} alive")
            self.supervisor.poll()
            self.broker.poll()
            self._drain_status()
            time.sleep(0.02)
        self.startup_s = time.monotonic() - t0
        log.info("%d/%d agents alive after %.2f s", len(self.alive), self.n, self.startup_s)

    def _progress(self, line: str) -> None:
        if sys.stderr.isatty():
            sys.stderr.write("\r\x1b[2K" + line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def _loop(self, arena, rng_sense, pub_obs, pub_mission, pub_truth, pub_tel) -> dict:
        cfg, sc, phys = self.cfg, self.sc, self.phys
        dt = 1.0 / phys.hz
        steps_per_tick = max(1, int(round(phys.hz / cfg.rate)))
        duration = cfg.duration if cfg.duration is not None else sc.duration
        order_series: list[tuple[float, float]] = []
        degree_samples: list[float] = []
        components_samples: list[int] = []
        tick_ms: list[float] = []
        seq = 0
        goal = {"reached": False, "time_s": None, "path_length": 0.0}
        prev_pos0 = None
        last_series = -1e9
        last_tel = 0.0
        last_mission = 0.0
        wall0 = time.monotonic()
        self.started_wall = time.time()
        self.radio_enabled = True
        self.epoch = self.started_wall
        k = 0
        snap = None
        while not self.stop_event.is_set():
            tick_start = time.perf_counter()
            # commands -> physics (hold still when an agent's command is stale)
            self._drain_cmds()
            now_w = time.time()
            for i, (vx, vy, tr) in list(self.cmds.items()):
                if i in arena.bodies:
                    if now_w - tr > 0.5:
                        arena.command(i, 0.0, 0.0)
                    else:
                        arena.command(i, vx, vy)
            arena.step(dt)
            k += 1
            self.sim_t = k * dt
            for hook in self.hooks_step:
                hook(self, dt)
            if k % steps_per_tick == 0:
                seq += 1
                self._sync_bodies()
                ids, pos, vel = arena.state()
                snap = Snapshot(self.sim_t, ids, pos, vel)
                self.snapshot = snap
                wall = time.time()
                # truth first: the radio broker routes against it
                hits = (arena.collisions["agent_agent"], arena.collisions["agent_obstacle"])
                prev_hits, self._hits_published = getattr(self, "_hits_published", (0, 0)), hits
                pub_truth.put(encode(Truth(seq=seq, t=wall, sim_t=self.sim_t, ids=ids,
                                           x=pos[:, 0].tolist(), y=pos[:, 1].tolist(),
                                           vx=vel[:, 0].tolist(), vy=vel[:, 1].tolist(),
                                           hits_aa=hits[0] - prev_hits[0],
                                           hits_ao=hits[1] - prev_hits[1])))
                _, scans = arena.scan_all()      # every agent's rays, in the order of ids
                scans = scans.tolist()
                for idx, i in enumerate(ids):
                    if i not in self.alive:
                        continue
                    nx, ny = rng_sense.normal(0.0, phys.gps_sigma, 2)
                    nvx, nvy = rng_sense.normal(0.0, phys.vel_sigma, 2)
                    o = Obs(id=i, seq=seq, t=wall, sim_t=self.sim_t,
                            x=float(pos[idx, 0] + nx), y=float(pos[idx, 1] + ny),
                            vx=float(vel[idx, 0] + nvx), vy=float(vel[idx, 1] + nvy),
                            scan=scans[idx], scan_range=phys.scan_range, n=self.n,
                            ext=self._obs_ext(i, idx, snap))
                    pub_obs[i].put(encode(o))
                self._drain_status()
                phi = order_parameter(vel)
                deg = snap.mean_degree(self.radio_cfg.range)
                degree_samples.append(deg)
                if self.sim_t - last_series >= SERIES_EVERY - 1e-9:
                    order_series.append((round(self.sim_t, 3), round(phi, 4)))
                    components_samples.append(snap.components(self.radio_cfg.range))
                    last_series = self.sim_t
                for hook in self.hooks_tick:
                    hook(self, snap)
                if sc.mode == "goto" and 0 in arena.bodies:
                    p0 = tuple(arena.bodies[0].position)
                    if prev_pos0 is not None:
                        goal["path_length"] += math.dist(p0, prev_pos0)
                    prev_pos0 = p0
                    if not goal["reached"] and sc.goal and math.dist(p0, sc.goal) < GOAL_TOLERANCE:
                        goal["reached"] = True
                        goal["time_s"] = round(self.sim_t, 3)
                        log.info("goal reached at %.2f s", self.sim_t)
                        self.stop_event.set()
                if wall - last_mission > 2.0:
                    for i, pub in pub_mission.items():
                        pub.put(encode(self.mission_for(i)))
                    last_mission = wall
                if wall - last_tel >= 1.0:
                    rtf = self.sim_t / max(1e-9, time.monotonic() - wall0)
                    c = self.broker.counters()
                    lag = self._radio_lag(cfg.rate)
                    pub_tel.put(encode(Telemetry(seq=seq, t=wall, sim_t=self.sim_t, order=min(1.0, phi),
                                                 degree=deg, deliveries=c.get("delivered", 0),
                                                 alive=len(self.alive), rtf=rtf,
                                                 ext={"radio_lag_ms": lag})))
                    if cfg.progress:
                        self._progress(
                            f"t={self.sim_t:6.1f}s order={phi:.3f} degree={deg:4.1f} "
                            f"alive={len(self.alive)}/{self.n} rtf={rtf:.2f} "
                            f"radio lag p50/p99={_ms(lag['p50'])}/{_ms(lag['p99'])} ms "
                            f"late={lag['late']} delivered={c.get('delivered', 0)} "
                            f"rejected={self.rejections.total}")
                    last_tel = wall
            if k % 10 == 0:       # exit codes need no 100 Hz polling
                self.supervisor.poll()
                self.broker.poll()
            tick_ms.append((time.perf_counter() - tick_start) * 1000.0)
            if duration is not None and self.sim_t >= duration - 1e-9:
                break
            # sleep to the deadline of the next physics step (catch up without sleeping)
            delay = wall0 + k * dt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        wall_s = time.monotonic() - wall0
        if cfg.progress and sys.stderr.isatty():
            sys.stderr.write("\n")
        return self._summary(order_series, degree_samples, components_samples, tick_ms, wall_s,
                             goal)

    def agents_rx(self) -> dict[str, int]:
        """The agents' radio inbox accounts (Status.rx totals), summed over agents."""
        out: dict[str, int] = {}
        with self._lock:
            for st in self.status.values():
                for k, v in st.rx.items():
                    if isinstance(v, int) and not isinstance(v, bool):
                        out[k] = out.get(k, 0) + v
        return out

    def _radio_lag(self, rate: float) -> dict:
        """Radio lag over the last second (send -> taken by the receiver, from the agents'
        reports; send -> published by the broker where no agent reported), late drops so
        far; warns once, loudly, when p99 is over a few control periods."""
        with self._lock:
            recent, self._recent_lat = self._recent_lat, []
        st = self.broker.stats
        if recent:
            a = np.asarray(recent, dtype=float)
            p50, p99 = (float(x) for x in np.percentile(a, (50, 99)))
        elif st is not None and st.recent_ms.get("n"):
            p50, p99 = st.recent_ms["p50"], st.recent_ms["p99"]
        else:
            p50 = p99 = None
        c = self.broker.counters()
        late = c.get("late_in", 0) + c.get("late_out", 0) + self.agents_rx().get("late", 0)
        bound_ms = LAG_WARN_PERIODS * 1000.0 / rate
        if p99 is not None and p99 > bound_ms and not self.lag_warned:
            self.lag_warned = True
            sys.stderr.write(
                "\n" + "!" * 78 + f"\n!!  RADIO LAG: p99 {p99:.0f} ms over the last second, more "
                f"than {LAG_WARN_PERIODS} control periods\n!!  ({bound_ms:.0f} ms). Stale "
                "packets are dropped as late; the machine is overloaded for this swarm.\n"
                + "!" * 78 + "\n")
            sys.stderr.flush()
            log.warning("radio lag p99 %.1f ms > %.1f ms", p99, bound_ms)
        return {"p50": p50, "p99": p99, "late": late}

    def _sync_bodies(self) -> None:
        """Bodies follow liveliness: a dead agent's drone leaves the arena; a rejoining one
        comes back where it was."""
        arena = self.arena
        with self._lock:
            alive = set(self.alive)
        for i in list(arena.bodies):
            if i not in alive and i not in self.supervisor.stopped:
                self.last_pos[i] = tuple(arena.bodies[i].position)
                arena.remove_agent(i)
                self.cmds.pop(i, None)
        for i in alive:
            if i not in arena.bodies:
                x, y = self.last_pos.get(i, (self.sc.arena[0] / 2, self.sc.arena[1] / 2))
                if not arena.free_at(x, y, self.phys.radius * 1.5):
                    x, y = arena.spawn_positions(1, stream(self.cfg.seed, "respawn", i,
                                                           len(self.liveliness_events)))[0]
                arena.add_agent(i, (x, y))

    def resolved_config(self) -> dict:
        return {"run": dataclasses.asdict(self.cfg), "scenario": dataclasses.asdict(self.sc),
                "physics": dataclasses.asdict(self.phys), "radio": dataclasses.asdict(self.radio_cfg),
                "protocol": PROTOCOL_VERSION}

    def _summary(self, order_series, degree_samples, components_samples, tick_ms, wall_s,
                 goal) -> dict:
        self.radio_enabled = False
        final = self.broker.freeze()      # counters final; routed_upto marks where they end
        c = self.broker.counters()
        broker_rejected = c.pop("rejected")
        sent, delivered = c.get("sent", 0), c.get("delivered", 0)
        n_mean = max(1, self.n)
        rounds = sent / n_mean if sent else 0
        rx = self.agents_rx()
        deg = float(np.mean(degree_samples)) if degree_samples else 0.0
        with self._lock:
            agent_lat = list(self.agent_latency_ms)
            statuses = dict(self.status)
        agent_rejected: dict[str, int] = {}
        for s in statuses.values():
            for reason, count in s.rejected.items():
                if isinstance(count, int):
                    agent_rejected[reason] = agent_rejected.get(reason, 0) + count
        rejected_world = self.rejections.snapshot()
        bstats = final or self.broker.stats
        late = {"at_broker_in": c.get("late_in", 0), "at_broker_out": c.get("late_out", 0),
                "at_agents": rx.get("late", 0)}
        late["total"] = sum(late.values())
        summary = {
            "agents": self.n,
            "scenario": self.sc.name,
            "seed": self.cfg.seed,
            "run": self.keys.run,
            "duration_s": round(self.sim_t, 3),
            "wall_s": round(wall_s, 3),
            "real_time_factor": round(self.sim_t / wall_s, 4) if wall_s > 0 else None,
            "startup_s": round(getattr(self, "startup_s", 0.0), 3),
            "agent_pids": list(self.supervisor.pids_ever),
            "order_parameter": {
                "final": order_series[-1][1] if order_series else None,
                "steady_mean": steady_mean(order_series),
                "series": order_series,
            },
            "radio": {
                "model": self.radio_cfg.model,
                **{k: c.get(k, 0) for k in ("sent", "delivered", "dropped_range",
                                            "dropped_loss", "dropped_fault")},
                "late": late,
                "late_bound_ms": {"delay_plus_period": round(
                    self.radio_cfg.delay_ms + self.radio_cfg.jitter_ms + 1000.0 / self.cfg.rate, 3)},
                "routed_upto": dict(final.routed_upto) if final is not None else {},
                "range": self.radio_cfg.range,
                "mean_degree": round(deg, 3),
                "deliveries_per_round": round(delivered / rounds, 2) if rounds else 0.0,
                "n_times_degree": round(self.n * deg, 2),
                "all_to_all_per_round": self.n * (self.n - 1),
                "connected_fraction": round(float(np.mean([x == 1 for x in components_samples])), 4)
                if components_samples else None,
                "latency_ms": percentiles(agent_lat, (50, 99, 100)),
                "broker_latency_ms": dict(bstats.latency_ms) if bstats is not None else {},
                "lag_warned": self.lag_warned,
                "agents_rx": rx,
                "broker": {"batches": c.get("batches", 0), "bytes_out": c.get("bytes_out", 0),
                           "unrouted": c.get("unrouted", 0), "restarts": self.broker.restarts,
                           "final_account": final is not None},
            },
            "collisions": dict(self.arena.collisions),
            "rejected_messages": (sum(rejected_world.values()) + sum(agent_rejected.values())
                                  + sum(broker_rejected.values())),
            "rejected": {"world": rejected_world, "agents": agent_rejected,
                         "broker": broker_rejected},
            "agents_alive_end": len(self.alive),
            # the last Status taken from each agent: every figure from agent reports used
            # these (a recording re-scores the same ones)
            "status_seq": {str(i): st.seq for i, st in sorted(statuses.items())},
            "liveliness_events": list(self.liveliness_events),   # as of the run's end
            "world_tick_ms": percentiles(tick_ms),
            "params": {"eta": self.sc.eta, "speed": self.sc.speed,
                       "density_per_m2": round(self.n / (self.sc.arena[0] * self.sc.arena[1]), 5),
                       "rate_hz": self.cfg.rate},
        }
        if self.sc.mode == "goto":
            length, _ = shortest_path(self.arena_start(0), tuple(self.sc.goal), self.sc.obstacles,
                                      self.phys.radius, self.sc.arena)
            summary["goal"] = {"reached": goal["reached"], "time_s": goal["time_s"],
                               "path_length": round(goal["path_length"], 3),
                               "shortest_length": round(length, 3),
                               "ratio": round(goal["path_length"] / length, 4) if goal["reached"] else None}
        summary.update(self.summary_extra)
        for hook in self.hooks_end:
            hook(self, summary)
        return summary

    def _obs_ext(self, i: int, idx: int, snap: Snapshot) -> dict:
        ext: dict = {}
        for hook in self.hooks_obs:
            ext.update(hook(self, i, idx, snap))
        return ext

    def _publish_summary(self, summary: dict) -> None:
        """The final summary on ``world/summary`` (as JSON types), for the recording."""
        try:
            data = json.loads(json.dumps(summary, default=str))
            self.session.put(self.keys.summary, encode(Summary(t=time.time(), data=data)))
        except (TypeError, ValueError, zenoh.ZError) as e:
            log.warning("summary not published: %s", e)

    def arena_start(self, i: int) -> tuple[float, float]:
        return self.spawn[i]


def _ms(v) -> str:
    return "-" if v is None else f"{v:.1f}"


def print_table(s: dict, out=sys.stdout) -> None:
    op = s["order_parameter"]
    r = s["radio"]
    rows = [
        ("agents / scenario / seed", f"{s['agents']} / {s['scenario']} / {s['seed']}"),
        ("duration (sim s) / RTF", f"{s['duration_s']} / {s['real_time_factor']}"),
        ("order parameter final / steady", f"{op['final']} / {op['steady_mean']}"),
        ("mean radio degree / connected", f"{r['mean_degree']} / {r['connected_fraction']}"),
        ("deliveries per round", f"{r['deliveries_per_round']} (n*d={r['n_times_degree']}, "
                                 f"n(n-1)={r['all_to_all_per_round']})"),
        ("radio sent / delivered", f"{r['sent']} / {r['delivered']} (range drop "
                                   f"{r['dropped_range']}, loss {r['dropped_loss']})"),
        ("radio latency ms p50 / p99", f"{r['latency_ms']['p50']} / {r['latency_ms']['p99']}"),
        ("radio late drops / batches", f"{r['late']['total']} "
                                       f"({100.0 * r['late']['total'] / max(1, r['delivered']):.2f} %) / "
                                       f"{r['broker']['batches']}"),
        ("collisions agent-agent / obstacle", f"{s['collisions']['agent_agent']} / "
                                              f"{s['collisions']['agent_obstacle']}"),
        ("rejected messages", str(s["rejected_messages"])),
        ("agents alive at end", str(s["agents_alive_end"])),
    ]
    if "goal" in s:
        g = s["goal"]
        rows.append(("goal reached / time s", f"{g['reached']} / {g['time_s']}"))
        rows.append(("path / shortest (m)", f"{g['path_length']} / {g['shortest_length']} "
                                            f"(ratio {g['ratio']})"))
    c = s.get("consensus")
    if c:
        rows.append((f"order after consensus phase ({c['flock_s']} s)", str(c["order_parameter"])))
    cv = s.get("coverage")
    if cv:
        rows.append(("coverage / time to 95 % s (x T0)",
                     f"{cv['fraction']} / {cv['time_to_95_s']} ({cv.get('time_to_95_over_floor')})"))
    al = s.get("allocation")
    if al:
        rows.append(("tasks claimed / double / cost gap",
                     f"{al['claimed']}/{al['tasks']} / {al['double_assigned']} / "
                     f"{al.get('cost_gap')}"))
    mp = s.get("mapping")
    if mp:
        rows.append(("map error / observed / B per agent s",
                     f"{mp['error']} / {mp['observed_fraction']} / {mp['bytes_per_agent_s']}"))
    av = s.get("avoidance")
    if av and av.get("completed") is not None and s.get("goal") is None and av.get("arrived"):
        rows.append(("avoidance completed / time s / min gap",
                     f"{av['completed']} / {av['completion_time_s']} / {av['min_separation']}"))
    ft = s.get("faults")
    if ft and ft.get("events"):
        det = ft.get("detected") or []
        rows.append(("faults / detected", f"{len(ft['events'])} / {len(det)}"))
        hop = s.get("honest_order_parameter")
        if hop:
            rows.append(("honest order final / steady", f"{hop['final']} / {hop['steady_mean']}"))
    w = max(len(a) for a, _ in rows)
    print("-" * (w + 40), file=out)
    for a, b in rows:
        print(f"{a:<{w}}  {b}", file=out)
    print("-" * (w + 40), file=out)
