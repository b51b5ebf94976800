"""Exact-ish shortest path among convex polygonal obstacles: a visibility graph + Dijkstra
(``mesh.search.route``, the planner's search too).

This is the world's independent reference for the single-agent baseline (the agent plans on
its own occupancy grid); obstacles are grown by the agent radius with mitred corners.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix

from mesh.geometry import ccw, orient
from mesh.search import route

Point = tuple[float, float]


def _ccw(poly) -> list[Point]:
    return [tuple(v) for v in ccw(poly).tolist()]


def inflate(poly: list[Point], r: float) -> list[Point]:
    """Grow a convex polygon by r: each edge moves out by r, corners are mitred."""
    p = _ccw([tuple(v) for v in poly])
    n = len(p)
    lines = []
    for k in range(n):
        (x0, y0), (x1, y1) = p[k], p[(k + 1) % n]
        dx, dy = x1 - x0, y1 - y0
        L = math.hypot(dx, dy)
        nx, ny = dy / L, -dx / L           # outward normal for a CCW polygon
        lines.append(((x0 + nx * r, y0 + ny * r), (dx, dy)))
    out = []
    for k in range(n):
        (ax, ay), (adx, ady) = lines[k - 1]
        (bx, by), (bdx, bdy) = lines[k]
        den = adx * bdy - ady * bdx
        if abs(den) < 1e-12:
            out.append((bx, by))
            continue
        t = ((bx - ax) * bdy - (by - ay) * bdx) / den
        out.append((ax + adx * t, ay + ady * t))
    return out


def _inside(pt: Point, poly: list[Point]) -> bool:
    """Strictly inside a CCW convex polygon."""
    x, y = pt
    n = len(poly)
    for k in range(n):
        (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
        if orient(x0, y0, x1, y1, x, y) <= 1e-9:
            return False
    return True


def _segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    o1, o2 = orient(*a, *b, *c), orient(*a, *b, *d)
    o3, o4 = orient(*c, *d, *a), orient(*c, *d, *b)
    eps = 1e-9
    return (o1 * o2 < -eps) and (o3 * o4 < -eps)


def visible(a: Point, b: Point, polys: list[list[Point]]) -> bool:
    for poly in polys:
        n = len(poly)
        for k in range(n):
            if _segments_cross(a, b, poly[k], poly[(k + 1) % n]):
                return False
        for f in (0.25, 0.5, 0.75):
            if _inside((a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f), poly):
                return False
    return True


def shortest_path(start: Point, goal: Point, obstacles: list[list[Point]], r: float,
                  arena: tuple[float, float]) -> tuple[float, list[Point]]:
    """Length and vertices of the shortest collision-free path for a disc of radius r."""
    polys = [_ccw(inflate(o, r)) for o in obstacles]
    w, h = arena
    nodes = [tuple(start), tuple(goal)]
    for poly in polys:
        cx = sum(x for x, _ in poly) / len(poly)
        cy = sum(y for _, y in poly) / len(poly)
        for x, y in poly:   # push corners out a hair so they are not "inside"
            dx, dy = x - cx, y - cy
            L = math.hypot(dx, dy) or 1.0
            q = (x + dx / L * 1e-6, y + dy / L * 1e-6)
            if r <= q[0] <= w - r and r <= q[1] <= h - r and not any(_inside(q, p) for p in polys):
                nodes.append(q)
    n = len(nodes)
    w = np.zeros((n, n))
    for u in range(n):
        for v in range(u + 1, n):
            if visible(nodes[u], nodes[v], polys):
                w[u, v] = w[v, u] = max(math.dist(nodes[u], nodes[v]), 1e-12)
    length, path = route(csr_matrix(w), 0, 1)
    if path is None:
        return math.inf, []
    return length, [nodes[k] for k in path]
