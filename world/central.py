"""The CENTRALIZED BASELINE: a prioritized space-time planner that sees everything.

Why: stage 5 deletes the assumption that one process knows every drone's position and goal
and routes them all. To say what that deletion costs, the world (the only process that holds
ground truth anyway) can play that planner: ``python -m world --mode central``. It plans
every agent's timed trajectory at the start from true starts, goals and obstacles, and then
uplinks each agent its own reference point every tick (``Obs.ext["central"]`` = x, y, vx, vy
at the next tick), like a ground station. The agent mode ``central`` (agent/central.py) only
tracks that reference; it hears no one and avoids nothing itself. No ORCA, no radio use.

Planner: prioritized planning (Erdmann & Lozano-Perez 1987) with space-time A* per agent
(Silver 2005, "Cooperative pathfinding"): agents in priority order (longest straight
distance first, ties by id; seeded reshuffles when one finds no path), each searching a
time-expanded lattice (steps of ``dt``; 16 headings at cruise speed, 8 at half speed, wait,
snap to the goal) that avoids static obstacles with clearance and every higher-priority
trajectory with ``2 r + margin`` between centres over each whole step (closest approach of
the linear motions, not just at samples). An agent may only stop on its goal once no
higher-priority agent passes there later. Cost = arrival time; the search is weighted A*
(w = 1.2: on antipodal 12/24 it gives the same makespan as w = 1 at 1/4 of the work, measured
19.0 / 20.0 s planned against a 17 s straight-line bound), so each agent's path is
near time-optimal given those before it: the planner the decentralized swarm is compared to.

``prioritized_plan`` is pure (numpy only); ``install(world)`` wires it into a run.
"""

from __future__ import annotations

import heapq
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from mesh.geometry import convex_dist
from world.model.contact import WALL_RADIUS as WALL
from world.plugin import EndView, Plugin, TickView

log = logging.getLogger("world.central")


@dataclass
class Plan:
    """Timed reference trajectories: ``paths[i][k]`` is agent i's position at ``k * dt``;
    after its last sample the agent stays on its goal."""
    dt: float
    paths: list
    order: list = field(default_factory=list)
    expansions: int = 0
    restarts: int = 0
    planning_s: float = 0.0
    failed: list = field(default_factory=list)     # agents with no path (go straight)

    def reference(self, i: int, t: float) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) of agent i's plan at time t (linear between samples)."""
        P = self.paths[i]
        u = t / self.dt
        k = int(math.floor(u))
        if k < 0:
            return float(P[0, 0]), float(P[0, 1]), 0.0, 0.0
        if k >= len(P) - 1:
            return float(P[-1, 0]), float(P[-1, 1]), 0.0, 0.0
        f = u - k
        a, b = P[k], P[k + 1]
        v = (b - a) / self.dt
        return (float(a[0] + f * (b[0] - a[0])), float(a[1] + f * (b[1] - a[1])),
                float(v[0]), float(v[1]))

    @property
    def makespan(self) -> float:
        return max((len(p) - 1) * self.dt for p in self.paths) if self.paths else 0.0


class FreeGrid:
    """Where a disc centre may be: inside the walls and ``clear`` away from every convex
    obstacle, sampled on a grid of ``res`` metres (looked up at the nearest sample)."""

    def __init__(self, arena, obstacles, clear: float, res: float = 0.05):
        w, h = arena
        self.res = res
        xs = np.arange(0.0, w + res / 2, res)
        ys = np.arange(0.0, h + res / 2, res)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        lo = WALL + clear
        free = (X >= lo) & (X <= w - lo) & (Y >= lo) & (Y <= h - lo)
        for poly in obstacles:
            free &= convex_dist(X, Y, [tuple(map(float, p)) for p in poly]) >= clear
        self.free = free
        self.nx, self.ny = free.shape

    def ok(self, pts: np.ndarray) -> np.ndarray:
        ix = np.rint(pts[..., 0] / self.res).astype(int)
        iy = np.rint(pts[..., 1] / self.res).astype(int)
        inb = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        out = np.zeros(ix.shape, bool)
        out[inb] = self.free[ix[inb], iy[inb]]
        return out


