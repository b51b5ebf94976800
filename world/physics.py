"""The arena in pymunk: walls, static obstacles, agents as discs with mass and linear drag.

Agents command a desired velocity; the world's motor model turns it into a force with an
acceleration limit and a speed limit (agents cannot teleport or turn on a dime). Each agent
has its own ``Body`` (radius, mass, limits: a team may mix small fast scouts and big slow
lifters); the PhysicsConfig's is the default. Collisions are counted from pymunk contact
begins, per pair of shapes.

Per-body work is done on arrays: bodies are read and written with ``pymunk.batch`` and the
motor model is evaluated in numpy, with the same floating-point operations as the per-body
loop (``step_per_body``, ``state_per_body``, kept as the reference the tests and
bench/world_tick.py compare against). Scans of every agent come from ``world.model.scan``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as batch

from world.config import PhysicsConfig, Scenario
from world.model.contact import (E_AGENT, E_STATIC, FRICTION, SOLVER_ITERATIONS, SPEED_CAP,
                                 WALL_RADIUS)
from world.model.scan import Geometry, scan_all

AGENT, OBSTACLE = 1, 2
_ID = batch.BodyFields.BODY_ID
_POS = batch.BodyFields.POSITION
_VEL = batch.BodyFields.VELOCITY
_FORCE = batch.BodyFields.FORCE
_POS_VEL = _POS | _VEL
_VEL_FORCE = _VEL | _FORCE
# what each read asks pymunk for (with the body ids) and its record width
_READS = {f: (_ID | f, batch.get_body_layout(f).float_stride)
          for f in (_POS, _VEL, _POS_VEL, _VEL_FORCE)}
ARRAY_STEP_MIN = 32     # bodies: below this the per-body loop is the cheaper way (measured)


def over(x: np.ndarray, y: np.ndarray, limit) -> np.ndarray:
    """``math.hypot(x, y) > limit`` elementwise, exactly: numpy's hypot can differ from
    math.hypot in the last bit, so values within 1e-9 of the limit are decided by math.hypot.
    ``limit`` is one float or an array of one per element."""
    q = x * x + y * y
    lim2 = limit * limit
    out = q > lim2 * (1 + 1e-9)
    unsure = np.nonzero(~out & (q >= lim2 * (1 - 1e-9)))[0]
    one = np.ndim(limit) == 0
    for k in unsure:
        out[k] = math.hypot(float(x[k]), float(y[k])) > (limit if one else float(limit[k]))
    return out


@dataclass(frozen=True)
class Body:
    """What one agent's body is: its disc, mass and motor limits (a team may mix kinds)."""
    radius: float       # m
    mass: float         # kg
    speed_max: float    # m/s
    accel_max: float    # m/s^2

    @classmethod
    def of(cls, phys: PhysicsConfig) -> Body:
        """The single-class body every agent had before bodies were per agent."""
        return cls(float(phys.radius), float(phys.mass), float(phys.speed_max),
                   float(phys.accel_max))


