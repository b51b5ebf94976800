"""Geometry shared by every package, once: angles (wrap, circular mean), extrapolating a
report by its age, and distances and polygon tests on arrays of points (the world's truth
scoring, its collision judge, the planners and the twin use the same ones, so a cell the
world calls blocked is the cell an agent's planner calls blocked). Pure, no I/O.

One source, three callers. The per-element functions (marked ``@elementwise``) are written
with arithmetic, comparisons and the primitives below only, so the same source runs on numpy
arrays (as bound here), on plain Python floats (``scalar(fn)``: the judge's per-pair path,
where a numpy call per float would cost ten times the arithmetic) and on scalars inside
numba kernels (``learn/jit.py`` compiles them; ``np.where`` on scalars allocates there, so it
binds ``select`` to a plain choice). ``rebind`` is how both make their copy.
"""

from __future__ import annotations

import math
import types

import numpy as np

# elementwise primitives (numpy's; ``scalar`` and learn/jit.py bind others of the same meaning)
select = np.where            # select(cond, a, b): a where cond, else b
minimum = np.minimum
maximum = np.maximum
hypot = np.hypot
sqrt = np.sqrt
WALL = 0.05                  # m, radius of the arena's wall segments (world physics, judge, maps)


def elementwise(fn):
    """Mark ``fn`` as per-element math in the primitives above (it may call other marked
    functions): ``rebind`` and learn/jit.py copy it with other bindings."""
    fn.rebindable = True
    return fn


def batched(fn):
    """Mark a loop kernel over plain arrays (envs, agents, ...) written with the primitives
    above, marked functions and ``prange`` (``range`` here): plain Python on small inputs
    (the reference in tests), the twin's numba kernel when learn/jit.py compiles it."""
    fn.rebindable = True
    return fn


prange = range


def rebind(fn, prims: dict, make=None, _memo: dict | None = None):
    """A copy of the marked ``fn`` whose primitives are ``prims`` and whose marked callees
    are rebound the same way, each passed through ``make`` (e.g. a compiler), ``fn`` too."""
    memo = {} if _memo is None else _memo
    if fn not in memo:
        f = copy_with(fn, prims, make, memo)
        memo[fn] = make(f) if make is not None else f
    return memo[fn]


def copy_with(fn, prims: dict, make=None, _memo: dict | None = None):
    """A copy of any function whose globals name ``prims`` or marked functions: those are
    bound to ``prims`` and to ``rebind(callee, prims, make)``; ``fn`` itself is not made."""
    memo = {} if _memo is None else _memo
    g = dict(fn.__globals__)
    for name in fn.__code__.co_names:
        if name in prims:
            g[name] = prims[name]
        elif getattr(g.get(name), "rebindable", False):
            g[name] = rebind(g[name], prims, make, memo)
    f = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
    f.__qualname__, f.__module__, f.__doc__ = fn.__qualname__, fn.__module__, fn.__doc__
    return f


def _choose(c, a, b):
    return a if c else b


SCALAR = {"select": _choose, "minimum": min, "maximum": max, "hypot": math.hypot,
          "sqrt": math.sqrt}
_scalar_memo: dict = {}


def scalar(fn):
    """``fn`` for plain Python floats (math and builtins for the primitives). It may differ
    from the array form in the last bit (math.hypot is exactly rounded, numpy's is not)."""
    return rebind(fn, SCALAR, None, _scalar_memo)


def wrap(a: float) -> float:
    """Angle into (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def circular_mean(angles, default: float | None = None) -> float | None:
    """The mean direction of angles, as unit vectors (never raw angles); ``default`` when
    there is none (no angles, or they cancel out)."""
    sx = sy = 0.0
    for a in angles:
        sx += math.cos(a)
        sy += math.sin(a)
    return math.atan2(sy, sx) if (sx or sy) else default


def extrapolate(x: float, y: float, vx: float, vy: float, age: float,
                max_age: float) -> tuple[float, float]:
    """Where a body reported at (x, y) moving at (vx, vy) is ``age`` s later, trusting the
    reported velocity for at most ``max_age`` s."""
    a = min(max_age, max(0.0, age))
    return x + vx * a, y + vy * a


@elementwise
def segment_closest(px, py, ax, ay, bx, by):
    """The point of segment a-b nearest to (px, py) (a degenerate segment: a)."""
    ex, ey = bx - ax, by - ay
    L2 = ex * ex + ey * ey
    t = ((px - ax) * ex + (py - ay) * ey) / select(L2 > 0.0, L2, 1.0)
    t = minimum(1.0, maximum(0.0, t))
    return ax + t * ex, ay + t * ey


@elementwise
def segment_dist(px, py, ax, ay, bx, by):
    """Distance from (px, py) to the segment a-b."""
    cx, cy = segment_closest(px, py, ax, ay, bx, by)
    return hypot(px - cx, py - cy)


@elementwise
def orient(ax, ay, bx, by, cx, cy):
    """Twice the signed area of the triangle a, b, c (> 0: c left of a -> b)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def signed_area2(poly) -> float:
    """Twice the signed area of a polygon (> 0: counter-clockwise)."""
    P = np.asarray(poly, dtype=float).reshape(-1, 2)
    return float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))


