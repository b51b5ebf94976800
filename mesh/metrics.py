"""Swarm metrics as pure functions of positions and velocities.

They live in ``mesh`` because two processes must compute the very same numbers: the world
scores a run live from its truth, and ``python -m recorder metrics`` re-scores it later from
the Truth messages in the recording. One formula, one place, so the two always agree.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def order_parameter(vel: np.ndarray, min_speed: float = 0.05) -> float:
    """Vicsek order phi = |sum of unit heading vectors| / N over agents that move.

    Headings are the directions of the true velocities; an agent slower than ``min_speed``
    has no heading and is left out (N counts only moving agents)."""
    if len(vel) == 0:
        return 0.0
    s = np.hypot(vel[:, 0], vel[:, 1])
    moving = s > min_speed
    if not moving.any():
        return 0.0
    u = vel[moving] / s[moving, None]
    return float(np.hypot(u[:, 0].sum(), u[:, 1].sum()) / moving.sum())


def steady_mean(series: list[tuple[float, float]], start_frac: float = 0.5) -> float | None:
    """Mean of a (t, value) series over its last (1 - start_frac) of time: the steady state."""
    if not series:
        return None
    t0, t1 = series[0][0], series[-1][0]
    cut = t0 + (t1 - t0) * start_frac
    vals = [v for t, v in series if t >= cut]
    return round(float(np.mean(vals)), 4) if vals else None


def disc_pairs(pos: np.ndarray, r: float, tree: cKDTree | None = None) -> set:
    """Index pairs (a < b) of positions within distance r (the radio's disc graph)."""
    if len(pos) < 2:
        return set()
    return (tree if tree is not None else cKDTree(pos)).query_pairs(r)


def mean_degree(pos: np.ndarray, r: float, tree: cKDTree | None = None) -> float:
    """Average number of other agents within r."""
    n = len(pos)
    if n < 2:
        return 0.0
    return 2.0 * len(disc_pairs(pos, r, tree)) / n


def components(pos: np.ndarray, r: float, tree: cKDTree | None = None) -> int:
    """Connected components of the disc graph of radius r."""
    n = len(pos)
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a
    for a, b in disc_pairs(pos, r, tree):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    return len({find(a) for a in range(n)})
