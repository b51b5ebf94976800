"""The twin: the world's models batched over E envs x N agents, for training.

Why: the real mesh (world + agent processes + Zenoh) runs at real time, a few hundred
agent-steps per second; training needs millions. The twin reproduces what the mesh does to an
agent, from the same scenario file, the same typed parameters (``world.config``,
``world.params.TaskParams``, the class roster ``world.classes``) and the same model functions:

- its own batched integrator (the one model of the world written here): 100 Hz steps, the
  motor model (desired velocity clamped to each body's ``speed_max``, tracked with time
  constant ``tau`` under its ``accel_max``, drag feed-forward at the desired velocity, drag
  on the real one), pymunk's integration order (position from the old velocity, then the
  velocity), the speed cap; walls are pymunk's segments, obstacles the convex polygons;
  contacts are resolved (push-out plus a normal impulse, by mass) and counted as events per
  pair, like the judge (``world/judge.py``); bodies, constants and elasticities from the
  roster and ``world/model/contact.py``; checked against pymunk by tests/test_learn_twin.py;
- everything else is the world's own code, compiled with numba (learn/jit.py): the range scan
  (``world.model.scan.scan_envs``, Chipmunk's arithmetic, each disc at its own radius), the
  radio (``world.model.radio.route_link``: each sender's own range, loss
  ``base + edge (d / range)^2``, delay + jitter, the counter-based draws keyed by the env's
  run seed, sender, per-agent heartbeat sequence number and receiver, so an env with seed s
  hears what ``python -m world --seed s`` hears from the same states), the task sensor and
  the service judge (``mesh.tasks.sense_envs`` / ``judge_envs``: capabilities, arrivals and
  deadlines), and each episode's starts and tasks (``learn.layout.WorldDraws``: the world's
  layout and ``world.model.placement.run_tasks`` for the env's seed);
- the radio's timing as ticks: delays rounded down to ticks, asynchronous tick phases
  (message age), the neighbour table's 0.6 s expiry: what each agent's neighbour table holds
  of its teammates' heartbeats (their fixes and velocities, and how old they are).

``Twin`` is this world model stepped with velocity commands: what tests/test_model_parity.py
checks against the world core event by event and tests/test_learn_twin.py against pymunk,
and what ``python -m learn bench`` measures. The learned dispatcher's twin
(``learn/dispatch_twin.py``) builds on the same kernels and ``TwinSpec``.

Domain randomization (``learn/dr.py``) gives each env its own mass, drag, motor lag,
actuation delay, sensor noise, radio range / loss / delay / jitter and force kicks.
The hot loops are numba kernels over envs (``prange``). Fault effects of the radio
(partitions, burst loss) are the world's only: the twin has none.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from learn.jit import compiled, kernel
from learn.layout import WorldDraws
from mesh.geometry import ccw, orient, segment_closest
from mesh.params import parse
from mesh.tasks import can_service, judge_envs, sense_envs, task_open
from world.classes import roster_for
from world.config import PhysicsConfig, RadioConfig, Scenario
from world.model.contact import E_AGENT, E_STATIC, RELEASE, SPEED_CAP, WALL_RADIUS
from world.model.placement import arrival_horizon, static_count
from world.model.radio import radio_key, route_link
from world.model.scan import scan_envs
from world.params import TaskParams

NEIGHBOUR_TIMEOUT = 0.6  # s (agent/node.py AgentConfig.neighbour_timeout)
MAX_LAG = 8            # ring slots of the radio (delays up to MAX_LAG - 2 ticks)


def arrival_slots(tp: TaskParams, horizon: float) -> int:
    """Task slots kept for arrivals: the Poisson count's mean + 4 sd (an env whose seed
    draws more loses the latest ones: the twin's only departure from the world's tasks)."""
    mean = tp.arrival_rate * min(arrival_horizon(tp, horizon), horizon)
    return int(math.ceil(mean + 4.0 * math.sqrt(mean) + 1.0)) if mean > 0 else 0


@dataclass
class TwinSpec:
    """Everything fixed across a twin's envs: geometry, nominal physics, rates, task rules,
    the team (per agent: body, task sensor, radio range).

    Built from the world's own config objects and typed parameters (``from_scenario``) so
    the two cannot drift."""
    arena: tuple[float, float]
    spawn: tuple[float, float, float, float]
    obstacles: list
    n_agents: int = 12
    n_tasks: int = 12                  # task slots: the static tasks and room for arrivals
    rate: float = 20.0                 # Hz, control / sensor rate
    horizon: float = 60.0              # s, episode length
    speed: float = 1.0                 # m/s, the scenario's cruise speed
    tasks: TaskParams = field(default_factory=TaskParams)
    phys: PhysicsConfig = field(default_factory=PhysicsConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    scenario: Scenario | None = None   # where each episode's starts and tasks come from
    roster: object = None              # world.classes.Roster (None: one class of phys)

    @classmethod
    def from_scenario(cls, scenario: str | Scenario, n_agents: int = 12, rate: float = 20.0,
                      phys: PhysicsConfig | None = None, radio: RadioConfig | None = None,
                      horizon: float | None = None) -> "TwinSpec":
        sc = Scenario.load(scenario) if isinstance(scenario, str) else scenario
        tp = parse(TaskParams, sc.params, f"{sc.name}: [params] ")
        phys = phys or PhysicsConfig()
        horizon = float(horizon or sc.duration or 60.0)
        n_tasks = static_count(tp, n_agents) + arrival_slots(tp, horizon)
        return cls(arena=tuple(sc.arena), spawn=tuple(sc.spawn), obstacles=sc.obstacles,
                   n_agents=n_agents, n_tasks=n_tasks, rate=rate, horizon=horizon,
                   speed=sc.speed, tasks=tp, phys=phys,
                   radio=radio or RadioConfig(range=sc.radio_range), scenario=sc,
                   roster=roster_for(sc, phys, n_agents))

    @property
    def task_sense_r(self) -> float:
        return self.tasks.task_sense_r

    @property
    def task_service(self) -> float:
        return self.tasks.task_service

    @property
    def service_tol(self) -> float:
        return self.tasks.service_tol

    @property
    def n_sub(self) -> int:
        return max(1, int(round(self.phys.hz / self.rate)))

    @property
    def period(self) -> float:
        return self.n_sub / self.phys.hz

    @property
    def ticks(self) -> int:
        return int(round(self.horizon / self.period))

    def world_scenario(self) -> Scenario:
        """The scenario (one built from the geometry and ``tasks`` when the spec was made by
        hand: ``n_tasks`` tasks anywhere unless ``tasks`` places some)."""
        if self.scenario is not None:
            return self.scenario
        params = dataclasses.asdict(self.tasks)
        if not static_count(self.tasks, self.n_agents):
            params.update(tasks=self.n_tasks, tasks_anywhere=True)
        return Scenario(name="twin", arena=tuple(self.arena), spawn=tuple(self.spawn),
                        obstacles=self.obstacles, speed=self.speed, radio_range=self.radio.range,
                        mode="dispatch", duration=self.horizon, params=params)

    def team(self):
        """The roster (who has which class), the scenario's own or one class of ``phys``."""
        return self.roster or roster_for(self.world_scenario(), self.phys, self.n_agents)

    def bodies(self) -> np.ndarray:
        """(N, 4): each agent's radius, mass, speed_max, accel_max (its class's)."""
        ro = self.team()
        return np.array([[c.radius, c.mass, c.max_speed, c.accel]
                         for c in (ro.of(i) for i in range(self.n_agents))], dtype=float)

    def sensor_radii(self) -> np.ndarray:
        """(N,): each agent's task sensor radius (its class's, else ``task_sense_r``)."""
        ro = self.team()
        return np.array([ro.of(i).task_sense_r if ro.declared else self.tasks.task_sense_r
                         for i in range(self.n_agents)], dtype=float)

    def radio_ranges(self) -> np.ndarray:
        """(N,): how far each agent's broadcasts reach: ``RadioConfig.ranges``, else its
        class's, else the radio's range (as ``WorldCore`` fills them in)."""
        r = list(self.radio.ranges) or self.team().radio_ranges()
        return np.array(r if r else [self.radio.range] * self.n_agents, dtype=float)