def ccw(poly) -> np.ndarray:
    """The polygon's vertices (m x 2) in counter-clockwise order."""
    P = np.asarray(poly, dtype=float).reshape(-1, 2)
    return P if signed_area2(P) >= 0 else P[::-1]


def inside_polygon(px, py, poly):
    """Even-odd rule point-in-polygon for arrays of points."""
    inside = np.zeros(np.shape(px), dtype=bool)
    n = len(poly)
    for k in range(n):
        x1, y1 = poly[k]
        x2, y2 = poly[(k + 1) % n]
        cond = (y1 > py) != (y2 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = (x2 - x1) * (py - y1) / (y2 - y1) + x1
        inside ^= cond & (px < xint)
    return inside


def dist_to_edges(px, py, poly):
    """Distance from each point to the polygon's boundary."""
    d = np.full(np.shape(px), np.inf)
    n = len(poly)
    for k in range(n):
        x1, y1 = poly[k]
        x2, y2 = poly[(k + 1) % n]
        d = np.minimum(d, segment_dist(px, py, x1, y1, x2, y2))
    return d


def dist_to_polygon(px, py, poly):
    """Distance from each point to the polygon (0 inside)."""
    d = dist_to_edges(px, py, poly)
    d[inside_polygon(px, py, poly)] = 0.0
    return d


@elementwise
def convex_dist(px, py, poly):
    """Distance from (px, py) to a convex polygon (0 inside or on it): the one-point form of
    ``dist_to_polygon`` for convex polygons (``scalar(convex_dist)`` on Python floats)."""
    n = len(poly)
    d = math.inf
    pos = neg = False
    for k in range(n):
        ax, ay = poly[k][0], poly[k][1]
        bx, by = poly[(k + 1) % n][0], poly[(k + 1) % n][1]
        c = orient(ax, ay, bx, by, px, py)
        pos = pos | (c >= 0)
        neg = neg | (c < 0)
        d = minimum(d, segment_dist(px, py, ax, ay, bx, by))
    return select(pos & neg, d, 0.0)


@elementwise
def segments_dist(ax, ay, bx, by, cx, cy, dx, dy):
    """Distance between the segments a-b and c-d in the plane (0 where they cross)."""
    o1, o2 = orient(ax, ay, bx, by, cx, cy), orient(ax, ay, bx, by, dx, dy)
    o3, o4 = orient(cx, cy, dx, dy, ax, ay), orient(cx, cy, dx, dy, bx, by)
    d = minimum(minimum(segment_dist(cx, cy, ax, ay, bx, by), segment_dist(dx, dy, ax, ay, bx, by)),
                minimum(segment_dist(ax, ay, cx, cy, dx, dy), segment_dist(bx, by, cx, cy, dx, dy)))
    return select((o1 * o2 < 0) & (o3 * o4 < 0), 0.0, d)


@elementwise
def convex_segment_dist(ax, ay, bx, by, poly):
    """Distance from the segment a-b to a convex polygon (0 where it starts inside or
    crosses an edge)."""
    n = len(poly)
    d = math.inf
    for k in range(n):
        cx, cy = poly[k][0], poly[k][1]
        ex, ey = poly[(k + 1) % n][0], poly[(k + 1) % n][1]
        d = minimum(d, segments_dist(ax, ay, bx, by, cx, cy, ex, ey))
    return select(convex_dist(ax, ay, poly) == 0.0, 0.0, d)