class Arena:
    def __init__(self, scenario: Scenario, phys: PhysicsConfig):
        self.sc = scenario
        self.cfg = phys
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.iterations = SOLVER_ITERATIONS
        self.bodies: dict[int, pymunk.Body] = {}
        self.shapes: dict[int, pymunk.Circle] = {}
        self.collisions = {"agent_agent": 0, "agent_obstacle": 0}
        self._commands: dict[int, tuple[float, float]] = {}
        w, h = scenario.arena
        static = self.space.static_body
        corners = [(0, 0), (w, 0), (w, h), (0, h)]
        self.walls = []
        for a, b in zip(corners, corners[1:] + corners[:1]):
            seg = pymunk.Segment(static, a, b, WALL_RADIUS)
            seg.collision_type = OBSTACLE
            seg.elasticity = E_STATIC
            self.walls.append(seg)
        self.space.add(*self.walls)
        for poly in scenario.obstacles:
            shape = pymunk.Poly(static, [tuple(p) for p in poly])
            shape.collision_type = OBSTACLE
            shape.elasticity = E_STATIC
            self.space.add(shape)
        self.space.on_collision(AGENT, AGENT, begin=self._on_agent_agent)
        self.space.on_collision(AGENT, OBSTACLE, begin=self._on_agent_obstacle)
        self._ray_dirs = [(math.cos(2 * math.pi * k / phys.scan_rays),
                           math.sin(2 * math.pi * k / phys.scan_rays))
                          for k in range(phys.scan_rays)]
        self._ray_arr = np.array(self._ray_dirs, dtype=float).reshape(-1, 2)
        self.geometry = Geometry(
            [(tuple(w.a), tuple(w.b), tuple(w.normal), w.radius) for w in self.walls],
            [[tuple(v) for v in shape.get_vertices()] for shape in self.space.shapes
             if isinstance(shape, pymunk.Poly)])
        self._buf = batch.Buffer()               # reads (pymunk grows it)
        self._wbuf = batch.Buffer()              # writes (points at our array; never grown)
        self._agent_of: dict[int, int] = {}      # pymunk body id -> agent id
        self._order_bid = np.zeros(0, dtype=np.uintp)
        self._rows = np.zeros(0, dtype=np.intp)  # rows of agent bodies in batch records
        self._order: list[int] = []              # agent ids in pymunk's body order
        self._sorted = np.zeros(0, dtype=np.intp)  # that order -> ids sorted
        self._ids: list[int] = []                # agent ids sorted
        self.default_body = Body.of(phys)
        self._body: dict[int, Body] = {}         # per agent id, kept across remove/re-add
        self._per_row = None                     # per-row body arrays (``_rows_body``)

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
                        box: tuple[float, float, float, float] | None = None,
                        taken=()) -> list[tuple[float, float]]:
        """n free spots in the spawn region (or ``box``), at least 4 radii apart from each
        other and from ``taken`` (seeded)."""
        x0, y0, x1, y1 = box or self.sc.spawn
        r = self.cfg.radius
        out: list[tuple[float, float]] = []
        for _ in range(200000):
            if len(out) == n:
                break
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if not self.free_at(x, y, 2 * r):
                continue
            if all((x - a) ** 2 + (y - b) ** 2 >= (4 * r) ** 2 for a, b in (*out, *taken)):
                out.append((float(x), float(y)))
        if len(out) < n:
            raise SystemExit(f"{self.sc.name}: cannot place {n} agents {4 * r:g} m apart in "
                             f"the region {tuple(box or self.sc.spawn)} (placed {len(out)})")
        return out

    def add_agent(self, i: int, pos: tuple[float, float], body: Body | None = None) -> None:
        """Agent i's disc at ``pos``. ``body`` None: the Body i had before (a respawn keeps
        its kind), else the default of the PhysicsConfig."""
        kind = body if body is not None else self._body.get(i, self.default_body)
        self._body[i] = kind
        self._per_row = None
        body = pymunk.Body(kind.mass, float("inf"))
        body.position = pos
        shape = pymunk.Circle(body, kind.radius)
        shape.collision_type = AGENT
        shape.elasticity = E_AGENT
        shape.friction = FRICTION
        shape.filter = pymunk.ShapeFilter(group=i + 1)
        self.space.add(body, shape)
        self.bodies[i] = body
        self.shapes[i] = shape
        self._agent_of[body.id] = i

    def remove_agent(self, i: int) -> None:
        body = self.bodies.pop(i, None)
        shape = self.shapes.pop(i, None)
        self._commands.pop(i, None)
        self._per_row = None                     # (its Body stays: a re-add keeps it)
        if body is not None:
            self._agent_of.pop(body.id, None)
            self.space.remove(body, shape)

    def command(self, i: int, vx: float, vy: float) -> None:
        self._commands[i] = (vx, vy)

    def body_of(self, i: int) -> Body:
        """Agent i's Body (the default for an id never added)."""
        return self._body.get(i, self.default_body)

    def radii(self, ids) -> np.ndarray:
        """Disc radius of each agent in ``ids``, in that order."""
        return np.array([self.body_of(i).radius for i in ids], dtype=float)

    def _rows_body(self):
        """(mass, speed_max, accel_max, radius) per row of ``self._order``, and the one
        radius all share (None if they differ): cached, rebuilt after bodies were added or
        removed (call after a read has refreshed the order)."""
        if self._per_row is None:
            kinds = [self.body_of(i) for i in self._order]
            cols = [np.array([getattr(b, f) for b in kinds], dtype=float)
                    for f in ("mass", "speed_max", "accel_max", "radius")]
            radii = {b.radius for b in kinds}
            self._per_row = (*cols, radii.pop() if len(radii) == 1 else None)
        return self._per_row

    def _read(self, fields) -> np.ndarray:
        """Float records of ``fields``, one row per agent body in pymunk's body order (the
        order ``self._order`` names; refreshed when bodies were added or removed)."""
        return self._read_all(fields)[self._rows]

    def _read_all(self, fields) -> np.ndarray:
        """Records of every body pymunk iterates (the static body too, where it has shapes)."""
        flags, width = _READS[fields]
        buf = self._buf
        buf.clear()
        batch.get_space_bodies(self.space, flags, buf)
        bid = np.frombuffer(buf.int_buf(), dtype=np.uintp)
        if not np.array_equal(bid, self._order_bid):
            self._order_bid = bid.copy()
            rows = [k for k, b in enumerate(bid.tolist()) if b in self._agent_of]
            self._rows = np.array(rows, dtype=np.intp)
            self._order = [self._agent_of[int(bid[k])] for k in rows]
            self._sorted = np.argsort(np.array(self._order, dtype=np.int64), kind="stable")
            self._ids = sorted(self._order)
            self._per_row = None
        if not len(bid):
            return np.zeros((0, width))
        return np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(len(bid), width).copy()

    def step(self, dt: float) -> None:
        """One physics step: motor forces from the latest commands, drag, integrate."""
        if len(self.bodies) < ARRAY_STEP_MIN:
            self.step_per_body(dt)
        else:
            self.step_arrays(dt)

    def step_arrays(self, dt: float) -> None:
        """``step`` on arrays: the same numbers as ``step_per_body``."""
        c = self.cfg
        rec = self._read_all(_VEL_FORCE)            # rows: [vx, vy, fx, fy]
        rows = self._rows
        n = len(rows)
        mass, vmax, amax, _, _ = self._rows_body()
        if n:
            vx, vy = rec[rows, 0], rec[rows, 1]
            cmd = np.fromiter(itertools.chain.from_iterable(
                map(self._commands.get, self._order, itertools.repeat((0.0, 0.0)))),
                dtype=float, count=2 * n).reshape(n, 2)
            dx, dy = cmd[:, 0].copy(), cmd[:, 1].copy()
            for k in np.nonzero(over(dx, dy, vmax))[0]:
                s = math.hypot(dx[k], dy[k])
                dx[k], dy[k] = dx[k] * vmax[k] / s, dy[k] * vmax[k] / s
            ax, ay = (dx - vx) / c.tau, (dy - vy) / c.tau
            for k in np.nonzero(over(ax, ay, amax))[0]:
                a = math.hypot(ax[k], ay[k])
                ax[k], ay[k] = ax[k] * amax[k] / a, ay[k] * amax[k] / a
            # motor: acceleration-limited tracking plus drag feed-forward at the desired
            # velocity; the linear drag itself acts on the real velocity
            force = rec[:, 2:4].copy()                 # other bodies keep theirs
            force[rows, 0] = mass * ax + c.drag * (dx - vx)
            force[rows, 1] = mass * ay + c.drag * (dy - vy)
            self._wbuf.set_float_buf(np.ascontiguousarray(force))
            batch.set_space_bodies(self.space, _FORCE, self._wbuf)
        self.space.step(dt)
        if n:
            vel = self._read(_VEL)
            for k in np.nonzero(over(vel[:, 0], vel[:, 1], vmax * SPEED_CAP))[0]:
                vx, vy = float(vel[k, 0]), float(vel[k, 1])
                s = math.hypot(vx, vy)
                v = float(vmax[k])
                self.bodies[self._order[k]].velocity = (vx * v * SPEED_CAP / s, vy * v * SPEED_CAP / s)

    def step_per_body(self, dt: float) -> None:
        """The per-body reference of ``step`` (a Python loop over pymunk bodies)."""
        c = self.cfg
        for i, body in self.bodies.items():
            b = self._body[i]
            vx, vy = body.velocity
            dx, dy = self._commands.get(i, (0.0, 0.0))
            s = math.hypot(dx, dy)
            if s > b.speed_max:
                dx, dy = dx * b.speed_max / s, dy * b.speed_max / s
            ax, ay = (dx - vx) / c.tau, (dy - vy) / c.tau
            a = math.hypot(ax, ay)
            if a > b.accel_max:
                ax, ay = ax * b.accel_max / a, ay * b.accel_max / a
            # motor: acceleration-limited tracking plus drag feed-forward at the desired
            # velocity; the linear drag itself acts on the real velocity
            body.force = (b.mass * ax + c.drag * (dx - vx), b.mass * ay + c.drag * (dy - vy))
        self.space.step(dt)
        for i, body in self.bodies.items():
            v = self._body[i].speed_max
            vx, vy = body.velocity
            s = math.hypot(vx, vy)
            if s > v * SPEED_CAP:
                body.velocity = (vx * v * SPEED_CAP / s, vy * v * SPEED_CAP / s)

    # -- truth and sensors --------------------------------------------------------------
    def state(self) -> tuple[list[int], np.ndarray, np.ndarray]:
        """(ids, positions (n,2), velocities (n,2)) of every body, ids sorted."""
        rec = self._read(_POS_VEL)[self._sorted]
        return list(self._ids), rec[:, 0:2].reshape(-1, 2), rec[:, 2:4].reshape(-1, 2)

    def positions(self) -> tuple[list[int], np.ndarray]:
        """(ids sorted, positions (n,2)): what the collision judge reads after each step."""
        rec = self._read(_POS)[self._sorted]
        return list(self._ids), rec.reshape(-1, 2)

    def state_per_body(self) -> tuple[list[int], np.ndarray, np.ndarray]:
        """The per-body reference of ``state``."""
        ids = sorted(self.bodies)
        pos = np.array([tuple(self.bodies[i].position) for i in ids], dtype=float).reshape(-1, 2)
        vel = np.array([tuple(self.bodies[i].velocity) for i in ids], dtype=float).reshape(-1, 2)
        return ids, pos, vel

    def scan_all(self, who=None) -> tuple[list[int], np.ndarray]:
        """(ids sorted, free distances (n x rays)): ``scan`` of every agent at once; with
        ``who`` (indices into those ids) the rows of only those agents, in that order."""
        ids, pos = self.positions()
        *_, radius, one = self._rows_body()
        radius = one if one is not None else radius[self._sorted]   # the float path if one
        return ids, scan_all(pos, self._ray_arr, self.cfg.scan_range, radius, self.geometry,
                             who=who)

    def scan(self, i: int) -> list[float]:
        """Free distance along each world-frame ray from agent i (other agents included): one
        pymunk segment query per ray (``scan_all`` does every agent at once)."""
        body = self.bodies[i]
        px, py = body.position
        rng = self.cfg.scan_range
        filt = self.shapes[i].filter
        own = self.body_of(i).radius
        out = []
        for dx, dy in self._ray_dirs:
            hit = self.space.segment_query_first((px, py), (px + dx * rng, py + dy * rng), 0.0, filt)
            out.append(rng if hit is None else max(0.0, hit.alpha * rng - own))
        return out
