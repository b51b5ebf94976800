"""Shortest paths on graphs, once: ``scipy.sparse.csgraph`` for every search that fits.

The agents' path planner (agent/planner.py: an 8-connected occupancy grid), the world's
shortest-path reference (world/shortest.py: a visibility graph among grown obstacles) and the
radio's hop diameter (mesh/tasks.py) all build a sparse graph and ask it here. The
centralized baseline's space-time search (world/central.py) does not fit: its graph is the
time-expanded lattice of every position at every step, generated lazily as the search goes
and checked against the higher-priority trajectories, so it keeps its own A*. Pure, no I/O.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra, shortest_path

MOVES = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]


def route(graph: csr_matrix, source: int, target: int) -> tuple[float, list[int] | None]:
    """(cost, nodes from source to target) of the cheapest path (Dijkstra), or (inf, None)."""
    dist, pred = dijkstra(graph, directed=True, indices=source, return_predecessors=True)
    if not math.isfinite(dist[target]):
        return math.inf, None
    path = [int(target)]
    while path[-1] != source:
        path.append(int(pred[path[-1]]))
    return float(dist[target]), path[::-1]


def grid_graph(blocked: np.ndarray) -> csr_matrix:
    """The 8-connected graph of a grid's free cells (node ``ix * ny + iy``; a step costs its
    length in cells), with no corner cutting: a diagonal step needs both cells beside it
    free."""
    nx, ny = blocked.shape
    free = ~np.asarray(blocked, dtype=bool)
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, cost = [], [], []
    for dx, dy in MOVES:
        xa, xb = max(0, -dx), nx - max(0, dx)            # sources whose step stays inside
        ya, yb = max(0, -dy), ny - max(0, dy)
        ok = free[xa:xb, ya:yb] & free[xa + dx:xb + dx, ya + dy:yb + dy]
        if dx and dy:
            ok &= free[xa + dx:xb + dx, ya:yb] & free[xa:xb, ya + dy:yb + dy]
        rows.append(idx[xa:xb, ya:yb][ok])
        cols.append(idx[xa + dx:xb + dx, ya + dy:yb + dy][ok])
        cost.append(np.full(int(ok.sum()), math.hypot(dx, dy)))
    r, c, w = (np.concatenate(a) for a in (rows, cols, cost))
    return csr_matrix((w, (r, c)), shape=(nx * ny, nx * ny))


def grid_route(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
               ) -> list[tuple[int, int]] | None:
    """Cells (ix, iy) of a shortest 8-connected path from ``start`` to ``goal`` avoiding
    ``blocked`` cells, or None."""
    nx, ny = blocked.shape
    if blocked[start] or blocked[goal]:
        return None
    _, nodes = route(grid_graph(blocked), start[0] * ny + start[1], goal[0] * ny + goal[1])
    return None if nodes is None else [(k // ny, k % ny) for k in nodes]


def hops(pairs: np.ndarray, n: int) -> np.ndarray:
    """(n, n) hop counts of the undirected graph with edges ``pairs`` (inf: unreachable)."""
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    return shortest_path(g, directed=False, unweighted=True)
