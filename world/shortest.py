"""Exact-ish shortest path among convex polygonal obstacles: a visibility graph + Dijkstra.

This is the world's independent reference for the single-agent baseline (the agent plans
with its own A*); obstacles are grown by the agent radius with mitred corners.
"""

from __future__ import annotations

import heapq
import math

Point = tuple[float, float]


def _ccw(poly: list[Point]) -> list[Point]:
    area = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1]))
    return poly if area > 0 else poly[::-1]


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
        if (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0) <= 1e-9:
            return False
    return True


def _segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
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
    dist = {0: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, 0)]
    done = set()
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        done.add(u)
        if u == 1:
            break
        for v in range(len(nodes)):
            if v in done or v == u:
                continue
            if not visible(nodes[u], nodes[v], polys):
                continue
            nd = d + math.dist(nodes[u], nodes[v])
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                prev[v] = u
                heapq.heappush(heap, (nd, v))
    if 1 not in dist:
        return math.inf, []
    path = [nodes[1]]
    k = 1
    while k != 0:
        k = prev[k]
        path.append(nodes[k])
    return dist[1], path[::-1]
