"""Behaviour ``flock``: Vicsek alignment at cruise speed, turning away from what the scan
sees ahead.

The heading is the consensus state (agent/consensus.py, agent/resilient.py); walls and
obstacles bend it (with noise on the state, the state too, so the flock turns together
rather than grinding along a wall).
"""

from __future__ import annotations

import math

import numpy as np

from agent.behaviour import Behaviour, Decision, View
from agent.resilient import consensus_step
from agent.steering import clamp_speed, scan_repulsion
from mesh.geometry import wrap
from mesh.params import FlockParams


class Flock(Behaviour):
    SAFE = 1.2        # m, scan distance below which the agent is pushed away (by what
                      #    lies ahead of it)
    NEAR = 0.2        # m, scan distance (from our edge) below which any hit pushes
    PUSH = 1.5        # weight of the scan push against the unit heading

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.heading = float(rng.uniform(-math.pi, math.pi))

    def step(self, v: View) -> Decision:
        return self.fly(v, self.params(v.mission, FlockParams))

    def fly(self, v: View, p: FlockParams) -> Decision:
        """One tick with the given parameters (the mission flies its own speed)."""
        heard = [n.heading for n in v.neighbours.values()]
        # mean / W-MSR / median, noise on the state or the actuation (agent/resilient.py)
        state, h, self.robustness = consensus_step(self.heading, heard, p, v.rng)
        rx, ry = scan_repulsion(v.scan, self.SAFE, heading=h, near=self.NEAR)
        if rx or ry:      # the push bends the flown heading; with state noise (Vicsek) the
            dx, dy = math.cos(h) + self.PUSH * rx, math.sin(h) + self.PUSH * ry   # state too,
            h = math.atan2(dy, dx)                                   # so the flock turns together
            if p.noise == "state":
                state = h
        self.heading = wrap(state)
        vx, vy = clamp_speed(p.speed * math.cos(h), p.speed * math.sin(h), v.mission.vmax)
        return Decision(vx, vy, self.heading)
