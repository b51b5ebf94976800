"""The world's simulation on plain data: no Zenoh, no processes, no wall-clock pacing.

The shell (world/node.py) feeds it the agents' latest commands and who is alive, calls
``step`` at the physics rate and ``tick`` at the control rate, and publishes what ``tick``
returns. Its order, fixed: commands -> faults (bodies follow membership) -> physics (plugins'
``on_step``) -> truth snapshot -> (radio: the broker routes against the published truth) ->
sensing (noisy pose, scans, plugins' ``sense``) -> metrics (order parameter, radio degree,
plugins' ``on_tick``). A test can drive a whole run in-process with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from mesh.messages import Mission, Obs, Truth
from mesh.params import resolve_mode
from mesh.metrics import order_parameter
from mesh.rng import stream
from world.layouts import LAYOUTS
from world.classes import roster_for
from world.physics import Arena, Body
from world.plugin import EndView, StepView, TickView
from world.spatial import Snapshot

STALE_CMD_S = 0.5       # s: a drone whose agent has not commanded it for this long holds still
SERIES_EVERY = 0.5      # s between order-parameter series samples


def scenario_params(sc) -> dict:
    """The flat parameter map every group of a run is resolved from: the scenario's
    ``[params]`` over its heading noise and cruise speed (``eta``, ``speed``)."""
    return {"eta": sc.eta, "speed": sc.speed, **sc.params}


def sensor_phases(seed: int, n: int, steps: int, mode: str = "sync") -> np.ndarray:
    """Each agent's sensor phase: the physics step within the control period (0 ..
    ``steps`` - 1) at which its reading is taken and sent. ``sync``: all at the tick (0).
    ``spread``: a seeded, stable permutation of the agents dealt round the steps, so every
    phase holds n / steps of them. Why: real sensors are not synchronized, and a swarm whose
    agents all wake on the same instant pushes n agents' work and n broadcasts through the
    CPUs and the radio in one wave (RFC 5148 jitters periodic transmissions for the same
    reason); spread, each wave is a fifth of the swarm (at 20 Hz), at some CPU cost: the
    world senses every step and the broker's batches are smaller."""
    if mode == "sync" or steps <= 1 or n <= 0:
        return np.zeros(max(0, n), dtype=np.int64)
    if mode != "spread":
        raise ValueError(f"sensor phases {mode!r}: sync or spread")
    order = stream(seed, "world", "sensor-phase").permutation(n)
    out = np.empty(n, dtype=np.int64)
    out[order] = np.arange(n) % steps
    return out


@dataclass
class TickOutput:
    """What one control tick hands the shell to publish: truth first (the radio routes
    against it), then every live agent's reading."""
    truth: Truth
    obs: list[Obs]
    view: TickView


