"""Geometry shared by every package, once: angles (wrap, circular mean), extrapolating a
report by its age, and polygon tests on arrays of points (the world's truth scoring and the
agents' planning on a granted map use the same ones, so a cell the world calls blocked is
the cell an agent's planner calls blocked). Pure, no I/O."""

from __future__ import annotations

import math

import numpy as np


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


def inside_polygon(px: np.ndarray, py: np.ndarray, poly) -> np.ndarray:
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


def dist_to_edges(px: np.ndarray, py: np.ndarray, poly) -> np.ndarray:
    """Distance from each point to the polygon's boundary."""
    d = np.full(np.shape(px), np.inf)
    n = len(poly)
    for k in range(n):
        x1, y1 = poly[k]
        x2, y2 = poly[(k + 1) % n]
        dx, dy = x2 - x1, y2 - y1
        L2 = dx * dx + dy * dy or 1e-12
        t = np.clip(((px - x1) * dx + (py - y1) * dy) / L2, 0.0, 1.0)
        d = np.minimum(d, np.hypot(px - (x1 + t * dx), py - (y1 + t * dy)))
    return d


def dist_to_polygon(px: np.ndarray, py: np.ndarray, poly) -> np.ndarray:
    """Distance from each point to the polygon (0 inside)."""
    d = dist_to_edges(px, py, poly)
    d[inside_polygon(px, py, poly)] = 0.0
    return d
