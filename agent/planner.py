"""Path planning on an occupancy grid: for an agent given the map (the single-agent baseline),
and round obstacles on an agent's own fused map (``agent/detour.py``).

The shortest path on an occupancy grid (8-connected, obstacles grown by the agent's radius
plus a margin; the one graph search of ``mesh/search.py``), then line-of-sight shortcutting
of the grid path (string pulling), so the path is close to the true shortest path rather
than a staircase.
"""

from __future__ import annotations

import math

import numpy as np

from mesh.geometry import dist_to_polygon
from mesh.search import grid_route

Point = tuple[float, float]


class GridMap:
    """Occupancy grid of a walled arena with polygonal obstacles, grown by ``clearance``."""

    def __init__(self, arena: Point, obstacles: list[list[Point]], clearance: float,
                 resolution: float = 0.1):
        self.res = resolution
        self.w, self.h = arena
        self.nx = int(math.ceil(self.w / resolution))
        self.ny = int(math.ceil(self.h / resolution))
        xs = (np.arange(self.nx) + 0.5) * resolution
        ys = (np.arange(self.ny) + 0.5) * resolution
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        blocked = (X < clearance) | (Y < clearance) | (X > self.w - clearance) | (Y > self.h - clearance)
        for poly in obstacles:
            blocked |= dist_to_polygon(X, Y, [tuple(p) for p in poly]) < clearance
        self.blocked = blocked

    @classmethod
    def from_blocked(cls, blocked: np.ndarray, resolution: float) -> "GridMap":
        """A grid from a ready boolean array indexed [ix, iy] (e.g. a grown occupancy map)."""
        g = cls.__new__(cls)
        g.res = resolution
        g.nx, g.ny = blocked.shape
        g.w, g.h = g.nx * resolution, g.ny * resolution
        g.blocked = blocked
        return g

    def cell(self, p: Point) -> tuple[int, int]:
        return (min(self.nx - 1, max(0, int(p[0] / self.res))),
                min(self.ny - 1, max(0, int(p[1] / self.res))))

    def center(self, c: tuple[int, int]) -> Point:
        return ((c[0] + 0.5) * self.res, (c[1] + 0.5) * self.res)

    def free_line(self, a: Point, b: Point) -> bool:
        L = math.dist(a, b)
        steps = max(2, int(L / (self.res * 0.5)))
        for s in range(steps + 1):
            t = s / steps
            c = self.cell((a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t))
            if self.blocked[c]:
                return False
        return True


def astar(grid: GridMap, start: Point, goal: Point) -> list[Point] | None:
    """A shortest 8-connected grid path (no corner cutting; ``mesh.search``, Dijkstra on
    the grid's graph): cell centres from start to goal, or None."""
    cells = grid_route(grid.blocked, grid.cell(start), grid.cell(goal))
    return None if cells is None else [grid.center(c) for c in cells]


def shortcut(grid: GridMap, path: list[Point]) -> list[Point]:
    """Greedy string pulling: from each kept point jump to the farthest visible one."""
    if len(path) <= 2:
        return list(path)
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not grid.free_line(path[i], path[j]):
            j -= 1
        out.append(path[j])
        i = j
    return out


def plan(arena: Point, obstacles: list[list[Point]], start: Point, goal: Point,
         clearance: float, resolution: float = 0.1) -> list[Point] | None:
    """Waypoints from start to goal (start and goal included), or None if unreachable."""
    return plan_on_grid(GridMap(arena, obstacles, clearance, resolution), start, goal)


def plan_on_grid(grid: GridMap, start: Point, goal: Point) -> list[Point] | None:
    """``plan`` on a ready grid: the grid path from start to goal, string-pulled."""
    raw = astar(grid, start, goal)
    if raw is None:
        return None
    raw[0], raw[-1] = tuple(start), tuple(goal)
    return shortcut(grid, raw)


def path_length(path: list[Point]) -> float:
    return sum(math.dist(a, b) for a, b in zip(path, path[1:]))
