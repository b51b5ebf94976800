"""Behaviours an agent can be asked to run (``Mission.mode``), each a pure step function
of the agent's local view: its noisy sensors, its neighbour table and its mission."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agent.consensus import wrap
from agent.resilient import consensus_step
from agent.neighbours import NeighbourTable
from agent.planner import plan
from agent.steering import clamp_speed, scan_repulsion


@dataclass
class View:
    """Everything an agent may use to decide: nothing here is ground truth."""
    id: int
    now: float
    x: float
    y: float
    vx: float
    vy: float
    scan: list
    scan_range: float
    neighbours: NeighbourTable
    mission: object
    rng: np.random.Generator
    sensed: dict = field(default_factory=dict)   # extra sensor readings (Obs.ext), e.g. tasks
    period: float = 0.05                         # s, this agent's control period


@dataclass
class Decision:
    vx: float
    vy: float
    heading: float
    ext: dict = field(default_factory=dict)
    est: tuple | None = None     # (x, y, vx, vy) the behaviour's own state estimate, if it
                                 # filters one: the heartbeat then broadcasts it


class Flock:
    """Vicsek alignment at cruise speed, turning away from what the scan sees close by.

    The heading is the consensus state; walls and obstacles bend it (so the flock turns
    together rather than grinding along a wall)."""

    SAFE = 1.2        # m, scan distance below which the agent is pushed away (by what
                      #    lies ahead of it)
    NEAR = 0.2        # m, scan distance (from our edge) below which any hit pushes
    PUSH = 1.5        # weight of the scan push against the unit heading

    def __init__(self, agent_id: int, rng: np.random.Generator):
        self.heading = float(rng.uniform(-math.pi, math.pi))

    def step(self, v: View) -> Decision:
        m = v.mission
        eta = float(m.params.get("eta", 0.3))
        speed = float(m.params.get("speed", m.vmax))
        heard = [n.heading for n in v.neighbours.values()]
        # mean / W-MSR / median, noise on the state or the actuation (agent/resilient.py)
        state, h, self.robustness = consensus_step(self.heading, heard, m.params, eta, v.rng)
        rx, ry = scan_repulsion(v.scan, self.SAFE, heading=h, near=self.NEAR)
        if rx or ry:      # the push bends the flown heading; with state noise (Vicsek) the
            dx, dy = math.cos(h) + self.PUSH * rx, math.sin(h) + self.PUSH * ry   # state too,
            h = math.atan2(dy, dx)                                   # so the flock turns together
            if self.robustness.get("noise") == "state":
                state = h
        self.heading = wrap(state)
        vx, vy = clamp_speed(speed * math.cos(h), speed * math.sin(h), m.vmax)
        return Decision(vx, vy, self.heading)


class GoTo:
    """Plan once on the given map (A* + shortcutting), then follow the waypoints."""

    REACHED = 0.25        # m, waypoint switch distance
    MARGIN = 0.1          # m, planning clearance beyond the agent radius

    def __init__(self, agent_id: int, rng: np.random.Generator):
        self.path: list | None = None
        self.k = 1
        self.heading = 0.0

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


class Idle:
    def __init__(self, agent_id: int, rng: np.random.Generator):
        pass

    def step(self, v: View) -> Decision:
        return Decision(0.0, 0.0, 0.0)


MODES = {"flock": Flock, "goto": GoTo, "idle": Idle}

# coordination behaviours (issue 6): task allocation, coverage, map fusion, combined mission
from agent.missions import COORDINATION_MODES  # noqa: E402  (they use View/Decision above)
MODES.update(COORDINATION_MODES)

# collision avoidance (issue 7): ORCA to the goal, the no-avoidance baseline, and the drone of
# the centralized-planner baseline (tracks the reference the world uplinks)
from agent.orca import Direct, OrcaMode  # noqa: E402
from agent.central import CentralTrack  # noqa: E402
MODES.update({"orca": OrcaMode, "direct": Direct, "central": CentralTrack})

# learned control (issue 13): the exported MAPPO actor, numpy inference (agent/policy.py)
from agent.policy import PolicyMode  # noqa: E402
MODES["policy"] = PolicyMode
