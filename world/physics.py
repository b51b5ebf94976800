"""The arena in pymunk: walls, static obstacles, agents as discs with mass and linear drag.

Agents command a desired velocity; the world's motor model turns it into a force with an
acceleration limit and a speed limit (agents cannot teleport or turn on a dime). Collisions
are counted from pymunk contact begins, per pair of shapes.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from world.config import PhysicsConfig, Scenario

AGENT, OBSTACLE = 1, 2


class Arena:
    def __init__(self, scenario: Scenario, phys: PhysicsConfig):
        self.sc = scenario
        self.cfg = phys
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.iterations = 10
        self.bodies: dict[int, pymunk.Body] = {}
        self.shapes: dict[int, pymunk.Circle] = {}
        self.collisions = {"agent_agent": 0, "agent_obstacle": 0}
        self._commands: dict[int, tuple[float, float]] = {}
        w, h = scenario.arena
        static = self.space.static_body
        corners = [(0, 0), (w, 0), (w, h), (0, h)]
        self.walls = []
        for a, b in zip(corners, corners[1:] + corners[:1]):
            seg = pymunk.Segment(static, a, b, 0.05)
            seg.collision_type = OBSTACLE
            seg.elasticity = 0.2
            self.walls.append(seg)
        self.space.add(*self.walls)
        for poly in scenario.obstacles:
            shape = pymunk.Poly(static, [tuple(p) for p in poly])
            shape.collision_type = OBSTACLE
            shape.elasticity = 0.2
            self.space.add(shape)
        self.space.on_collision(AGENT, AGENT, begin=self._on_agent_agent)
        self.space.on_collision(AGENT, OBSTACLE, begin=self._on_agent_obstacle)
        self._ray_dirs = [(math.cos(2 * math.pi * k / phys.scan_rays),
                           math.sin(2 * math.pi * k / phys.scan_rays))
                          for k in range(phys.scan_rays)]

    # -- collision counting -------------------------------------------------------------
    def _on_agent_agent(self, arbiter, space, data):
        self.collisions["agent_agent"] += 1

    def _on_agent_obstacle(self, arbiter, space, data):
        self.collisions["agent_obstacle"] += 1

    # -- agents -------------------------------------------------------------------------
    def free_at(self, x: float, y: float, clearance: float) -> bool:
        w, h = self.sc.arena
        if not (clearance <= x <= w - clearance and clearance <= y <= h - clearance):
            return False
        hits = self.space.point_query((x, y), clearance, pymunk.ShapeFilter())
        return not hits

    def spawn_positions(self, n: int, rng: np.random.Generator,
                        box: tuple[float, float, float, float] | None = None
                        ) -> list[tuple[float, float]]:
        """n free spots in the spawn region (or ``box``), at least 4 radii apart (seeded)."""
        x0, y0, x1, y1 = box or self.sc.spawn
        r = self.cfg.radius
        out: list[tuple[float, float]] = []
        for _ in range(200000):
            if len(out) == n:
                break
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if not self.free_at(x, y, 2 * r):
                continue
            if all((x - a) ** 2 + (y - b) ** 2 >= (4 * r) ** 2 for a, b in out):
                out.append((float(x), float(y)))
        if len(out) < n:
            raise SystemExit(f"cannot place {n} agents in spawn region {box or self.sc.spawn}")
        return out

    def add_agent(self, i: int, pos: tuple[float, float]) -> None:
        c = self.cfg
        body = pymunk.Body(c.mass, float("inf"))
        body.position = pos
        shape = pymunk.Circle(body, c.radius)
        shape.collision_type = AGENT
        shape.elasticity = 0.1
        shape.friction = 0.3
        shape.filter = pymunk.ShapeFilter(group=i + 1)
        self.space.add(body, shape)
        self.bodies[i] = body
        self.shapes[i] = shape

    def remove_agent(self, i: int) -> None:
        body = self.bodies.pop(i, None)
        shape = self.shapes.pop(i, None)
        self._commands.pop(i, None)
        if body is not None:
            self.space.remove(body, shape)

    def command(self, i: int, vx: float, vy: float) -> None:
        self._commands[i] = (vx, vy)

    def step(self, dt: float) -> None:
        """One physics step: motor forces from the latest commands, drag, integrate."""
        c = self.cfg
        for i, body in self.bodies.items():
            vx, vy = body.velocity
            dx, dy = self._commands.get(i, (0.0, 0.0))
            s = math.hypot(dx, dy)
            if s > c.speed_max:
                dx, dy = dx * c.speed_max / s, dy * c.speed_max / s
            ax, ay = (dx - vx) / c.tau, (dy - vy) / c.tau
            a = math.hypot(ax, ay)
            if a > c.accel_max:
                ax, ay = ax * c.accel_max / a, ay * c.accel_max / a
            # motor: acceleration-limited tracking plus drag feed-forward at the desired
            # velocity; the linear drag itself acts on the real velocity
            body.force = (c.mass * ax + c.drag * (dx - vx), c.mass * ay + c.drag * (dy - vy))
        self.space.step(dt)
        for body in self.bodies.values():
            vx, vy = body.velocity
            s = math.hypot(vx, vy)
            if s > c.speed_max * 1.05:
                body.velocity = (vx * c.speed_max * 1.05 / s, vy * c.speed_max * 1.05 / s)

    # -- truth and sensors --------------------------------------------------------------
    def state(self) -> tuple[list[int], np.ndarray, np.ndarray]:
        """(ids, positions (n,2), velocities (n,2)) of every body, ids sorted."""
        ids = sorted(self.bodies)
        pos = np.array([tuple(self.bodies[i].position) for i in ids], dtype=float).reshape(-1, 2)
        vel = np.array([tuple(self.bodies[i].velocity) for i in ids], dtype=float).reshape(-1, 2)
        return ids, pos, vel

    def scan(self, i: int) -> list[float]:
        """Free distance along each world-frame ray from agent i (other agents included)."""
        body = self.bodies[i]
        px, py = body.position
        rng = self.cfg.scan_range
        filt = self.shapes[i].filter
        out = []
        for dx, dy in self._ray_dirs:
            hit = self.space.segment_query_first((px, py), (px + dx * rng, py + dy * rng), 0.0, filt)
            out.append(rng if hit is None else max(0.0, hit.alpha * rng - self.cfg.radius))
        return out
