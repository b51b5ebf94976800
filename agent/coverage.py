"""Coverage knowledge and target choice from local information only.

Why: with no central planner, each agent must decide where to sweep from what it has seen and
what its neighbours told it. The knowledge is a bitmap of cells known to be swept; merging a
neighbour's bitmap is an OR, so repeated, reordered or relayed bitmaps never do harm
(idempotent, commutative). The target is the nearest unswept cell inside the agent's own
Voronoi region (cells closer to it than to any neighbour it hears), which spreads agents out
instead of sending them all to the same frontier; an agent with an empty region takes the
nearest unswept cell anywhere.
"""

from __future__ import annotations

import math

import numpy as np


class CoverageGrid:
    """Cells of ``cell`` metres over the arena; ``covered[r, c]`` is True once swept."""

    def __init__(self, arena: tuple[float, float], cell: float = 0.5):
        self.w, self.h = float(arena[0]), float(arena[1])
        self.cell = float(cell)
        self.nx = max(1, int(math.ceil(self.w / cell)))
        self.ny = max(1, int(math.ceil(self.h / cell)))
        self.covered = np.zeros((self.ny, self.nx), dtype=bool)
        xs = (np.arange(self.nx) + 0.5) * cell
        ys = (np.arange(self.ny) + 0.5) * cell
        self.cx, self.cy = np.meshgrid(xs, ys)      # cell centres, shape (ny, nx)

    def mark_disc(self, x: float, y: float, r: float) -> int:
        """Mark every cell whose centre is within r of (x, y); returns newly covered cells."""
        c = self.cell
        c0, c1 = max(0, int((x - r) / c)), min(self.nx, int((x + r) / c) + 1)
        r0, r1 = max(0, int((y - r) / c)), min(self.ny, int((y + r) / c) + 1)
        if c0 >= c1 or r0 >= r1:
            return 0
        sub = (self.cx[r0:r1, c0:c1] - x) ** 2 + (self.cy[r0:r1, c0:c1] - y) ** 2 <= r * r
        before = int(self.covered[r0:r1, c0:c1].sum())
        self.covered[r0:r1, c0:c1] |= sub
        return int(self.covered[r0:r1, c0:c1].sum()) - before

    def is_covered_point(self, x: float, y: float) -> bool:
        c = min(self.nx - 1, max(0, int(x / self.cell)))
        r = min(self.ny - 1, max(0, int(y / self.cell)))
        return bool(self.covered[r, c])

    def fraction(self) -> float:
        return float(self.covered.mean())

    def to_bits(self) -> bytes:
        return np.packbits(self.covered.ravel()).tobytes()

    def merge_bits(self, data: bytes) -> bool:
        """OR a neighbour's bitmap in; False (and no change) if it has the wrong size."""
        n = self.nx * self.ny
        if not isinstance(data, (bytes, bytearray)) or len(data) != (n + 7) // 8:
            return False
        bits = np.unpackbits(np.frombuffer(bytes(data), dtype=np.uint8))[:n].astype(bool)
        self.covered |= bits.reshape(self.ny, self.nx)
        return True


def choose_target(g: CoverageGrid, me: tuple[float, float], others: list[tuple[float, float]],
                  heading: float = 0.0, turn_cost: float = 0.25) -> tuple[float, float] | None:
    """The unswept cell to go to next, or None when everything known is swept.

    Cost = distance, plus a small penalty for turning away from the current heading (gives
    lawn-mower-like straight sweeps); restricted to the own Voronoi region when it has any
    unswept cell."""
    free = ~g.covered
    if not free.any():
        return None
    cx, cy = g.cx[free], g.cy[free]
    dx, dy = cx - me[0], cy - me[1]
    d = np.hypot(dx, dy)
    cost = d + turn_cost * (d - (dx * math.cos(heading) + dy * math.sin(heading)))
    if others:
        o = np.asarray(others, dtype=float)
        dmin = np.min(np.hypot(cx[:, None] - o[None, :, 0], cy[:, None] - o[None, :, 1]), axis=1)
        mine = d <= dmin
        if mine.any():
            cost = np.where(mine, cost, np.inf)
    k = int(np.argmin(cost))
    return float(cx[k]), float(cy[k])
