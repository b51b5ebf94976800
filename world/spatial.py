"""Neighbour search over one snapshot of positions (KD-tree): O(n log n) to build, O(log n + d)
per query, so the world tick never does all-pairs work."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from mesh import metrics as mesh_metrics


class Snapshot:
    """Immutable positions and velocities of the live agents at one instant."""

    __slots__ = ("t", "ids", "pos", "vel", "index", "tree")

    def __init__(self, t: float, ids: list[int], pos: np.ndarray, vel: np.ndarray):
        self.t = t
        self.ids = list(ids)
        self.pos = pos
        self.vel = vel
        self.index = {a: k for k, a in enumerate(self.ids)}
        self.tree = cKDTree(pos) if len(ids) else None

    def within(self, agent: int, r: float) -> list[tuple[int, float]]:
        """(other agent id, distance) for every other agent within r of ``agent``."""
        k = self.index.get(agent)
        if k is None or self.tree is None:
            return []
        p = self.pos[k]
        out = []
        for j in self.tree.query_ball_point(p, r):
            if j != k:
                d = float(np.hypot(*(self.pos[j] - p)))
                out.append((self.ids[j], d))
        return out

    def mean_degree(self, r: float) -> float:
        """Average number of other agents within r (from truth)."""
        return mesh_metrics.mean_degree(self.pos, r, self.tree)

    def components(self, r: float) -> int:
        """Connected components of the disc graph of radius r."""
        return mesh_metrics.components(self.pos, r, self.tree)
