"""Contact and geometry constants of the arena, defined once: pymunk's shapes in the world's
physics, the collision judge, the centralized planner's free space and the twin's own
integrator all read these."""

from __future__ import annotations

from mesh.geometry import WALL

WALL_RADIUS = WALL        # m, the arena's walls are segments of this radius on its border
E_AGENT = 0.1             # elasticity of an agent's disc (pymunk multiplies a pair's)
E_STATIC = 0.2            # elasticity of walls and obstacles
FRICTION = 0.3            # an agent disc's friction
RELEASE = 0.02            # m, a contact ends once the gap exceeds this (judge, twin)
SPEED_CAP = 1.05          # a body's speed is capped at this times its speed limit, each step
SOLVER_ITERATIONS = 10    # pymunk's iterations per step

__all__ = ["WALL_RADIUS", "E_AGENT", "E_STATIC", "FRICTION", "RELEASE", "SPEED_CAP",
           "SOLVER_ITERATIONS"]
