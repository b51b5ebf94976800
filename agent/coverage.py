"""Coverage knowledge and target choice from local information only.

Why: with no central planner, each agent must decide where to sweep from what it has seen and
what its neighbours told it. The knowledge is a bitmap of cells known to be swept; merging a
neighbour's bitmap is an OR, so repeated, reordered or relayed bitmaps never do harm
(idempotent, commutative). The target is the nearest unswept cell inside the agent's own
Voronoi region (cells closer to it than to any neighbour it hears), which spreads agents out
instead of sending them all to the same frontier; an agent with an empty region takes the
nearest unswept cell anywhere.

Persistent coverage (tasks keep appearing, so a swept cell goes stale): the grid also keeps
when each cell was last swept, on the agent's own clock. A cell not swept for ``revisit_s``
is due again, and the target cost trades distance against staleness. What neighbours send is
then the bitmap of the cells they swept in the last ``window`` seconds; a receiver dates those
cells at the packet's send time minus the window (never later than they really were swept),
so the merge stays a max: idempotent, commutative, and a lost packet only loses freshness.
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
        self.seen = np.full((self.ny, self.nx), -np.inf)    # s (own clock): last swept
        xs = (np.arange(self.nx) + 0.5) * cell
        ys = (np.arange(self.ny) + 0.5) * cell
        self.cx, self.cy = np.meshgrid(xs, ys)      # cell centres, shape (ny, nx)

    def mark_disc(self, x: float, y: float, r: float, now: float | None = None) -> int:
        """Mark every cell whose centre is within r of (x, y) (swept at ``now``, when given);
        returns newly covered cells."""
        c = self.cell
        c0, c1 = max(0, int((x - r) / c)), min(self.nx, int((x + r) / c) + 1)
        r0, r1 = max(0, int((y - r) / c)), min(self.ny, int((y + r) / c) + 1)
        if c0 >= c1 or r0 >= r1:
            return 0
        sub = (self.cx[r0:r1, c0:c1] - x) ** 2 + (self.cy[r0:r1, c0:c1] - y) ** 2 <= r * r
        before = int(self.covered[r0:r1, c0:c1].sum())
        self.covered[r0:r1, c0:c1] |= sub
        if now is not None:
            seen = self.seen[r0:r1, c0:c1]
            seen[sub] = np.maximum(seen[sub], now)
        return int(self.covered[r0:r1, c0:c1].sum()) - before

    def mark_discs(self, xs, ys, r: float, times=None) -> None:
        """``mark_disc`` for many centres at once (times per centre, or None): the same cells
        and sweep times as one call each, in one pass (a tick marks every heard neighbour)."""
        if not len(xs):
            return
        c = self.cell
        xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        c0 = np.maximum(0, ((xs - r) / c).astype(np.int64))    # int(): toward zero, as there
        c1 = np.minimum(self.nx, ((xs + r) / c).astype(np.int64) + 1)
        r0 = np.maximum(0, ((ys - r) / c).astype(np.int64))
        r1 = np.minimum(self.ny, ((ys + r) / c).astype(np.int64) + 1)
        w = np.arange(int(2 * r / c) + 3)
        cols, rows = c0[:, None] + w, r0[:, None] + w          # (k, w) each
        cc, rr = np.minimum(cols, self.nx - 1), np.minimum(rows, self.ny - 1)
        dx2 = (self.cx[0, cc] - xs[:, None]) ** 2                # by column
        dy2 = (self.cy[rr, 0] - ys[:, None]) ** 2                # by row
        inside = ((dx2[:, None, :] + dy2[:, :, None] <= r * r)
                  & (cols < c1[:, None])[:, None, :] & (rows < r1[:, None])[:, :, None])
        flat = (rr[:, :, None] * self.nx + cc[:, None, :])[inside]
        self.covered.reshape(-1)[flat] = True
        if times is not None:
            t = np.broadcast_to(np.asarray(times, dtype=float)[:, None, None], inside.shape)
            np.maximum.at(self.seen.reshape(-1), flat, t[inside])

    def is_covered_point(self, x: float, y: float) -> bool:
        c = min(self.nx - 1, max(0, int(x / self.cell)))
        r = min(self.ny - 1, max(0, int(y / self.cell)))
        return bool(self.covered[r, c])

    def is_due_point(self, x: float, y: float, now: float, revisit_s: float) -> bool:
        c = min(self.nx - 1, max(0, int(x / self.cell)))
        r = min(self.ny - 1, max(0, int(y / self.cell)))
        if revisit_s <= 0:
            return not self.covered[r, c]
        return bool(now - self.seen[r, c] > revisit_s)

    def fraction(self) -> float:
        return float(self.covered.mean())

    def to_bits(self) -> bytes:
        return np.packbits(self.covered.ravel()).tobytes()

    def merge_bits(self, data: bytes, at: float | None = None) -> bool:
        """OR a neighbour's bitmap in (its cells swept no later than ``at``, when given);
        False (and no change) if it has the wrong size."""
        n = self.nx * self.ny
        if not isinstance(data, (bytes, bytearray)) or len(data) != (n + 7) // 8:
            return False
        bits = np.unpackbits(np.frombuffer(bytes(data), dtype=np.uint8))[:n].astype(bool)
        bits = bits.reshape(self.ny, self.nx)
        self.covered |= bits
        if at is not None:
            self.seen[bits] = np.maximum(self.seen[bits], at)
        return True

    def recent_bits(self, now: float, window: float) -> bytes:
        """The cells swept within ``window`` s before ``now``, as a bitmap (``to_bits``'s
        layout): what persistent coverage sends."""
        return np.packbits((now - self.seen <= window).ravel()).tobytes()

    def due(self, now: float, revisit_s: float) -> np.ndarray:
        """Cells to sweep (again): never swept, or not for ``revisit_s`` s (0: never again)."""
        if revisit_s <= 0:
            return ~self.covered
        return now - self.seen > revisit_s


def sector_grid(arena: tuple[float, float], n: int) -> tuple[int, int]:
    """(rows, cols) of ``n`` home sectors: the factor pair whose rectangles are closest to
    square on this arena (12 on 20 x 20 m: 3 x 4)."""
    n = max(1, int(n))
    w, h = arena
    pairs = [(n // c, c) for c in range(1, n + 1) if n % c == 0]
    return min(pairs, key=lambda rc: (abs(math.log((w / rc[1]) / (h / rc[0]))), rc[1]))


def sector_of(x, y, arena: tuple[float, float], n: int) -> np.ndarray:
    """The home sector (row-major in ``sector_grid``) of each point. Why sectors: a sweep by
    Voronoi region of where teammates are now lets them drift together over the same ground;
    a fixed share that every agent computes from its id and the arena alone keeps every part
    swept on a period the size of a share, with no message."""
    rows, cols = sector_grid(arena, n)
    w, h = arena
    col = np.clip((np.asarray(x, dtype=float) / (w / cols)).astype(np.int64), 0, cols - 1)
    row = np.clip((np.asarray(y, dtype=float) / (h / rows)).astype(np.int64), 0, rows - 1)
    return row * cols + col


def choose_target(g: CoverageGrid, me: tuple[float, float], others: list[tuple[float, float]],
                  heading: float = 0.0, turn_cost: float = 0.25, todo: np.ndarray | None = None,
                  age: np.ndarray | None = None, stale_weight: float = 0.0
                  ) -> tuple[float, float] | None:
    """The cell to go to next among ``todo`` (default: the unswept ones), or None when there
    is none.

    Cost = distance, plus a small penalty for turning away from the current heading (gives
    lawn-mower-like straight sweeps), minus ``stale_weight`` m per second of the cell's
    ``age`` (persistent coverage: how long since it was swept); restricted to the own Voronoi
    region when it has any cell to do."""
    free = ~g.covered if todo is None else todo
    if not free.any():
        return None
    cx, cy = g.cx[free], g.cy[free]
    dx, dy = cx - me[0], cy - me[1]
    d = np.hypot(dx, dy)
    cost = d + turn_cost * (d - (dx * math.cos(heading) + dy * math.sin(heading)))
    if age is not None and stale_weight:
        cost = cost - stale_weight * age[free]
    if others:
        o = np.asarray(others, dtype=float)
        dmin = np.min(np.hypot(cx[:, None] - o[None, :, 0], cy[:, None] - o[None, :, 1]), axis=1)
        mine = d <= dmin
        if mine.any():
            cost = np.where(mine, cost, np.inf)
    k = int(np.argmin(cost))
    return float(cx[k]), float(cy[k])
