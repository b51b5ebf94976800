"""Own-state estimate: the agent's position and velocity filtered from its noisy fixes.

Why: the pose sensor's fix scatters by ~5 cm and the velocity reading by ~3 cm/s every tick.
ORCA must keep a margin at least that wide (twice: ours and the neighbour's), and at the
packing of ``dense`` that margin, not the drones, is what fills the arena. The agent knows
what it commanded and roughly how its motor follows a command (first-order lag ``tau``,
bounded acceleration), so it can predict where it will be and blend each new fix into that
prediction (a steady-state, fixed-gain Kalman filter per axis: an alpha-beta filter with the
command as input). The estimate is what ORCA decides from and what the heartbeat broadcasts,
so neighbours get the filtered state too: the relative noise drops about threefold.

Pure: a function of the fixes and commands it is given; the gains are constants.
"""

from __future__ import annotations

import math


class PoseFilter:
    """Alpha-beta filter on (x, y, vx, vy) with the last velocity command as the input.

    ``alpha`` / ``beta``: weight of a new position / velocity fix against the prediction
    (1 = trust the sensor only). A fix identical to the previous one is a repeated
    observation (no new sensor reading this tick): it is predicted over, not counted twice.
    A fix farther than ``reset_m`` from the prediction (teleport, world restart) resets.
    """

    def __init__(self, alpha: float = 0.25, beta: float = 0.35, tau: float = 0.25,
                 accel: float = 3.0, reset_m: float = 1.0):
        self.alpha, self.beta, self.tau, self.accel, self.reset_m = alpha, beta, tau, accel, reset_m
        self.state: tuple[float, float, float, float] | None = None
        self.t = 0.0
        self.last_fix: tuple[float, float, float, float] | None = None

    def update(self, now: float, fix: tuple[float, float, float, float],
               command: tuple[float, float]) -> tuple[float, float, float, float]:
        if self.state is None or not all(math.isfinite(v) for v in self.state):
            self.state, self.t, self.last_fix = tuple(fix), now, tuple(fix)
            return self.state
        x, y, vx, vy = self.state
        dt = min(0.5, max(0.0, now - self.t))
        self.t = now
        # predict: the motor pulls the velocity towards the command with lag tau, its
        # acceleration capped (then it is a constant push for this short step)
        ux, uy = command
        ax, ay = (ux - vx) / self.tau, (uy - vy) / self.tau
        a = math.hypot(ax, ay)
        if a > self.accel:
            nvx = vx + ax * self.accel / a * dt
            nvy = vy + ay * self.accel / a * dt
        else:
            f = 1.0 - math.exp(-dt / self.tau)
            nvx, nvy = vx + (ux - vx) * f, vy + (uy - vy) * f
        x, y = x + 0.5 * (vx + nvx) * dt, y + 0.5 * (vy + nvy) * dt
        vx, vy = nvx, nvy
        fix = tuple(fix)
        if fix != self.last_fix:
            self.last_fix = fix
            if math.hypot(fix[0] - x, fix[1] - y) > self.reset_m:
                self.state = fix
                return fix
            al, be = self.alpha, self.beta
            x, y = x + al * (fix[0] - x), y + al * (fix[1] - y)
            vx, vy = vx + be * (fix[2] - vx), vy + be * (fix[3] - vy)
        self.state = (x, y, vx, vy)
        return self.state