class WorldCore:
    def __init__(self, cfg, sc, phys, radio, plugins=()):
        self.cfg, self.sc, self.phys, self.radio = cfg, sc, phys, radio
        self.n = cfg.agents
        self.plugins = list(plugins)
        self.roster = roster_for(sc, phys, self.n)
        self._roster_wire = self.roster.describe()        # what every Mission carries
        self._mission_params: dict[float, dict] = {}      # cruise speed -> resolved groups
        if not radio.ranges:
            radio.ranges = self.roster.radio_ranges()     # the broker routes with these
        self.arena = Arena(sc, phys)
        if sc.layout not in LAYOUTS:
            raise SystemExit(f"unknown layout {sc.layout!r}; known: {sorted(LAYOUTS)}")
        spawn, goals = LAYOUTS[sc.layout](sc, self.n, stream(cfg.seed, "world", "spawn"),
                                          self.arena)
        self.spawn = tuple(tuple(p) for p in spawn)
        self.goals = tuple(tuple(g) if g is not None else None for g in goals) if goals else None
        for i, p in enumerate(self.spawn):
            self.arena.add_agent(i, p, None if not self.roster.declared else self.body_of(i))
        self.rng_sense = stream(cfg.seed, "world", "sensors")
        self.dt = 1.0 / phys.hz
        self.steps_per_tick = max(1, int(round(phys.hz / cfg.rate)))
        self.phase = sensor_phases(cfg.seed, self.n, self.steps_per_tick,
                                   getattr(cfg, "sensor_phases", "sync"))
        self._view: TickView | None = None
        self.k = 0
        self.seq = 0
        self.sim_t = 0.0
        self.cmds: dict[int, tuple[float, float, float]] = {}   # id -> (vx, vy, received at)
        self.alive: frozenset = frozenset()
        self.stopped: frozenset = frozenset()          # agents frozen in place (hung)
        self.respawns = 0                              # bodies put back after they left
        self.last_pos = {i: p for i, p in enumerate(self.spawn)}
        self.snapshot: Snapshot | None = None
        self.order = 0.0
        self.order_series: list[tuple[float, float]] = []
        self.degree_samples: list[float] = []
        self.components_samples: list[int] = []
        self._last_series = -1e9
        self._hits = (0, 0)

    # ------------------------------------------------------------------ inputs
    def command(self, i: int, vx: float, vy: float, received: float) -> None:
        self.cmds[i] = (vx, vy, received)

    def membership(self, alive, stopped=()) -> None:
        """Who is alive (liveliness) and who is frozen (a hung agent's drone stays put)."""
        self.alive = frozenset(alive)
        self.stopped = frozenset(stopped)

    # ------------------------------------------------------------------ pipeline
    def tick_due(self) -> bool:
        return self.k % self.steps_per_tick == 0

    def step(self, now: float) -> None:
        """One physics step: commands (a stale one holds the drone still), faults at the
        start of each control period, physics, then every plugin's ``on_step``."""
        arena = self.arena
        for i, (vx, vy, tr) in self.cmds.items():
            if i in arena.bodies:
                if now - tr > STALE_CMD_S:
                    arena.command(i, 0.0, 0.0)
                else:
                    arena.command(i, vx, vy)
        if self.k % self.steps_per_tick == 0:
            self._faults()
        arena.step(self.dt)
        self.k += 1
        self.sim_t = self.k * self.dt
        if self.plugins:
            ids, pos = arena.positions()
            view = StepView(self.sim_t, self.dt, np.asarray(ids, dtype=np.int64), pos)
            for p in self.plugins:
                p.on_step(view)

    def _faults(self) -> None:
        """Bodies follow membership: a dead agent's drone leaves the arena (a frozen one
        stays where it is); a rejoining one comes back where it was, or at a free spot."""
        arena = self.arena
        for i in list(arena.bodies):
            if i not in self.alive and i not in self.stopped:
                self.last_pos[i] = tuple(arena.bodies[i].position)
                arena.remove_agent(i)
                self.cmds.pop(i, None)
        for i in sorted(self.alive):
            if i not in arena.bodies and 0 <= i < self.n:
                x, y = self.last_pos.get(i, (self.sc.arena[0] / 2, self.sc.arena[1] / 2))
                if not arena.free_at(x, y, self.phys.radius * 1.5):
                    x, y = arena.spawn_positions(1, stream(self.cfg.seed, "respawn", i,
                                                           self.respawns))[0]
                self.respawns += 1
                arena.add_agent(i, (x, y))     # it keeps the body it was given at the start

    def tick(self, wall: float, statuses=None, liveliness=()) -> TickOutput:
        """The end of a control period: truth, sensing, metrics, plugins' ``on_tick``."""
        self.seq += 1
        arena = self.arena
        ids, pos, vel = arena.state()
        snap = self.snapshot = Snapshot(self.sim_t, ids, pos, vel)
        hits = (arena.collisions["agent_agent"], arena.collisions["agent_obstacle"])
        prev, self._hits = self._hits, hits
        truth = Truth(seq=self.seq, t=wall, sim_t=self.sim_t, ids=ids,
                      x=pos[:, 0].tolist(), y=pos[:, 1].tolist(),
                      vx=vel[:, 0].tolist(), vy=vel[:, 1].tolist(),
                      hits_aa=hits[0] - prev[0], hits_ao=hits[1] - prev[1])
        self.order = order_parameter(vel)
        view = TickView(self.sim_t, self.seq, wall, snap, self.alive,
                        MappingProxyType(dict(statuses or {})), tuple(liveliness), self.order)
        self._view = view
        obs = self._sense(0, ids, pos, vel, wall)
        self.degree_samples.append(snap.mean_degree(self.radio.range))
        if self.sim_t - self._last_series >= SERIES_EVERY - 1e-9:
            self.order_series.append((round(self.sim_t, 3), round(self.order, 4)))
            self.components_samples.append(snap.components(self.radio.range))
            self._last_series = self.sim_t
        for p in self.plugins:
            p.on_tick(view)
        return TickOutput(truth, obs, view)

    def sense_due(self, wall: float) -> list[Obs]:
        """Between ticks (after a physics step that is not a tick's): the readings of the
        agents whose sensor phase is this step, taken now; plugins sense with the last
        tick's view (its mission clock and snapshot)."""
        g = self.k % self.steps_per_tick
        if g == 0 or self._view is None or not (self.phase == g).any():
            return []
        ids, pos, vel = self.arena.state()
        return self._sense(g, ids, pos, vel, wall)

    def _sense(self, g: int, ids, pos, vel, wall: float) -> list[Obs]:
        """Noisy pose, velocity and scan of every live agent of phase ``g`` (in id order)."""
        phys, view = self.phys, self._view
        n = self.n
        rows = [k for k, i in enumerate(ids)
                if i in self.alive and (self.phase[i] == g if 0 <= i < n else g == 0)]
        if not rows:
            return []
        if len(rows) == len(ids):
            _, scans = self.arena.scan_all()      # every agent's rays, in the order of ids
        else:
            _, scans = self.arena.scan_all(who=rows)
        scans = scans.tolist()
        at = view.snap.index if g else None
        obs = []
        for m, k in enumerate(rows):
            i = ids[k]
            nx, ny = self.rng_sense.normal(0.0, phys.gps_sigma, 2)
            nvx, nvy = self.rng_sense.normal(0.0, phys.vel_sigma, 2)
            ext: dict = {}
            kt = k if at is None else at.get(i)
            if kt is not None:
                for p in self.plugins:
                    ext.update(p.sense(i, kt, view))
            obs.append(Obs(id=i, seq=self.seq, t=wall, sim_t=self.sim_t,
                           x=float(pos[k, 0] + nx), y=float(pos[k, 1] + ny),
                           vx=float(vel[k, 0] + nvx), vy=float(vel[k, 1] + nvy),
                           scan=scans[m], scan_range=phys.scan_range, n=n, ext=ext))
        return obs

    def body_of(self, i: int) -> Body:
        c = self.roster.of(i)
        return Body(radius=c.radius, mass=c.mass, speed_max=c.max_speed, accel_max=c.accel)

    # ------------------------------------------------------------------ the agents' task
    def mission_for(self, i: int) -> Mission:
        """Agent i's task: the resolved parameter groups of the mode (mesh/params.py). In a
        team of classes its own body and cruise speed (the groups' ``speed`` too) and the
        team's roster (the claim checks bound each neighbour by its class)."""
        sc = self.sc
        goal = self.goals[i] if self.goals else sc.goal
        radius, speed, flat, roster = self.phys.radius, sc.speed, scenario_params(sc), {}
        if self.roster.declared:
            c = self.roster.of(i)
            radius, speed = c.radius, c.speed
            flat["speed"] = speed
            roster = self._roster_wire
        if int(flat.get("home_sectors") or 0) > self.n:
            # a sector nobody owns would be swept only when every owner's is clean: at most
            # one sector per agent (agent/coverage.py: sector_of)
            flat["home_sectors"] = self.n
        return Mission(id=i, mode=sc.mode, arena=list(sc.arena),
                       obstacles=[[list(p) for p in o] for o in sc.obstacles] if sc.grant_map else [],
                       goal=list(goal) if goal else None, radius=radius,
                       vmax=speed, params=self._params_at(speed, flat), roster=roster,
                       # what a failure detector bounds a silence by
                       radio_range=self.radio.range, max_speed=self.phys.speed_max)

    def _params_at(self, speed: float, flat: dict) -> dict:
        got = self._mission_params.get(speed)
        if got is None:
            got = self._mission_params[speed] = resolve_mode(self.sc.mode, flat)
        return got

    def end_view(self, wall_s: float, statuses=None, liveliness=()) -> EndView:
        return EndView(self.sim_t, wall_s, self.alive, MappingProxyType(dict(statuses or {})),
                       tuple(liveliness), tuple(self.order_series), tuple(self.degree_samples),
                       tuple(self.components_samples),
                       MappingProxyType(dict(self.arena.collisions)), self.spawn,
                       self.snapshot)

    def mean_degree(self) -> float:
        return float(np.mean(self.degree_samples)) if self.degree_samples else 0.0

    def density(self) -> float:
        return self.n / (self.sc.arena[0] * self.sc.arena[1])
