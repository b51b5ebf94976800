"""Neighbour search over one snapshot of positions (KD-tree): O(n log n) to build, O(log n + d)
per query, so the world tick never does all-pairs work."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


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
        n = len(self.ids)
        if n < 2:
            return 0.0
        return 2.0 * len(self.tree.query_pairs(r)) / n

    def components(self, r: float) -> int:
        """Connected components of the disc graph of radius r."""
        n = len(self.ids)
        parent = list(range(n))

        def find(a):
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a
        if n and self.tree is not None:
            for a, b in self.tree.query_pairs(r):
                ra, rb = find(a), find(b)
                if ra != rb:
                    parent[ra] = rb
        return len({find(a) for a in range(n)})
