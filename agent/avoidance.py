"""Behaviours ``orca`` (go to the mission goal, avoiding what the agent hears and senses) and
``direct`` (the no-avoidance baseline), over the pure ORCA kernels of agent/orca.py.

The world's drones are not RVO2's ideal discs: they track the commanded velocity with a lag
(the motor's time constant, bounded acceleration), their sensors are noisy, the radio adds
delay and loses packets, and on a starved CPU the agent's own ticks come late. So the
behaviour decides from its own filtered state (agent/estimator.py), inflates the radius by
what those uncertainties cost (more at speed), lengthens the overlap-resolution step to the
motor's time constant, adds a tiny seeded bias to the preferred velocity so symmetric set-ups
(antipodal swaps) do not deadlock, and keeps a contact guard under it all.
"""

from __future__ import annotations

import math
import time

from agent.behaviour import Behaviour, Decision, View
from agent.estimator import PoseFilter
from agent.orca import (SurfaceMemory, contact_guard, nearest, orca_velocity,
                        preferred_velocity, scan_obstacles)
from mesh.geometry import extrapolate
from mesh.params import OrcaParams
from mesh.roster import Roster


def class_bodies(roster: Roster) -> dict[int, tuple[float, float]]:
    """Agent id -> (body radius, top speed) from a Mission's team roster (``Mission.roster``,
    mesh/roster.py); empty without a team of classes, and then every neighbour is taken to
    have our own body."""
    return {a: (c.radius, c.max_speed) for _, c in roster.classes for a in c.agents}


