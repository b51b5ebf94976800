"""Behaviours ``goto`` (the single-agent baseline: plan once on the given map, follow the
waypoints) and ``idle`` (hold still)."""

from __future__ import annotations

import math

import numpy as np

from agent.behaviour import Behaviour, Decision, View
from agent.planner import plan


class GoTo(Behaviour):
    """Plan once on the given map (A* + shortcutting), then follow the waypoints."""

    REACHED = 0.25        # m, waypoint switch distance
    MARGIN = 0.1          # m, planning clearance beyond the agent radius

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.path: list | None = None
        self.k = 1

    def step(self, v: View) -> Decision:
        m = v.mission
        if m.goal is None:
            return Decision(0.0, 0.0, self.heading)
        if self.path is None:
            self.path = plan(tuple(m.arena), m.obstacles, (v.x, v.y), tuple(m.goal),
                             m.radius + self.MARGIN) or [(v.x, v.y), tuple(m.goal)]
            self.k = 1
        while self.k < len(self.path) - 1 and math.dist((v.x, v.y), self.path[self.k]) < self.REACHED:
            self.k += 1
        tx, ty = self.path[self.k]
        dx, dy = tx - v.x, ty - v.y
        d = math.hypot(dx, dy)
        final = self.k == len(self.path) - 1
        speed = m.vmax if not final else min(m.vmax, 1.2 * d)   # slow down on the last leg
        if d < 0.05:
            return Decision(0.0, 0.0, self.heading)
        self.heading = math.atan2(dy, dx)
        return Decision(speed * dx / d, speed * dy / d, self.heading)


class Idle(Behaviour):
    def step(self, v: View) -> Decision:
        return Decision(0.0, 0.0, 0.0)
