"""Swarm metrics as pure functions of positions and velocities.

They live in ``mesh`` because two processes must compute the very same numbers: the world
scores a run live from its truth, and ``python -m recorder metrics`` re-scores it later from
the Truth messages in the recording. One formula, one place, so the two always agree.
"""

from __future__ import annotations

import math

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


def window_mean(series: list[tuple[float, float]], lo: float, hi: float) -> float | None:
    """Mean of a (t, value) series over lo <= t <= hi, rounded like the summaries."""
    win = [v for t, v in series if lo <= t <= hi]
    return round(float(np.mean(win)), 4) if win else None


def consensus_summary(series: list[tuple[float, float]], flock_s: float, eta: float) -> dict:
    """Stage 1 inside a longer mission: alignment during its flock phase (the second half of
    it, so the transient from random headings is left out)."""
    return {"flock_s": flock_s, "order_parameter": window_mean(series, flock_s / 2, flock_s),
            "eta": eta}


def circ_mean(angles) -> float | None:
    angles = list(angles)
    if not angles:
        return None
    return math.atan2(sum(math.sin(a) for a in angles), sum(math.cos(a) for a in angles))


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def heading_of(vel: np.ndarray, min_speed: float = 0.05) -> float | None:
    """The circular mean direction of the velocities faster than ``min_speed`` (None if
    nobody moves)."""
    if not len(vel):
        return None
    sp = np.hypot(vel[:, 0], vel[:, 1])
    return circ_mean(math.atan2(v[1], v[0]) for v in vel[sp > min_speed])


class Arrivals:
    """Goal completion judged from truth at each control tick: when each agent first came
    within ``tol`` of its goal, and when all of them were in at once (every one of the
    ``n`` agents in the arena and at its goal)."""

    def __init__(self, goals: list | None, n: int, tol: float = 0.3):
        self.goals = goals
        self.n = n
        self.tol = tol
        self.first_arrival: dict[int, float] = {}
        self.completed = False
        self.completion_time: float | None = None

    def tick(self, ids: list[int], pos, now: float) -> bool:
        """True at the tick everybody is in (once)."""
        if not self.goals or self.completed:
            return False
        all_in = len(ids) == self.n
        for k, i in enumerate(ids):
            g = self.goals[i]
            if g is None:
                continue
            inside = math.dist(pos[k], g) < self.tol
            if inside and i not in self.first_arrival:
                self.first_arrival[i] = now
            all_in = all_in and inside
        if all_in:
            self.completed = True
            self.completion_time = now
        return all_in

    def summary(self, starts: list, speed: float) -> dict:
        arrivals = list(self.first_arrival.values())
        ds = [math.dist(starts[i], g) for i, g in enumerate(self.goals or []) if g is not None]
        bound = max(ds) / speed if ds and speed > 0 else None
        return {"completed": self.completed,
                "completion_time_s": round(self.completion_time, 3) if self.completed else None,
                "arrived": len(arrivals),
                "mean_arrival_s": round(float(np.mean(arrivals)), 3) if arrivals else None,
                "straight_line_bound_s": round(bound, 3) if bound is not None else None}