class OrcaMode(Behaviour):
    """``report()`` (Status ext ``orca``) gives the decision count, how many fell back to
    the infeasible program, the neighbours considered and the decision time measured here in
    the agent process (p50/p99/max ms): the world puts it into the summary. Parameters:
    ``mesh.params.OrcaParams``.

    The margin is what the drones' *uncertainty* adds to their radius, and it grows with
    speed: the estimate leaves ~2 cm of position noise; the motor's lag and the radio's delay
    leave an error that scales with how fast we move (``orca_margin_speed`` s per m/s of our
    speed) and how fast a neighbour closes (``orca_margin_rel`` s per m/s of the relative
    speed, added to the pair); a flat margin big enough for fast closing pairs fills a dense
    arena with margin instead of drones. The defaults were chosen in an in-process replica
    of the world (bench/orca_replica.py) over many seeds of the dense and antipodal
    scenarios. A neighbour heard late is a bigger disc: its radius grows by its report's
    staleness (age beyond its channel delay and one own period) times its top speed, capped;
    our own late ticks widen our disc the same way. Late or lost packets and a starved CPU
    then cost speed, never a collision with where a drone really is.
    """

    ACCEL = 3.0         # m/s^2 for the stopping profile (the world's accel_max)
    TAU = 0.25          # s: the motor's velocity time constant (the drone's spec)
    STEP = 0.25         # s: overlap resolution at the motor's time constant, not 1/rate
    MAX_AGE = 0.5       # s: older heartbeats are not extrapolated further than this
    MEMORY_REACH = 2.0  # m: remembered hits farther than this are not considered
    STALE_CAP = 1.0     # m: the most a stale report (or our own lateness) adds to a radius
    LATE_WINDOW = 20    # ticks over which our worst lateness is remembered

    def __init__(self, agent_id: int, rng=None):
        super().__init__(agent_id, rng)
        # rng None: used as a guard under another behaviour, which brings its own preference
        self.bias_scale = float(rng.uniform(0.5, 1.5)) if rng is not None else 1.0
        self.filter = PoseFilter(tau=self.TAU, accel=self.ACCEL)
        self.command = (0.0, 0.0)
        self.memory: SurfaceMemory | None = None    # when asked for (orca_memory_s > 0)
        self.bodies: dict[int, tuple[float, float]] = {}   # id -> (radius, top speed)
        self._bodies_src = None
        self.infeasible = 0
        self.guarded = 0
        self.decisions = 0
        self.max_neighbours = 0
        self.ms: list[float] = []       # decision wall times since the last report (ms)
        self.cpu_ms: list[float] = []   # the same decisions' thread CPU time (no preemption)
        self.ms_k: list[float] = []     # wall times of decisions with >= K neighbours
        self._k = 0
        self._last_now: float | None = None
        self._late: list[float] = []    # recent tick lateness beyond one period (s)

    def report(self) -> dict:
        def pct(xs, f):
            return round(xs[min(len(xs) - 1, int(f * len(xs)))], 4)
        ms, cpu, mk = sorted(self.ms), sorted(self.cpu_ms), sorted(self.ms_k)
        self.ms, self.cpu_ms, self.ms_k = [], [], []
        out = {"decisions": self.decisions, "infeasible": self.infeasible,
               "guarded": self.guarded,
               "max_neighbours": self.max_neighbours, "n_ms": len(ms)}
        if ms:
            out.update(ms_p50=pct(ms, 0.5), ms_p99=pct(ms, 0.99), ms_max=round(ms[-1], 4),
                       cpu_p50=pct(cpu, 0.5), cpu_p99=pct(cpu, 0.99))
        if mk:
            out.update(n_k=len(mk), k_ms_p50=pct(mk, 0.5), k_ms_p99=pct(mk, 0.99))
        return {"orca": out}

    def step(self, v: View) -> Decision:
        t0, c0 = time.perf_counter(), time.thread_time()
        p = self.params(v.mission, OrcaParams)
        m = v.mission
        x, y, vx, vy = self.estimate(v, p)
        pref = preferred_velocity(x, y, m.goal, m.vmax, self.ACCEL, p.orca_bias * self.bias_scale)
        ovx, ovy = self.avoid(v, p, x, y, vx, vy, pref)
        if math.hypot(ovx, ovy) > 1e-3:
            self.heading = math.atan2(ovy, ovx)
        self._time(t0, c0, p)
        return Decision(ovx, ovy, self.heading, est=(x, y, vx, vy))

    def _time(self, t0: float, c0: float, p: OrcaParams) -> None:
        if len(self.ms) < 4096:
            ms = (time.perf_counter() - t0) * 1000.0
            self.ms.append(ms)
            self.cpu_ms.append((time.thread_time() - c0) * 1000.0)
            if self._k >= p.orca_neighbours:
                self.ms_k.append(ms)

    def estimate(self, v: View, p: OrcaParams | None = None) -> tuple[float, float, float, float]:
        """Own (x, y, vx, vy): filtered from the fix and the last command (or the raw fix)."""
        if (p or self.params(v.mission, OrcaParams)).orca_filter:
            return self.filter.update(v.now, (v.x, v.y, v.vx, v.vy), self.command)
        return v.x, v.y, v.vx, v.vy

    def lateness(self, now: float, period: float) -> float:
        """The worst delay of our recent ticks beyond one control period (s)."""
        if self._last_now is not None:
            self._late.append(max(0.0, now - self._last_now - period))
            del self._late[:-self.LATE_WINDOW]
        self._last_now = now
        return max(self._late) if self._late else 0.0

    def avoid(self, v: View, p: OrcaParams, x, y, vx, vy, pref) -> tuple[float, float]:
        """The velocity to fly: ORCA round the heard neighbours and the sensed surfaces,
        closest to ``pref``, then the contact guard. Remembers it as the command the
        filter predicts from."""
        m = v.mission
        if p.orca_memory_s > 0 and self.memory is None:
            self.memory = SurfaceMemory(p.orca_memory_s)
        if m is not self._bodies_src:
            self._bodies_src, self.bodies = m, class_bodies(self.roster(m))
        bodies = self.bodies
        speed = math.hypot(vx, vy)
        margin = (p.orca_margin + p.orca_margin_speed * speed
                  + min(self.STALE_CAP, self.lateness(v.now, v.period) * speed))
        r = m.radius + margin
        rel = []
        for n in v.neighbours.values():
            nx, ny = extrapolate(n.x, n.y, n.vx, n.vy, v.now - n.sent_t, self.MAX_AGE)
            # a team of classes: the neighbour's own body and top speed (its roster entry)
            nr, top = bodies.get(n.id, (m.radius, m.vmax))
            stale = min(self.STALE_CAP, n.staleness(v.now, v.period) * top)
            rel.append((nx - x, ny - y, n.vx, n.vy, stale, nr))
        near = nearest(rel, p.orca_neighbours)
        self.max_neighbours = max(self.max_neighbours, len(near))
        self._k = len(near)
        nbrs = [(x + dx, y + dy, nvx, nvy,
                 r + (nr - m.radius) + 2.0 * p.orca_margin_rel * math.hypot(vx - nvx, vy - nvy)
                 + stale, 0.5)
                for dx, dy, nvx, nvy, stale, nr in near]
        ignore_r = m.radius + margin + 0.15
        obst = scan_obstacles(v.scan, v.scan_range, m.radius, [(q[0], q[1]) for q in rel],
                              ignore_r=ignore_r)                 # relative to us
        if self.memory is not None:
            seen = self.memory.update(v.now, [(x + ox, y + oy, 0.0) for ox, oy, _ in obst],
                                      [(x + q[0], y + q[1]) for q in rel], ignore_r, x, y,
                                      self.MEMORY_REACH)
            obst = [(ox - x, oy - y, 0.0) for ox, oy, _ in seen]
        obst = [(x + ox, y + oy, orad + p.orca_obstacle_pad)
                for ox, oy, orad in nearest(obst, 12)]
        ovx, ovy, ok = orca_velocity(x, y, vx, vy, pref[0], pref[1], r, m.vmax, nbrs, obst,
                                     horizon=p.orca_horizon, horizon_obst=p.orca_horizon_obst,
                                     step=self.STEP)
        if p.orca_guard > 0:
            g = contact_guard(x, y, ovx, ovy,
                              [(x + q[0], y + q[1], q[2], q[3], q[5]) for q in near],
                              m.radius, p.orca_guard, p.orca_guard_t)
            if g != (ovx, ovy):
                self.guarded += 1
                ovx, ovy = g
        self.decisions += 1
        if not ok:
            self.infeasible += 1
        self.command = (ovx, ovy)
        return ovx, ovy

    def guard_velocity(self, v: View, pref_x: float, pref_y: float):
        """For other behaviours (the mission): fly ``pref`` through ``avoid``, timed like
        ``step``. Returns (vx, vy, est)."""
        t0, c0 = time.perf_counter(), time.thread_time()
        p = self.params(v.mission, OrcaParams)
        x, y, vx, vy = self.estimate(v, p)
        ovx, ovy = self.avoid(v, p, x, y, vx, vy, (pref_x, pref_y))
        self._time(t0, c0, p)
        return ovx, ovy, (x, y, vx, vy)


class Direct(Behaviour):
    """The no-avoidance baseline: straight at the goal with the same speed profile as
    ``orca`` and nothing else, so the judge has collisions to catch."""

    def step(self, v: View) -> Decision:
        m = v.mission
        vx, vy = preferred_velocity(v.x, v.y, m.goal, m.vmax, OrcaMode.ACCEL)
        if math.hypot(vx, vy) > 1e-3:
            self.heading = math.atan2(vy, vx)
        return Decision(vx, vy, self.heading)
