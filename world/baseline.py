"""The single-agent baseline's score (mode ``goto``): agent 0 drives to the scenario's goal on
a granted map; the run ends when it is within ``GOAL_TOLERANCE`` of it, and the summary's
``goal`` section compares its path with the visibility-graph shortest path (world/shortest.py).
"""

from __future__ import annotations

import logging
import math

from world.plugin import EndView, Plugin, TickView
from world.shortest import shortest_path

log = logging.getLogger("world.baseline")
GOAL_TOLERANCE = 0.3          # m


class Goal(Plugin):
    name = "goal"

    def __init__(self, goal, sc, radius: float):
        self.goal = tuple(goal)
        self.start_pos = None
        self.sc, self.radius = sc, radius
        self.reached = False
        self.time_s: float | None = None
        self.length = 0.0
        self._prev = None
        self.ctx = None

    def start(self, ctx) -> None:
        self.ctx = ctx
        self.start_pos = tuple(ctx.info.spawn[0])

    def on_tick(self, tick: TickView) -> None:
        k = tick.snap.index.get(0)
        if k is None:
            return
        p0 = tuple(tick.snap.pos[k])
        if self._prev is not None:
            self.length += math.dist(p0, self._prev)
        self._prev = p0
        if not self.reached and math.dist(p0, self.goal) < GOAL_TOLERANCE:
            self.reached, self.time_s = True, round(tick.sim_t, 3)
            log.info("goal reached at %.2f s", tick.sim_t)
            self.ctx.request_stop("goal reached")

    def summary(self, end: EndView) -> dict:
        shortest, _ = shortest_path(self.start_pos, self.goal, self.sc.obstacles, self.radius,
                                    self.sc.arena)
        return {"goal": {"reached": self.reached, "time_s": self.time_s,
                         "path_length": round(self.length, 3),
                         "shortest_length": round(shortest, 3),
                         "ratio": round(self.length / shortest, 4) if self.reached else None}}
