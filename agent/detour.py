"""Getting round what the straight line cannot.

A drone that drives to its task in a straight line (with the scan's reactive push) stalls
in the pocket of an obstacle that stands between it and the task: the push and the pull
cancel and it sits there until the mission ends. When the distance to its target stops
shrinking and its own fused occupancy map shows an obstacle on the straight line (a drone
slowed by its neighbours is not stuck), it plans a path on that map (the planner's grid
search on the map's cells, what the swarm has seen occupied grown by the drone's radius;
unknown cells count as free, so the plan routes only round what is known) and follows the
waypoints; stalled again, it plans again with what it has learnt since. Drones can block the
way as well as walls: the neighbours it hears standing still (parked, or stuck themselves)
are discs on the planning grid too, so an approach stalled by agents plans round them (ORCA
is local: a wall of parked drones between an agent and its task deadlocks it). The
inflation by the radius is lifted around the start and the goal (a task near a wall lies in
its map cells' inflated margin), what is seen occupied stays blocked. Pure: a function of
the agent's own map, pose and the neighbours it hears.
"""

from __future__ import annotations

import math

import numpy as np

from agent.planner import GridMap, plan_on_grid

STALL_S = 3.0         # s without getting STALL_M closer to the target: stalled
STALL_M = 0.3         # m
OCCUPIED_L = 0.85     # log-odds above which a map cell is an obstacle (p ~ 0.7)
CLEARANCE = 0.1       # m beyond the drone's radius
REACHED = 0.35        # m, waypoint switch distance
UPSAMPLE = 2          # planning cells per map cell a side


def _disc(shape, res: float, x: float, y: float, r: float) -> tuple:
    """Index arrays of the planning cells (``[ix, iy]``) whose centres lie within ``r``."""
    nx, ny = shape
    i0, i1 = max(0, int((x - r) / res)), min(nx - 1, int((x + r) / res))
    j0, j1 = max(0, int((y - r) / res)), min(ny - 1, int((y + r) / res))
    if i0 > i1 or j0 > j1:
        return (np.zeros(0, int), np.zeros(0, int))
    ii, jj = np.mgrid[i0:i1 + 1, j0:j1 + 1]
    near = (((ii + 0.5) * res - x) ** 2 + ((jj + 0.5) * res - y) ** 2) <= r * r
    return ii[near], jj[near]


def dilate_disc(occ: np.ndarray, k: int) -> np.ndarray:
    """``occ`` grown by the disc of ``k`` cells (offsets with di^2 + dj^2 <= k^2; outside the
    grid counts as free): scipy's ``binary_dilation`` with that structure, in numpy, so an
    agent process does not import scipy.ndimage (a quarter of a second at every start).
    Row offset by row offset: a 1-D dilation along the row from a cumulative sum."""
    nx, ny = occ.shape
    c = np.zeros((nx, ny + 1), np.int32)
    np.cumsum(occ, axis=1, out=c[:, 1:])
    j = np.arange(ny)
    out = np.zeros(occ.shape, bool)
    for di in range(-k, k + 1):
        if abs(di) >= nx:
            continue
        w = math.isqrt(k * k - di * di)
        h = c[:, np.minimum(j + w + 1, ny)] > c[:, np.maximum(j - w, 0)]
        if di >= 0:
            out[:nx - di] |= h[di:]
        else:
            out[-di:] |= h[:nx + di]
    return out


def grown_grid(L: np.ndarray, cell: float, start, goal, radius: float,
               discs=()) -> GridMap:
    """The planning grid of the log-odds map ``L`` (rows = y, columns = x, cell size
    ``cell``): occupied cells grown by ``radius + CLEARANCE``, and ``discs`` (x, y, r: the
    drones standing in the way) grown the same; the growth lifted within that distance (and
    a cell) of the start and the goal (what is seen occupied stays blocked there)."""
    occ = np.repeat(np.repeat(L > OCCUPIED_L, UPSAMPLE, 0), UPSAMPLE, 1).T   # [ix, iy]
    res = cell / UPSAMPLE
    grow = radius + CLEARANCE
    k = int(math.ceil(grow / res))
    blocked = dilate_disc(occ, k) if occ.any() else occ.copy()
    for x, y, r in discs:
        blocked[_disc(blocked.shape, res, x, y, r + grow)] = True
    grid = GridMap.from_blocked(blocked, res)
    # the drone is where it is, the task is where it is: the growth is lifted out to where it
    # ends (k cells) and one cell more, so the lifted disc meets the free space beyond the
    # band (lifted only to ``grow``, a task 0.45 m from a wall was an island: never planned)
    lift = (k + 1) * res
    for p in (start, goal):
        near = _disc(blocked.shape, res, p[0], p[1], lift)
        blocked[near] = occ[near]
        blocked[grid.cell(p)] = False
    return grid


def plan_on_map(L: np.ndarray, cell: float, start, goal, radius: float,
                grid: GridMap | None = None) -> list | None:
    """Waypoints from start to goal round what ``L`` shows occupied; None if no path."""
    return plan_on_grid(grid or grown_grid(L, cell, start, goal, radius), start, goal)


class Detour:
    """Where to drive on the way to ``goal``: the goal itself, or the next waypoint of a
    path planned round an obstacle once the straight approach stalled."""

    def __init__(self):
        self.goal = None
        self.path: list | None = None
        self.k = 0
        self.best = math.inf
        self.since = 0.0
        self.plans = 0
        self.failed = 0
        self.round_agents = 0     # plans made because drones stood in the way

    def _progress(self, now: float, d: float) -> bool:
        """True while the distance ``d`` to the current target keeps shrinking."""
        if d < self.best - STALL_M:
            self.best, self.since = d, now
        return now - self.since < STALL_S

    def target(self, now: float, x: float, y: float, goal, fused, cell: float,
               radius: float, others=()) -> tuple[float, float]:
        """``fused()``: the agent's fused log-odds map, read only when a plan is needed;
        ``others``: (x, y, radius) of the drones heard standing still."""
        goal = (float(goal[0]), float(goal[1]))
        if goal != self.goal:
            self.goal, self.path, self.best, self.since = goal, None, math.inf, now
        if self.path is not None:
            while self.k < len(self.path) - 1 and math.dist((x, y), self.path[self.k]) < REACHED:
                self.k += 1
                self.best, self.since = math.inf, now
            tgt = self.path[self.k]
        else:
            tgt = goal
        if not self._progress(now, math.dist((x, y), tgt)) and math.dist((x, y), goal) > REACHED:
            self.best, self.since = math.inf, now
            L = fused()
            grid = grown_grid(L, cell, (x, y), goal, radius, others)
            if grid.free_line((x, y), tgt):
                return tgt                # nothing known in the way: slowed, not stuck
            path = plan_on_map(L, cell, (x, y), goal, radius, grid)
            if (path is None or len(path) < 2) and others:     # hemmed in by drones: the
                path = plan_on_map(L, cell, (x, y), goal, radius)   # map's way, as before
            elif others and grown_grid(L, cell, (x, y), goal, radius).free_line((x, y), tgt):
                self.round_agents += 1    # only drones were in the way
            self.plans += 1
            if path is None or len(path) < 2:
                self.failed += 1
                self.path = None
                return goal
            self.path, self.k = path, 1
            tgt = self.path[1]
        return tgt

    def report(self) -> dict:
        return {"detour": {"plans": self.plans, "failed": self.failed,
                           "round_agents": self.round_agents}}
