"""Coverage measured from truth: which cells some agent's sensor disc (radius r) has swept.

Why: agents only know what they think they covered; the milestone is judged here from true
positions. A cell counts when its centre has been within r of a true agent position at a
control tick (at 20 Hz and 1 m/s the disc moves 5 cm between ticks, far below r). Cells whose
centre lies inside an obstacle are not part of the area. The floor is
T0 = A / (n v 2r); uncoordinated random search covers 1 - exp(-t/T0) (95 % at 3.0 T0).
In ``mesh`` because the world scores a run with it live and ``python -m recorder metrics``
again from the recorded truth.
"""

from __future__ import annotations

import math

import numpy as np

from mesh.geometry import inside_polygon


class TruthCoverage:
    def __init__(self, arena, obstacles, r: float, cell: float = 0.5):
        self.r = float(r)
        self.cell = float(cell)
        self.nx = int(math.ceil(arena[0] / cell))
        self.ny = int(math.ceil(arena[1] / cell))
        xs = (np.arange(self.nx) + 0.5) * cell
        ys = (np.arange(self.ny) + 0.5) * cell
        self.cx, self.cy = np.meshgrid(xs, ys)
        blocked = np.zeros(self.cx.shape, dtype=bool)
        for poly in obstacles:
            blocked |= inside_polygon(self.cx, self.cy, poly)
        self.valid = ~blocked
        self.covered = np.zeros(self.cx.shape, dtype=bool)
        self.area = float(self.valid.sum()) * cell * cell
        self.t95: float | None = None
        self.series: list[tuple[float, float]] = []

    def sweep(self, pos: np.ndarray, now: float) -> float:
        c, r = self.cell, self.r
        for x, y in pos:
            c0, c1 = max(0, int((x - r) / c)), min(self.nx, int((x + r) / c) + 1)
            r0, r1 = max(0, int((y - r) / c)), min(self.ny, int((y + r) / c) + 1)
            if c0 < c1 and r0 < r1:
                self.covered[r0:r1, c0:c1] |= ((self.cx[r0:r1, c0:c1] - x) ** 2 +
                                               (self.cy[r0:r1, c0:c1] - y) ** 2 <= r * r)
        f = self.fraction()
        if self.t95 is None and f >= 0.95:
            self.t95 = round(now, 3)
        return f

    def tick(self, pos: np.ndarray, now: float) -> float:
        """One control tick: sweep, and sample the series about once a second."""
        f = self.sweep(pos, now)
        if not self.series or now - self.series[-1][0] >= 1.0:
            self.series.append((round(now, 2), round(f, 4)))
        return f

    def summary(self, n_alive: int, speed: float) -> dict:
        """The ``coverage`` summary with ``n_alive`` agents at the end flying at ``speed``."""
        floor = self.floor_s(max(1, n_alive), speed)
        return {"fraction": round(self.fraction(), 4), "time_to_95_s": self.t95,
                "floor_s": round(floor, 3),
                "time_to_95_over_floor": round(self.t95 / floor, 3) if self.t95 else None,
                "random_search_95_over_floor": 3.0, "sensor_r": self.r,
                "area_m2": round(self.area, 2), "series": self.series}

    def fraction(self) -> float:
        v = self.valid.sum()
        return float((self.covered & self.valid).sum() / v) if v else 1.0

    def floor_s(self, n: int, v: float) -> float:
        return self.area / (n * v * 2 * self.r)


def random_search_fraction(t_over_t0: float) -> float:
    """Koopman's uncoordinated random search: 1 - exp(-t/T0)."""
    return 1.0 - math.exp(-t_over_t0)
