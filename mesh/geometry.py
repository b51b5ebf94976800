"""Polygon geometry on arrays of points, shared by the world (truth scoring) and the agents
(planning on a granted map): one implementation, so a cell the world calls blocked is the
cell an agent's planner calls blocked. Pure numpy, no I/O."""

from __future__ import annotations

import numpy as np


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