# per-env parameter columns (DR draws one value per env for each)
PARAMS = ("mass", "drag", "tau", "act_lag", "gps_sigma", "vel_sigma", "radio_range",
          "base_loss", "edge_loss", "delay_ms", "jitter_ms", "kick", "die_p")
P = {k: i for i, k in enumerate(PARAMS)}


def nominal_params(spec: TwinSpec) -> np.ndarray:
    """The world's own values (no randomization), one row. ``mass`` and ``radio_range`` are
    those of the default body and radio: each agent's own is scaled by the env's ratio."""
    ph, r = spec.phys, spec.radio
    return np.array([ph.mass, ph.drag, ph.tau, 0.0, ph.gps_sigma, ph.vel_sigma, r.range,
                     r.base_loss, r.edge_loss, r.delay_ms, r.jitter_ms, 0.0, 0.0])


def episode_params(rng, n: int, spec: TwinSpec, dr=None, fixed=None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` episodes' parameter rows (the fixed row, a DR draw, or the world's own values)
    and their actuation lag in whole control ticks; one place for every twin's reset."""
    if fixed is not None:
        prm = np.array(np.broadcast_to(fixed, (n, len(PARAMS))))
    elif dr is not None:
        prm = dr.sample(rng, n, spec)
    else:
        prm = np.broadcast_to(nominal_params(spec), (n, len(PARAMS)))
    lag = np.clip(np.round(prm[:, P["act_lag"]] / 1000.0 / spec.period), 0, 3)
    return prm, lag.astype(np.int64)


def episode_deaths(rng, prm: np.ndarray, n_agents: int, ticks: int) -> np.ndarray:
    """Per episode and agent, the tick at which it dies (-1: it lives): a death with the
    episode's ``die_p``, at a uniform tick."""
    die = rng.random((len(prm), n_agents)) < prm[:, P["die_p"]][:, None]
    when = rng.integers(1, ticks, size=(len(prm), n_agents))
    return np.where(die, when, -1)


def _edges(obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Polygon edges for the integrator's contacts: (K + P, 4) rows x0, y0, x1, y1 of every
    edge (CCW polygons), then one row (cx, cy, bounding radius, 0) per polygon; and (P + 1,)
    offsets of each polygon's first edge."""
    rows, circles, off = [], [], [0]
    for poly in obstacles:
        P_ = ccw(poly)
        for a in range(len(P_)):
            b = (a + 1) % len(P_)
            rows.append([P_[a, 0], P_[a, 1], P_[b, 0], P_[b, 1]])
        c = P_.mean(axis=0)
        circles.append([c[0], c[1], float(np.max(np.hypot(*(P_ - c).T))), 0.0])
        off.append(len(rows))
    return (np.array(rows + circles, dtype=np.float64).reshape(-1, 4),
            np.array(off, dtype=np.int64))


# ------------------------------------------------------------------------------- kernels
@kernel(inline="always")
def _poly_push(px, py, r, edges, owner, k):
    """(overlap depth, normal x, normal y) of a disc (px, py, r) against convex polygon k
    (edges CCW; ``owner`` holds each polygon's first edge); depth <= 0: apart by -depth.
    The caller tests the polygon's bounding circle first (``edges``' last rows)."""
    inside = True
    best = 1e18
    bx = by = 0.0
    for q in range(owner[k], owner[k + 1]):
        x0, y0, x1, y1 = edges[q, 0], edges[q, 1], edges[q, 2], edges[q, 3]
        cx, cy = segment_closest(px, py, x0, y0, x1, y1)
        d2 = (px - cx) ** 2 + (py - cy) ** 2
        if d2 < best:
            best = d2
            bx, by = cx, cy
        if orient(x0, y0, x1, y1, px, py) < 0.0:       # right of a CCW edge: outside
            inside = False
    d = math.sqrt(best)
    if inside:
        if d < 1e-12:
            return r, 1.0, 0.0
        return r + d, (bx - px) / d, (by - py) / d
    if d < 1e-12:
        return r, 1.0, 0.0
    return r - d, (px - bx) / d, (py - by) / d


@kernel(inline="always")
def _static_contact(e, i, k, depth, nx, ny, e_ao, pos, vel, contact_ao, ev_ao, hit_i):
    """Agent i against static body k (wall or obstacle) at penetration ``depth`` along the
    outward normal (nx, ny): push out, reflect the inbound velocity, count a new contact."""
    if depth > 0.0:
        if not contact_ao[e, i, k]:
            contact_ao[e, i, k] = True
            ev_ao[e] += 1
            hit_i[e, i] += 1
        pos[e, i, 0] += nx * depth
        pos[e, i, 1] += ny * depth
        vn = vel[e, i, 0] * nx + vel[e, i, 1] * ny
        if vn < 0.0:
            vel[e, i, 0] -= (1.0 + e_ao) * vn * nx
            vel[e, i, 1] -= (1.0 + e_ao) * vn * ny
    elif depth < -RELEASE:
        contact_ao[e, i, k] = False


@kernel()
def _physics_env(e, pos, vel, cmd_q, lagk, alive, prm, body, mass_ref, drag_nom, W, H, edges,
                 owner, n_poly, dt, n_sub, kick, contact_aa, contact_ao, ev_aa, ev_ao, hit_i):
    N = pos.shape[1]
    m_scale = prm[e, 0] / mass_ref           # the env's mass factor, on every body
    d_true = prm[e, 1]
    tau = prm[e, 2]
    e_aa = E_AGENT * E_AGENT
    e_ao = E_AGENT * E_STATIC
    for s in range(n_sub):
        # positions from the old velocities (pymunk integrates positions first)
        for i in range(N):
            if not alive[e, i]:
                continue
            speed_max, accel_max = body[i, 2], body[i, 3]
            vx, vy = vel[e, i, 0], vel[e, i, 1]
            dx, dy = cmd_q[lagk, e, i, 0], cmd_q[lagk, e, i, 1]
            sp = math.sqrt(dx * dx + dy * dy)
            if sp > speed_max:
                dx, dy = dx * speed_max / sp, dy * speed_max / sp
            ax, ay = (dx - vx) / tau, (dy - vy) / tau
            a = math.sqrt(ax * ax + ay * ay)
            if a > accel_max:
                ax, ay = ax * accel_max / a, ay * accel_max / a
            # the motor computes its force from the nominal mass and drag (its model of the
            # drone); the body answers with its true mass and drag
            fx = body[i, 1] * ax + drag_nom * dx - d_true * vx + kick[e, i, 0]
            fy = body[i, 1] * ay + drag_nom * dy - d_true * vy + kick[e, i, 1]
            m_true = body[i, 1] * m_scale
            pos[e, i, 0] += vx * dt
            pos[e, i, 1] += vy * dt
            vel[e, i, 0] = vx + fx / m_true * dt
            vel[e, i, 1] = vy + fy / m_true * dt
        # contacts: agent-agent (push-out and impulse shared by mass)
        for i in range(N):
            if not alive[e, i]:
                continue
            for j in range(i + 1, N):
                if not alive[e, j]:
                    continue
                rx = pos[e, j, 0] - pos[e, i, 0]
                ry = pos[e, j, 1] - pos[e, i, 1]
                far = body[i, 0] + body[j, 0] + RELEASE
                if rx * rx + ry * ry > far * far:      # apart by more than RELEASE
                    contact_aa[e, i, j] = False
                    continue
                d = math.sqrt(rx * rx + ry * ry)
                gap = d - (body[i, 0] + body[j, 0])
                if gap < 0.0:
                    if not contact_aa[e, i, j]:
                        contact_aa[e, i, j] = True
                        ev_aa[e] += 1
                        hit_i[e, i] += 1
                        hit_i[e, j] += 1
                    if d < 1e-9:
                        nx, ny = 1.0, 0.0
                    else:
                        nx, ny = rx / d, ry / d
                    mi, mj = body[i, 1], body[j, 1]
                    wi, wj = mj / (mi + mj), mi / (mi + mj)       # 0.5 each for equal masses
                    pos[e, i, 0] += nx * gap * wi
                    pos[e, i, 1] += ny * gap * wi
                    pos[e, j, 0] -= nx * gap * wj
                    pos[e, j, 1] -= ny * gap * wj
                    vn = (vel[e, j, 0] - vel[e, i, 0]) * nx + (vel[e, j, 1] - vel[e, i, 1]) * ny
                    if vn < 0.0:
                        jn = -(1.0 + e_aa) * vn
                        vel[e, i, 0] -= jn * wi * nx
                        vel[e, i, 1] -= jn * wi * ny
                        vel[e, j, 0] += jn * wj * nx
                        vel[e, j, 1] += jn * wj * ny
                elif gap > RELEASE:
                    contact_aa[e, i, j] = False
        # contacts: walls (obstacles 0..3) and polygons (4..)
        for i in range(N):
            if not alive[e, i]:
                continue
            lo = WALL_RADIUS + body[i, 0]
            for w in range(4):
                if w == 0:
                    depth, nx, ny = lo - pos[e, i, 1], 0.0, 1.0
                elif w == 1:
                    depth, nx, ny = pos[e, i, 1] - (H - lo), 0.0, -1.0
                elif w == 2:
                    depth, nx, ny = lo - pos[e, i, 0], 1.0, 0.0
                else:
                    depth, nx, ny = pos[e, i, 0] - (W - lo), -1.0, 0.0
                if depth < -RELEASE:                  # clear of this wall (the common case)
                    contact_ao[e, i, w] = False
                elif depth > 0.0:
                    _static_contact(e, i, w, depth, nx, ny, e_ao, pos, vel, contact_ao, ev_ao,
                                    hit_i)
            for k in range(n_poly):
                c = edges.shape[0] - n_poly + k       # polygon k's bounding circle
                gx, gy = pos[e, i, 0] - edges[c, 0], pos[e, i, 1] - edges[c, 1]
                clear = edges[c, 2] + body[i, 0] + 2.0 * RELEASE
                if gx * gx + gy * gy > clear * clear:  # apart by 2 RELEASE or more
                    contact_ao[e, i, 4 + k] = False
                    continue
                depth, nx, ny = _poly_push(pos[e, i, 0], pos[e, i, 1], body[i, 0], edges, owner,
                                           k)
                _static_contact(e, i, 4 + k, depth, nx, ny, e_ao, pos, vel, contact_ao, ev_ao,
                                hit_i)
        # the world's speed cap after each step
        for i in range(N):
            cap = body[i, 2] * SPEED_CAP
            vx, vy = vel[e, i, 0], vel[e, i, 1]
            sp = math.sqrt(vx * vx + vy * vy)
            if sp > cap:
                vel[e, i, 0] = vx * cap / sp
                vel[e, i, 1] = vy * cap / sp


@kernel(parallel=True)
def physics(pos, vel, cmd_q, lag, alive, prm, body, mass_ref, drag_nom, W, H, edges, owner,
            n_poly, dt, n_sub, kick, contact_aa, contact_ao, ev_aa, ev_ao, hit_i):
    """``n_sub`` physics steps of every env; ``cmd_q[lag[e]]`` is the command each env's
    motors see (actuation delay); ``body`` (N, 4) each agent's radius, mass, speed_max,
    accel_max."""
    for e in nb.prange(pos.shape[0]):
        _physics_env(e, pos, vel, cmd_q, lag[e], alive, prm, body, mass_ref, drag_nom, W, H,
                     edges, owner, n_poly, dt, n_sub, kick, contact_aa, contact_ao, ev_aa, ev_ao,
                     hit_i)


scan = kernel(parallel=True)(scan_envs)          # the world's scan (world/model/scan.py)
sense_tasks = kernel(parallel=True)(sense_envs)  # the world's task sensor (mesh/tasks.py)
judge_tasks = kernel(parallel=True)(judge_envs)  # the world's service judge (mesh/tasks.py)
link = compiled(route_link)                      # one radio link (world/model/radio.py)


@kernel(parallel=True)
def radio_deliver(k, alive, lagq, hb_tick, nb_tick, nb_heard, hb_pos, hb_vel, nb_pos, nb_vel,
                  timeout_ticks, prm, period):
    """Deliveries arriving at tick k: the newest packet of each sender whose scheduled lag
    has run out updates the receiver's neighbour table (the sender's fix and velocity);
    silent neighbours expire (``NeighbourTable.expire``). Only lags the env's delay and
    jitter can give are looked at (``radio_send`` schedules at most that; a reset clears
    an env's ring)."""
    E, N = alive.shape
    L = lagq.shape[0]
    for e in nb.prange(E):
        got = np.zeros((N, N), dtype=np.bool_)     # (receiver, sender) delivered this tick
        top = min(int((prm[e, 9] + max(prm[e, 10], 0.0)) / 1000.0 / period), L - 2)
        for lag in range(top + 1):                 # newest first: the first match wins
            s = (k - 1 - lag) % L
            for i in range(N):
                if hb_tick[s, e, i] != k - 1 - lag:
                    continue
                for j in range(N):
                    if j == i or got[j, i] or not alive[e, j] or lagq[s, e, i, j] != lag:
                        continue
                    got[j, i] = True
                    if hb_tick[s, e, i] > nb_tick[e, j, i]:
                        nb_tick[e, j, i] = hb_tick[s, e, i]
                        nb_heard[e, j, i] = k
                        nb_pos[e, j, i, 0] = hb_pos[s, e, i, 0]
                        nb_pos[e, j, i, 1] = hb_pos[s, e, i, 1]
                        nb_vel[e, j, i, 0] = hb_vel[s, e, i, 0]
                        nb_vel[e, j, i, 1] = hb_vel[s, e, i, 1]
        for j in range(N):
            if not alive[e, j]:
                continue
            for i in range(N):
                if i != j and nb_tick[e, j, i] >= 0 and k - nb_heard[e, j, i] > timeout_ticks:
                    nb_tick[e, j, i] = -1


@kernel(parallel=True)
def radio_send(k, alive, pos, prm, ranges, range_ref, period, rkey, seq, lagq, hb_tick):
    """This tick's broadcasts: every live agent sends its next heartbeat (``seq[e, i]`` + 1);
    each link is routed by the world's radio (``route_link``: the sender's own range scaled
    by the env's, loss, delay + jitter, the draws keyed by the env's ``rkey`` and the
    heartbeat's sequence number) and delivered 1 + floor(delay / period) ticks later."""
    E, N = alive.shape
    L = lagq.shape[0]
    s = k % L
    for e in nb.prange(E):
        scale = prm[e, 6] / range_ref
        base, edge = prm[e, 7], prm[e, 8]
        dms, jms = prm[e, 9], prm[e, 10]
        key = rkey[e]
        for i in range(N):
            hb_tick[s, e, i] = k if alive[e, i] else -10
            for j in range(N):
                lagq[s, e, i, j] = -1
            if not alive[e, i]:
                continue
            seq[e, i] += 1
            q = np.uint64(seq[e, i])
            reach = ranges[i] * scale
            reach2 = reach * reach * (1.0 + 1e-9)
            for j in range(N):
                if i == j or not alive[e, j]:
                    continue
                dx, dy = pos[e, i, 0] - pos[e, j, 0], pos[e, i, 1] - pos[e, j, 1]
                if dx * dx + dy * dy > reach2:         # out of reach by a margin: no link
                    continue
                d = np.hypot(dx, dy)
                ok, delay_ms = link(key, np.uint64(i), q, np.uint64(j), d, reach, base, edge,
                                    dms, jms)
                if ok:
                    lagq[s, e, i, j] = min(int(delay_ms / 1000.0 / period), L - 2)


# --------------------------------------------------------------------------------- twin
class Twin:
    """E envs x N agents of the world model: ``reset()`` then ``step(cmd)``.

    ``step`` takes velocity commands (E, N, 2) in m/s (what an agent publishes in ``Cmd``)
    and advances one control period: the radio carries this tick's heartbeats, the physics
    moves the bodies, the judge scores the tasks; then the neighbour tables take the
    deliveries due and the sensors read the new state (``fix``/``fix_v``, ``scan_out``,
    ``seen``; ``nb_pos``/``nb_vel``/``neighbour_ages``). Episodes end at the horizon or when
    every task is serviced (or expired, with none still to arrive); ``step`` resets those
    envs itself (the returned ``done`` says which did) when ``auto_reset`` is on. Each env
    episode is a world run of its own seed (``env_seed``): its starts, tasks and radio
    draws are that run's.
    """

    def __init__(self, spec: TwinSpec, n_envs: int, seed: int = 0, params: np.ndarray | None = None,
                 dr=None, auto_reset: bool = True):
        self.spec = spec
        self.E, self.N, self.M = n_envs, spec.n_agents, spec.n_tasks
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.dr = dr
        self.fixed_params = params
        self.auto_reset = auto_reset
        ph = spec.phys
        roster = spec.team()
        self.draws = WorldDraws(spec.world_scenario(), ph, spec.n_agents, roster)
        self.body = spec.bodies()                          # (N, 4) radius, mass, vmax, amax
        self.radius = np.ascontiguousarray(self.body[:, 0])
        self.sense_r = spec.sensor_radii()
        self.ranges = spec.radio_ranges()
        self._kits = [(roster.of(i).capabilities, roster.of(i).payload) if roster.declared
                      else (None, math.inf) for i in range(spec.n_agents)]
        self.edges, self.owner = _edges(spec.obstacles)
        self.n_poly = len(spec.obstacles)
        self.geometry = self.draws.arena.geometry.arrays()  # pymunk's shapes, for the scan
        self.dirs = self.draws.arena._ray_arr.copy()
        self.timeout_ticks = int(round(NEIGHBOUR_TIMEOUT / spec.period))
        E, N, M = self.E, self.N, self.M
        self.prm = np.tile(nominal_params(spec), (E, 1))
        self.pos = np.zeros((E, N, 2))
        self.vel = np.zeros((E, N, 2))
        self.cmd_q = np.zeros((4, E, N, 2))       # last 4 commands, [0] newest
        self.lag = np.zeros(E, dtype=np.int64)
        self.alive = np.ones((E, N), dtype=np.bool_)
        self.die_at = np.full((E, N), -1, dtype=np.int64)
        self.kick = np.zeros((E, N, 2))
        self.contact_aa = np.zeros((E, N, N), dtype=np.bool_)
        self.contact_ao = np.zeros((E, N, 4 + self.n_poly), dtype=np.bool_)
        self.ev_aa = np.zeros(E, dtype=np.int64)
        self.ev_ao = np.zeros(E, dtype=np.int64)
        # tasks per env: a slot is a task of the env's run (its place, arrival, deadline,
        # service time, who may do it) or empty (never arrives)
        self.task_xy = np.zeros((E, M, 2))
        self.task_arrive = np.full((E, M), np.inf)
        self.task_expire = np.full((E, M), np.inf)
        self.task_service = np.full((E, M), spec.tasks.task_service)
        self.task_able = np.ones((E, M, N), dtype=np.bool_)
        self.task_list: list[list] = [[] for _ in range(E)]   # the run's tasks (as placed)
        self.dwell = np.zeros((E, M, N))
        self.serviced_t = np.full((E, M), -1.0)
        self.serviced_by = np.full((E, M), -1, dtype=np.int64)
        self.violated = np.zeros((E, M, N), dtype=np.bool_)
        self.new_serviced = np.zeros(E, dtype=np.int64)
        self.serv_i = np.zeros((E, N), dtype=np.int64)      # services by each agent, this tick
        self.hit_i = np.zeros((E, N), dtype=np.int64)       # contact events of each agent
        self.seen = np.zeros((E, N, M), dtype=np.bool_)     # the task sensor's, this tick
        L = MAX_LAG
        self.env_seed = np.zeros(E, dtype=np.int64)         # the world run each env plays
        self.rkey = np.zeros(E, dtype=np.uint64)            # its radio key
        self.hb_seq = np.zeros((E, N), dtype=np.int64)      # each agent's heartbeat counter
        self.lagq = np.full((L, E, N, N), -1, dtype=np.int8)    # lag in ticks, -1 none
        self.hb_tick = np.full((L, E, N), -10, dtype=np.int64)
        self.hb_pos = np.zeros((L, E, N, 2))
        self.hb_vel = np.zeros((L, E, N, 2))
        self.nb_tick = np.full((E, N, N), -1, dtype=np.int64)
        self.nb_heard = np.zeros((E, N, N), dtype=np.int64)
        self.nb_pos = np.zeros((E, N, N, 2))
        self.nb_vel = np.zeros((E, N, N, 2))
        self.phase = np.zeros((E, N))             # tick phase of each agent, in periods
        self.fix = np.zeros((E, N, 2))
        self.fix_v = np.zeros((E, N, 2))
        self.scan_out = np.zeros((E, N, ph.scan_rays))
        self.k = np.zeros(E, dtype=np.int64)      # tick within the episode (per env)
        self.k0 = np.zeros(E, dtype=np.int64)     # tick the episode started at (stagger)
        self.kg = 0                               # global tick (radio ring position)
        self.episodes = 0
        self.finished: list[dict] = []            # per finished episode: its scores
        self.ended = np.zeros(E, dtype=np.bool_)  # without auto_reset: episode over

    # -- episodes
    def reset(self, envs=None) -> None:
        envs = np.arange(self.E) if envs is None else np.asarray(envs, dtype=np.int64)
        if not len(envs):
            return
        spec = self.spec
        self.prm[envs], self.lag[envs] = episode_params(self.rng, len(envs), spec, self.dr,
                                                        self.fixed_params)
        for e, s in zip(envs.tolist(), self.rng.integers(2**31 - 1, size=len(envs)).tolist()):
            self._draw(e, s)
        for a in (self.vel, self.kick):
            a[envs] = 0.0
        self.cmd_q[:, envs] = 0.0
        self.alive[envs] = True
        self.die_at[envs] = episode_deaths(self.rng, self.prm[envs], self.N, spec.ticks)
        self.contact_aa[envs] = False
        self.contact_ao[envs] = False
        self.ev_aa[envs] = 0
        self.ev_ao[envs] = 0
        self.hit_i[envs] = 0
        self.dwell[envs] = 0.0
        self.serviced_t[envs] = -1.0
        self.serviced_by[envs] = -1
        self.violated[envs] = False
        self.nb_tick[envs] = -1
        self.lagq[:, envs] = -1
        self.hb_tick[:, envs] = -10
        self.hb_seq[envs] = 0
        self.phase[envs] = self.rng.random((len(envs), self.N))
        self.k[envs] = 0
        self.k0[envs] = 0
        self.ended[envs] = False
        self._sense(deliver=False)

    def _draw(self, e: int, seed: int) -> None:
        """Env e plays the world run of ``seed``: its starts, its tasks, its radio key."""
        starts, ts = self.draws.draw(seed)
        self.pos[e] = starts
        self._set_tasks(e, ts.tasks, ts.arrive, ts.expire)
        self.env_seed[e] = seed
        self.rkey[e] = np.uint64(radio_key(seed))

    def _set_tasks(self, e: int, tasks, arrive, expire) -> None:
        m = min(len(tasks), self.M)               # arrivals beyond the slots are dropped
        self.task_list[e] = list(tasks[:m])
        self.task_xy[e] = 0.0
        self.task_arrive[e] = np.inf
        self.task_expire[e] = np.inf
        self.task_service[e] = self.spec.tasks.task_service
        self.task_able[e] = True
        for j, t in enumerate(tasks[:m]):
            self.task_xy[e, j] = t[0], t[1]
            self.task_service[e, j] = t[2]
            self.task_able[e, j] = [can_service(caps, pay, t) for caps, pay in self._kits]
        self.task_arrive[e, :m] = np.asarray(arrive, dtype=float)[:m]
        self.task_expire[e, :m] = np.asarray(expire, dtype=float)[:m]

    def set_seed(self, e: int, seed: int) -> None:
        """Make env e the world run of ``seed`` (call after reset): its starts, tasks and
        radio draws, e.g. a held-out seed of the evaluation."""
        self._draw(e, int(seed))
        self._placed(e)

    def _placed(self, e: int) -> None:
        """Env e was given a new layout: at rest, its sensors re-read."""
        self.vel[e] = 0.0
        self._sense(deliver=False)

    def stagger(self) -> None:
        """Start each env's first episode at a random tick (decorrelates the envs' episode
        ends; those first episodes are marked ``partial`` in ``finished``)."""
        self.k[:] = self.rng.integers(0, self.spec.ticks, self.E)
        self.k0[:] = self.k

    def set_layout(self, e: int, starts, tasks) -> None:
        """Put env e's agents at ``starts`` (N, 2) and static tasks at ``tasks`` (m, 2) of the
        scenario's service time; call after reset."""
        self.pos[e] = np.asarray(starts, dtype=float).reshape(self.N, 2)
        xy = np.asarray(tasks, dtype=float).reshape(-1, 2)
        svc = self.spec.tasks.task_service
        self._set_tasks(e, [(float(x), float(y), svc) for x, y in xy], np.zeros(len(xy)),
                        np.full(len(xy), np.inf))
        self._placed(e)

    # -- per tick
    def refresh(self) -> None:
        """Re-read the sensors after positions were set by hand (tests, layouts)."""
        self._sense(deliver=False)

    def now(self, ahead: int = 0) -> np.ndarray:
        """(E,): each env's run time (s) at its tick (+ ``ahead``), counted as the world
        counts it (physics steps x step length), so the two clocks agree to the bit."""
        return ((self.k + ahead) * self.spec.n_sub) * (1.0 / self.spec.phys.hz)

    def sense(self) -> None:
        """The world's sensors at the current state: every agent's scan (``scan_out``) and
        task sensor (``seen[e, i, m]``: open task m within agent i's sensor radius)."""
        ph = self.spec.phys
        scan(self.pos, self.alive, self.radius, ph.scan_range, self.dirs, *self.geometry,
             self.scan_out)
        sense_tasks(self.now(), self.alive, self.pos, self.task_xy, self.task_arrive,
                    self.task_expire, self.M, self.sense_r, self.seen)

    def _sense(self, deliver: bool = True) -> None:
        """Radio arrivals (``deliver``) and sensors at the current tick, before the agents
        decide. Re-running it within a tick (after a reset) only redraws the noise."""
        E, N = self.E, self.N
        if deliver:
            radio_deliver(self.kg, self.alive, self.lagq, self.hb_tick, self.nb_tick,
                          self.nb_heard, self.hb_pos, self.hb_vel, self.nb_pos, self.nb_vel,
                          self.timeout_ticks, self.prm, self.spec.period)
        noise = self.rng.standard_normal((E, N, 4), dtype=np.float32)
        self.fix = self.pos + noise[..., :2] * self.prm[:, None, P["gps_sigma"], None]
        self.fix_v = self.vel + noise[..., 2:] * self.prm[:, None, P["vel_sigma"], None]
        self.sense()

    def sensed(self, e: int, i: int) -> list[list]:
        """Agent i's task sensor reading of env e as the world sends it (``Obs.ext["tasks"]``:
        ``[id, x, y, service(, cap, weight)]``)."""
        return [[j, *(float(v) for v in t[:3]), *t[3:5]]
                for j, t in enumerate(self.task_list[e]) if self.seen[e, i, j]]

    def route(self) -> None:
        """Broadcast this tick's heartbeats through the world's radio (``radio_send``)."""
        radio_send(self.kg, self.alive, self.pos, self.prm, self.ranges, self.spec.radio.range,
                   self.spec.period, self.rkey, self.hb_seq, self.lagq, self.hb_tick)

    def judge(self, now: np.ndarray) -> None:
        """The world's service judge on the current truth at run times ``now`` (E,)."""
        judge_tasks(now, self.spec.period, self.alive, self.pos, self.task_xy, self.task_arrive,
                    self.task_expire, self.task_service, self.task_able, self.M,
                    self.spec.tasks.service_tol, self.dwell, self.serviced_t, self.serviced_by,
                    self.new_serviced, self.serv_i, self.violated)

    def neighbour_ages(self) -> tuple[np.ndarray, np.ndarray]:
        """What each agent's neighbour table holds: (E, N(recv), N(send)) ages (s) of the
        newest heartbeat it has from each teammate (the sender's tick phase counted, as the
        agent's clock sees it) and whether it holds one (a live receiver, not expired); the
        heartbeats' fixes and velocities are ``nb_pos`` / ``nb_vel``."""
        heard = (self.nb_tick >= 0) & self.alive[:, :, None]
        age = ((self.kg - self.nb_tick) - self.phase[:, None, :]) * self.spec.period
        return np.where(heard, np.maximum(age, 0.0), 0.0), heard

    def open_tasks(self) -> np.ndarray:
        """(E, M): tasks that exist now (arrived, not expired) and are not serviced."""
        return task_open(self.task_arrive, self.task_expire, self.now()[:, None]) \
            & (self.serviced_t < 0)

    def step(self, cmd: np.ndarray) -> dict:
        """Apply velocity commands (E, N, 2) for one control period. Returns per-env
        ``serviced`` (new this tick), ``hits_aa`` / ``hits_ao`` (new contact events),
        ``done`` (episode ended; reset when ``auto_reset``)."""
        spec, ph = self.spec, self.spec.phys
        E, N = self.E, self.N
        cmd = np.where(self.alive[..., None], np.asarray(cmd, dtype=np.float64), 0.0)
        # broadcast this tick's heartbeats (fix, velocity), schedule their deliveries
        s = self.kg % MAX_LAG
        self.hb_pos[s] = self.fix
        self.hb_vel[s] = self.fix_v
        self.route()
        # motors: the command queue (actuation delay), force kicks
        self.cmd_q = np.roll(self.cmd_q, 1, axis=0)
        self.cmd_q[0] = cmd
        ks = self.prm[:, P["kick"]]
        if np.any(ks > 0):
            self.kick = self.rng.standard_normal((E, N, 2)) * ks[:, None, None]
        ev0_aa, ev0_ao, hit0 = self.ev_aa.copy(), self.ev_ao.copy(), self.hit_i.copy()
        physics(self.pos, self.vel, self.cmd_q, self.lag, self.alive, self.prm, self.body,
                ph.mass, ph.drag, spec.arena[0], spec.arena[1], self.edges, self.owner,
                self.n_poly, 1.0 / ph.hz, spec.n_sub, self.kick, self.contact_aa,
                self.contact_ao, self.ev_aa, self.ev_ao, self.hit_i)
        self.judge(self.now(ahead=1))
        self.k += 1
        self.kg += 1
        dead = (self.die_at == self.k[:, None])
        if dead.any():
            self.alive &= ~dead
        now = self.now()[:, None]
        real = np.isfinite(self.task_arrive)
        settled = (self.serviced_t >= 0) | (self.task_expire <= now) | ~real
        all_done = settled.all(-1) & ((self.task_arrive <= now) | ~real).all(-1)
        done = all_done | (self.k >= spec.ticks)
        out = {"serviced": self.new_serviced.copy(), "serviced_by": self.serv_i.copy(),
               "hits_agent": self.hit_i - hit0, "hits_aa": self.ev_aa - ev0_aa,
               "hits_ao": self.ev_ao - ev0_ao, "done": done, "all_serviced": all_done}
        envs = np.nonzero(done & ~self.ended)[0]
        if not self.auto_reset:
            self.ended |= done
        for e in envs:
            st = self.serviced_t[e]
            arrived = real[e] & (self.task_arrive[e] <= now[e, 0])
            served = st[arrived] >= 0
            self.finished.append({"env": int(e), "seed": int(self.env_seed[e]),
                                  "partial": bool(self.k0[e] > 0),
                                  "completion": float(served.mean()) if arrived.any() else 1.0,
                                  "mean_time": float(st[st >= 0].mean()) if (st >= 0).any() else None,
                                  "time_all": float(self.k[e] * spec.period) if all_done[e] else None,
                                  "expired": int((arrived & (self.task_expire[e] <= now[e, 0])
                                                  & (st < 0)).sum()),
                                  "hits_aa": int(self.ev_aa[e]), "hits_ao": int(self.ev_ao[e]),
                                  "params": self.prm[e].tolist()})
        self.episodes += len(envs)
        if self.auto_reset and len(envs):
            self.reset(envs)
        self._sense()
        return out
