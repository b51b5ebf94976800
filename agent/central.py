"""Agent behaviour ``central``: the CENTRALIZED BASELINE's drone, which only obeys.

Why: to compare ORCA with a planner that sees everything, the agent must not add any
avoidance of its own. The world (``--mode central``, world/central.py) uplinks this agent's
planned reference every tick as a sensor reading, ``sensed["central"] = [x, y, vx, vy]``;
the behaviour tracks it: feed-forward velocity plus a proportional pull onto the reference
position (the drone lags its commands by the motor's time constant), capped a little above
cruise speed so it can catch up with a plan drawn at cruise speed. No reference (a world that
is not running the baseline): hold still and count it.
"""

from __future__ import annotations

import math

from agent.behaviour import Behaviour, Decision, View

KP = 2.0            # 1/s: position error -> velocity correction
CATCH_UP = 1.25     # x cruise speed: the command cap (the world's speed_max is 1.5 m/s)


def track(x: float, y: float, ref, vmax: float, kp: float = KP,
          cap: float = CATCH_UP) -> tuple[float, float]:
    """The velocity command that follows reference ``ref`` = (x, y, vx, vy) from (x, y)."""
    rx, ry, rvx, rvy = ref
    vx, vy = rvx + kp * (rx - x), rvy + kp * (ry - y)
    s = math.hypot(vx, vy)
    lim = cap * vmax
    if s > lim > 0:
        vx, vy = vx * lim / s, vy * lim / s
    return vx, vy


class CentralTrack(Behaviour):
    def __init__(self, agent_id: int, rng):
        super().__init__(agent_id, rng)
        self.missing = 0

    def report(self) -> dict:
        return {"central": {"missing_reference": self.missing}}

    def step(self, v: View) -> Decision:
        ref = v.sensed.get("central")
        if not (isinstance(ref, list) and len(ref) == 4
                and all(isinstance(q, (int, float)) and math.isfinite(q) for q in ref)):
            self.missing += 1
            return Decision(0.0, 0.0, self.heading)
        vx, vy = track(v.x, v.y, ref, v.mission.vmax)
        if math.hypot(vx, vy) > 1e-3:
            self.heading = math.atan2(vy, vx)
        return Decision(vx, vy, self.heading)