def _moves(step: float) -> np.ndarray:
    full = [(step * math.cos(a), step * math.sin(a))
            for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    half = [(0.5 * step * math.cos(a), 0.5 * step * math.sin(a))
            for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
    return np.array([(0.0, 0.0), *full, *half])


def _min_dist_motion(p0, p1, q0, q1):
    """Closest approach of p moving p0->p1 (s x 2) to each q moving q0->q1 (m x 2): s x m."""
    r0 = q0[None, :, :] - p0[None, None, :] if p0.ndim == 1 else q0[None] - p0[:, None]
    r1 = q1[None, :, :] - p1[:, None, :]
    dv = r1 - r0
    vv = np.einsum("smk,smk->sm", dv, dv)
    t = np.where(vv > 1e-12, np.clip(-np.einsum("smk,smk->sm", r0, dv) / np.maximum(vv, 1e-12),
                                     0.0, 1.0), 0.0)
    c = r0 + t[..., None] * dv
    return np.sqrt(np.einsum("smk,smk->sm", c, c))


def plan_one(start, goal, others: np.ndarray | None, grid: FreeGrid, *, step: float,
             clear_aa: float, t_max: int, max_expansions: int = 60000, weight: float = 1.0):
    """Space-time A* for one agent around ``others`` (T x m x 2 trajectories, padded with
    their goals). Returns (path as K x 2 array or None, expansions)."""
    start = np.asarray(start, float)
    goal = np.asarray(goal, float)
    moves = _moves(step)
    q = step / 2.0
    if others is not None and others.shape[1] == 0:
        others = None
    # earliest step from which the goal stays clear of everyone before us
    goal_free_from = 0
    if others is not None:
        dg = np.hypot(*(others - goal[None, None, :]).transpose(2, 0, 1))   # T x m
        busy = np.nonzero((dg < clear_aa + step).any(axis=1))[0]
        goal_free_from = int(busy[-1]) + 1 if len(busy) else 0
    T = others.shape[0] - 1 if others is not None else 0

    def other_at(k):
        return others[min(k, T)]

    def h(p):
        return weight * math.hypot(goal[0] - p[0], goal[1] - p[1]) / step

    open_: list = [(h(start), 0.0, 0, (float(start[0]), float(start[1])), None)]
    parent: dict = {}
    seen = set()
    expansions = 0
    counter = 0
    while open_:
        f, negk, _, p, par = heapq.heappop(open_)
        k = int(round(-negk)) if negk else 0
        key = (int(round(p[0] / q)), int(round(p[1] / q)), k)
        if key in seen:
            continue
        seen.add(key)
        parent[(p, k)] = par
        if p == (float(goal[0]), float(goal[1])) and k >= goal_free_from:
            path = [p]
            node = par
            while node is not None:
                path.append(node[0])
                node = parent[node]
            return np.array(path[::-1]), expansions
        expansions += 1
        if expansions > max_expansions or k >= t_max:
            if expansions > max_expansions:
                break
            continue
        P = np.asarray(p)
        succ = P[None, :] + moves
        dg = math.hypot(goal[0] - p[0], goal[1] - p[1])
        if dg <= step + 1e-9:
            succ = np.vstack([succ, goal[None, :]])
        ok = grid.ok(succ) & grid.ok(0.5 * (succ + P[None, :]))
        if others is not None:
            dm = _min_dist_motion(P, succ, other_at(k), other_at(k + 1))
            ok &= (dm >= clear_aa).all(axis=1)
        for s in np.nonzero(ok)[0]:
            sp = (float(succ[s, 0]), float(succ[s, 1]))
            skey = (int(round(sp[0] / q)), int(round(sp[1] / q)), k + 1)
            if skey in seen:
                continue
            counter += 1
            heapq.heappush(open_, (k + 1 + h(sp), -(k + 1), counter, sp, (p, k)))
    return None, expansions


def prioritized_plan(starts, goals, *, radius: float, speed: float, arena, obstacles=(),
                     dt: float = 0.25, margin: float = 0.3, seed: int = 0,
                     max_restarts: int = 4, slack: float = 3.0, weight: float = 1.2) -> Plan:
    """Plans every agent in priority order (see the module doc). ``margin`` (m) is added to
    both the agent-agent (2r) and the obstacle (r) clearance to absorb tracking error."""
    t0 = time.perf_counter()
    n = len(starts)
    step = speed * dt
    grid = FreeGrid(arena, obstacles, radius + margin)
    straight = [math.dist(s, g) for s, g in zip(starts, goals)]
    t_max = int(math.ceil(slack * max(straight, default=0.0) / step)) + 40
    order = sorted(range(n), key=lambda i: (-straight[i], i))
    rng = np.random.default_rng(seed)
    expansions = 0
    for attempt in range(max_restarts + 1):
        paths: dict[int, np.ndarray] = {}
        failed = []
        for i in order:
            others = None
            if paths:
                L = t_max + 2
                others = np.stack([np.vstack([p, np.repeat(p[-1:], L - len(p), axis=0)])
                                   if len(p) < L else p[:L] for p in paths.values()], axis=1)
            path, e = plan_one(starts[i], goals[i], others, grid, step=step,
                               clear_aa=2 * radius + margin, t_max=t_max, weight=weight)
            expansions += e
            if path is None:
                failed.append(i)
                break
            paths[i] = path
        if not failed:
            return Plan(dt, [paths[i] for i in range(n)], order, expansions, attempt,
                        time.perf_counter() - t0)
        log.info("prioritized planning: agent %d found no path (attempt %d); reshuffling",
                 failed[0], attempt)
        order = [int(x) for x in rng.permutation(n)]
    # give up: the agents that found no path go straight (and the summary says so)
    for i in range(n):
        if i not in paths:
            paths[i] = np.array([starts[i], goals[i]], float)
    return Plan(dt, [paths[i] for i in range(n)], order, expansions, max_restarts,
                time.perf_counter() - t0, failed=[i for i in range(n) if i in failed])


# ------------------------------------------------------------------ wiring into the world
LOOKAHEAD = 0.05      # s: the reference is for when the agent's command takes effect


class Central(Plugin):
    """The centralized baseline (``--mode central``): plan once at the start from truth,
    then uplink each agent its own reference as a sensor reading."""

    name = "central"

    def __init__(self):
        self.plan = None

    def start(self, ctx) -> None:
        info, sc = ctx.info, ctx.info.sc
        if not info.goals:
            raise SystemExit("--mode central needs a scenario whose layout gives goals")
        self.plan = prioritized_plan(info.spawn, info.goals, radius=info.phys.radius,
                                     speed=sc.speed, arena=tuple(sc.arena),
                                     obstacles=sc.obstacles, seed=info.cfg.seed)
        p = self.plan
        log.info("centralized plan: %d agents, makespan %.2f s, %d expansions, %.2f s",
                 len(p.paths), p.makespan, p.expansions, p.planning_s)

    def sense(self, i: int, k: int, tick: TickView) -> dict:
        if i >= len(self.plan.paths):
            return {}
        return {"central": [round(v, 4) for v in self.plan.reference(i, tick.sim_t + LOOKAHEAD)]}

    def summary(self, end: EndView) -> dict:
        p = self.plan
        return {"central_plan": {
            "what": "centralized baseline: prioritized space-time A*, sees every agent",
            "planned_makespan_s": round(p.makespan, 3), "planning_s": round(p.planning_s, 3),
            "expansions": p.expansions, "restarts": p.restarts, "failed": p.failed,
            "dt": p.dt}}
