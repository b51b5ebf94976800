"""The twin: the world's physics, sensors, radio and tasks, batched over E envs x N agents.

Why: the real mesh (world + agent processes + Zenoh) runs at real time, a few hundred
agent-steps per second; training needs millions. The twin reproduces what the mesh does to an
agent, from the same scenario file and the same config dataclasses (``world.config``):

- physics (``world/physics.py``): 100 Hz steps, the motor model (desired velocity clamped to
  ``speed_max``, tracked with time constant ``tau`` under an ``accel_max`` limit, drag
  feed-forward at the desired velocity, drag on the real one), pymunk's integration order
  (position from the old velocity, then the velocity), the 1.05 x speed cap; walls are
  pymunk's 5 cm segments, obstacles the convex polygons; contacts are resolved (push-out plus
  a normal impulse) and counted as events per pair, like the judge (``world/judge.py``);
- sensors at the control rate: the pose fix with ``gps_sigma`` / ``vel_sigma`` noise, the 8
  world-frame rays (range 4 m, free distance minus the radius, walls / polygons / other
  discs), the task sensor (tasks within ``task_sense_r`` of the true position);
- the radio as masks: range, loss ``RadioConfig.loss_at(d)``, delay + jitter rounded to
  ticks, asynchronous tick phases (message age), the neighbour table's 0.6 s expiry;
- tasks (``world/tasks.py``): placed on free ground, serviced once an agent stayed within
  ``service_tol`` for ``task_service`` s (truth), and the agents' own beliefs, the same rules
  as ``agent/policy.py``: known tasks (own sensor + gossip), tasks believed done (own dwell
  + gossip) and visited coverage cells (own + gossip), OR-merged over the radio.

Domain randomization (``learn/dr.py``) gives each env its own mass, drag, motor lag,
actuation delay, sensor noise, radio range / loss / delay / jitter and force kicks.
The hot loops are numba kernels over envs (``prange``); the observation is built by the
same numpy function the agent process calls (``agent.policy_obs.build_obs``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from agent.policy_obs import GRID, VISIT_R, build_obs
from world.config import PhysicsConfig, RadioConfig, Scenario

WALL = 0.05            # m, pymunk wall segment radius (world/physics.py)
E_AGENT = 0.1          # elasticities (world/physics.py): agent 0.1, static 0.2; pymunk
E_STATIC = 0.2         # multiplies them
RELEASE = 0.02         # m, a contact ends once the gap exceeds this (world/judge.py)
NEIGHBOUR_TIMEOUT = 0.6  # s (agent/node.py AgentConfig.neighbour_timeout)
DONE_MARGIN = 0.3      # s beyond the service time before an agent believes a task done
MAX_LAG = 8            # ring slots of the radio (delays up to MAX_LAG - 2 ticks)


@dataclass
class TwinSpec:
    """Everything fixed across a twin's envs: geometry, nominal physics, rates, task rules.

    Built from the world's own config objects (``from_scenario``) so the two cannot drift.
    """
    arena: tuple[float, float]
    spawn: tuple[float, float, float, float]
    obstacles: list
    n_agents: int = 12
    n_tasks: int = 12
    rate: float = 20.0                 # Hz, control / sensor rate
    horizon: float = 60.0              # s, episode length
    speed: float = 1.0                 # m/s, the scenario's cruise speed (policy vmax)
    task_sense_r: float = 2.0          # m
    task_service: float = 2.0          # s
    service_tol: float = 0.3           # m
    phys: PhysicsConfig = field(default_factory=PhysicsConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)

    @classmethod
    def from_scenario(cls, scenario: str | Scenario, n_agents: int = 12, rate: float = 20.0,
                      phys: PhysicsConfig | None = None, radio: RadioConfig | None = None,
                      horizon: float | None = None) -> "TwinSpec":
        sc = Scenario.load(scenario) if isinstance(scenario, str) else scenario
        p = sc.params
        n_tasks = int(p.get("tasks", 0)) or int(round(float(p.get("tasks_per_agent", 1)) * n_agents))
        return cls(arena=tuple(sc.arena), spawn=tuple(sc.spawn), obstacles=sc.obstacles,
                   n_agents=n_agents, n_tasks=n_tasks, rate=rate,
                   horizon=float(horizon or sc.duration or 60.0), speed=sc.speed,
                   task_sense_r=float(p.get("task_sense_r", 2.0)),
                   task_service=float(p.get("task_service", 2.0)),
                   service_tol=float(p.get("service_tol", 0.3)),
                   phys=phys or PhysicsConfig(),
                   radio=radio or RadioConfig(range=sc.radio_range))

    @property
    def n_sub(self) -> int:
        return max(1, int(round(self.phys.hz / self.rate)))

    @property
    def period(self) -> float:
        return self.n_sub / self.phys.hz

    @property
    def ticks(self) -> int:
        return int(round(self.horizon / self.period))


# per-env parameter columns (DR draws one value per env for each)
PARAMS = ("mass", "drag", "tau", "act_lag", "gps_sigma", "vel_sigma", "radio_range",
          "base_loss", "edge_loss", "delay_ms", "jitter_ms", "kick", "die_p")
P = {k: i for i, k in enumerate(PARAMS)}


def nominal_params(spec: TwinSpec) -> np.ndarray:
    """The world's own values (no randomization), one row."""
    ph, r = spec.phys, spec.radio
    return np.array([ph.mass, ph.drag, ph.tau, 0.0, ph.gps_sigma, ph.vel_sigma, r.range,
                     r.base_loss, r.edge_loss, r.delay_ms, r.jitter_ms, 0.0, 0.0])


def _edges(obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Polygon edges for the kernels: (K + P, 4) rows x0, y0, x1, y1 of every edge (CCW
    polygons), then one row (cx, cy, bounding radius, 0) per polygon; and (P + 1,) offsets
    of each polygon's first edge."""
    rows, circles, off = [], [], [0]
    for poly in obstacles:
        P_ = np.asarray(poly, dtype=float)
        area2 = float(np.sum(P_[:, 0] * np.roll(P_[:, 1], -1) - np.roll(P_[:, 0], -1) * P_[:, 1]))
        if area2 < 0:
            P_ = P_[::-1]
        for a in range(len(P_)):
            b = (a + 1) % len(P_)
            rows.append([P_[a, 0], P_[a, 1], P_[b, 0], P_[b, 1]])
        c = P_.mean(axis=0)
        circles.append([c[0], c[1], float(np.max(np.hypot(*(P_ - c).T))), 0.0])
        off.append(len(rows))
    return (np.array(rows + circles, dtype=np.float64).reshape(-1, 4),
            np.array(off, dtype=np.int64))


# ------------------------------------------------------------------------------- kernels
@nb.njit(cache=True)
def _poly_push(px, py, r, edges, owner, k):
    """(overlap depth, normal x, normal y) of a disc (px, py, r) against convex polygon k
    (edges CCW; ``owner`` holds each polygon's first edge, then its bounding circle in
    ``edges``' last rows); depth <= 0: apart by at least -depth."""
    n_poly = owner.shape[0] - 1
    cx, cy, cr = edges[edges.shape[0] - n_poly + k, 0], edges[edges.shape[0] - n_poly + k, 1], \
        edges[edges.shape[0] - n_poly + k, 2]
    far = math.hypot(px - cx, py - cy) - cr - r
    if far > 0.0:
        return -far, 0.0, 0.0                 # outside the bounding circle: apart by >= far
    inside = True
    best = 1e18
    bx = by = 0.0
    for q in range(owner[k], owner[k + 1]):
        x0, y0, x1, y1 = edges[q, 0], edges[q, 1], edges[q, 2], edges[q, 3]
        ex, ey = x1 - x0, y1 - y0
        L2 = ex * ex + ey * ey
        t = ((px - x0) * ex + (py - y0) * ey) / L2 if L2 > 0 else 0.0
        t = min(1.0, max(0.0, t))
        cx, cy = x0 + t * ex, y0 + t * ey
        d2 = (px - cx) ** 2 + (py - cy) ** 2
        if d2 < best:
            best = d2
            bx, by = cx, cy
        if ex * (py - y0) - ey * (px - x0) < 0.0:       # right of a CCW edge: outside
            inside = False
    d = math.sqrt(best)
    if inside:
        if d < 1e-12:
            return r, 1.0, 0.0
        return r + d, (bx - px) / d, (by - py) / d
    if d < 1e-12:
        return r, 1.0, 0.0
    return r - d, (px - bx) / d, (py - by) / d


@nb.njit(cache=True, inline="always")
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


@nb.njit(cache=True)
def _physics_env(e, pos, vel, cmd_q, lagk, alive, prm, mass_nom, drag_nom, accel_max, speed_max,
                 radius, W, H, edges, owner, n_poly, dt, n_sub, kick, contact_aa, contact_ao,
                 ev_aa, ev_ao, hit_i):
    N = pos.shape[1]
    m_true = prm[e, 0]
    d_true = prm[e, 1]
    tau = prm[e, 2]
    e_aa = E_AGENT * E_AGENT
    e_ao = E_AGENT * E_STATIC
    cap = speed_max * 1.05
    for s in range(n_sub):
        # positions from the old velocities (pymunk integrates positions first)
        for i in range(N):
            if not alive[e, i]:
                continue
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
            fx = mass_nom * ax + drag_nom * dx - d_true * vx + kick[e, i, 0]
            fy = mass_nom * ay + drag_nom * dy - d_true * vy + kick[e, i, 1]
            pos[e, i, 0] += vx * dt
            pos[e, i, 1] += vy * dt
            vel[e, i, 0] = vx + fx / m_true * dt
            vel[e, i, 1] = vy + fy / m_true * dt
        # contacts: agent-agent
        for i in range(N):
            if not alive[e, i]:
                continue
            for j in range(i + 1, N):
                if not alive[e, j]:
                    continue
                rx = pos[e, j, 0] - pos[e, i, 0]
                ry = pos[e, j, 1] - pos[e, i, 1]
                d = math.sqrt(rx * rx + ry * ry)
                gap = d - 2 * radius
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
                    h = -gap * 0.5
                    pos[e, i, 0] -= nx * h
                    pos[e, i, 1] -= ny * h
                    pos[e, j, 0] += nx * h
                    pos[e, j, 1] += ny * h
                    vn = (vel[e, j, 0] - vel[e, i, 0]) * nx + (vel[e, j, 1] - vel[e, i, 1]) * ny
                    if vn < 0.0:
                        jn = -(1.0 + e_aa) * vn * 0.5
                        vel[e, i, 0] -= jn * nx
                        vel[e, i, 1] -= jn * ny
                        vel[e, j, 0] += jn * nx
                        vel[e, j, 1] += jn * ny
                elif gap > RELEASE:
                    contact_aa[e, i, j] = False
        # contacts: walls (obstacles 0..3) and polygons (4..)
        lo = WALL + radius
        for i in range(N):
            if not alive[e, i]:
                continue
            for w in range(4):
                if w == 0:
                    depth, nx, ny = lo - pos[e, i, 1], 0.0, 1.0
                elif w == 1:
                    depth, nx, ny = pos[e, i, 1] - (H - lo), 0.0, -1.0
                elif w == 2:
                    depth, nx, ny = lo - pos[e, i, 0], 1.0, 0.0
                else:
                    depth, nx, ny = pos[e, i, 0] - (W - lo), -1.0, 0.0
                _static_contact(e, i, w, depth, nx, ny, e_ao, pos, vel, contact_ao, ev_ao, hit_i)
            for k in range(n_poly):
                depth, nx, ny = _poly_push(pos[e, i, 0], pos[e, i, 1], radius, edges, owner, k)
                _static_contact(e, i, 4 + k, depth, nx, ny, e_ao, pos, vel, contact_ao, ev_ao,
                                hit_i)
        # the world's speed cap after each step
        for i in range(N):
            vx, vy = vel[e, i, 0], vel[e, i, 1]
            sp = math.sqrt(vx * vx + vy * vy)
            if sp > cap:
                vel[e, i, 0] = vx * cap / sp
                vel[e, i, 1] = vy * cap / sp


@nb.njit(parallel=True, cache=True)
def physics(pos, vel, cmd_q, lag, alive, prm, mass_nom, drag_nom, accel_max, speed_max, radius,
            W, H, edges, owner, n_poly, dt, n_sub, kick, contact_aa, contact_ao, ev_aa, ev_ao,
            hit_i):
    """``n_sub`` physics steps of every env; ``cmd_q[lag[e]]`` is the command each env's
    motors see (actuation delay)."""
    for e in nb.prange(pos.shape[0]):
        _physics_env(e, pos, vel, cmd_q, lag[e], alive, prm, mass_nom, drag_nom, accel_max,
                     speed_max, radius, W, H, edges, owner, n_poly, dt, n_sub, kick,
                     contact_aa, contact_ao, ev_aa, ev_ao, hit_i)


@nb.njit(parallel=True, cache=True, fastmath=True)
def scan(pos, alive, radius, rng_max, W, H, edges, owner, dirs, out):
    """The world's range scan: per agent, per world-frame ray, the free distance (hit
    distance minus the radius, >= 0) or ``rng_max`` when nothing is within range."""
    E, N = pos.shape[0], pos.shape[1]
    R = dirs.shape[0]
    n_poly = owner.shape[0] - 1
    K = edges.shape[0] - n_poly
    for e in nb.prange(E):
        t = np.empty(R)
        for i in range(N):
            if not alive[e, i]:
                for k in range(R):
                    out[e, i, k] = rng_max
                continue
            px, py = pos[e, i, 0], pos[e, i, 1]
            for k in range(R):
                dx, dy = dirs[k, 0], dirs[k, 1]
                tk = rng_max
                # walls: pymunk's segments have radius WALL
                if dx > 1e-12:
                    tk = min(tk, (W - WALL - px) / dx)
                elif dx < -1e-12:
                    tk = min(tk, (WALL - px) / dx)
                if dy > 1e-12:
                    tk = min(tk, (H - WALL - py) / dy)
                elif dy < -1e-12:
                    tk = min(tk, (WALL - py) / dy)
                t[k] = tk
            # polygons within reach: their edges
            for pk in range(n_poly):
                if math.hypot(edges[K + pk, 0] - px, edges[K + pk, 1] - py) > rng_max + edges[K + pk, 2]:
                    continue
                for q in range(owner[pk], owner[pk + 1]):
                    x0, y0 = edges[q, 0], edges[q, 1]
                    ex, ey = edges[q, 2] - x0, edges[q, 3] - y0
                    wx, wy = x0 - px, y0 - py
                    for k in range(R):
                        dx, dy = dirs[k, 0], dirs[k, 1]
                        den = dx * ey - dy * ex
                        if abs(den) < 1e-12:
                            continue
                        tt = (wx * ey - wy * ex) / den
                        uu = (wx * dy - wy * dx) / den
                        if tt >= 0.0 and 0.0 <= uu <= 1.0 and tt < t[k]:
                            t[k] = tt
            # other agents' discs within reach
            for j in range(N):
                if j == i or not alive[e, j]:
                    continue
                rx, ry = pos[e, j, 0] - px, pos[e, j, 1] - py
                c = rx * rx + ry * ry - radius * radius
                if c > (rng_max + radius) ** 2:
                    continue
                for k in range(R):
                    b = rx * dirs[k, 0] + ry * dirs[k, 1]
                    if b <= 0.0:
                        continue
                    disc = b * b - c
                    if disc < 0.0:
                        continue
                    tt = max(0.0, b - math.sqrt(disc))
                    if tt < t[k]:
                        t[k] = tt
            for k in range(R):
                out[e, i, k] = rng_max if t[k] >= rng_max else max(0.0, t[k] - radius)


@nb.njit(parallel=True, cache=True)
def radio_deliver(k, alive, lagq, hb_tick, nb_tick, nb_heard, hb_pos, hb_vel, hb_known,
                  hb_done, hb_vis, nb_pos, nb_vel, known, done, visited, timeout_ticks):
    """Deliveries arriving at tick k: the newest packet of each sender whose scheduled lag
    has run out updates the receiver's neighbour table and OR-merges its gossip; silent
    neighbours expire (``NeighbourTable.expire``)."""
    E, N = alive.shape
    L = lagq.shape[0]
    for e in nb.prange(E):
        for j in range(N):
            if not alive[e, j]:
                continue
            for i in range(N):
                if i == j:
                    continue
                for lag in range(L - 1):
                    s = (k - 1 - lag) % L
                    if lagq[s, e, i, j] == lag and hb_tick[s, e, i] == k - 1 - lag:
                        if hb_tick[s, e, i] > nb_tick[e, j, i]:
                            nb_tick[e, j, i] = hb_tick[s, e, i]
                            nb_heard[e, j, i] = k
                            nb_pos[e, j, i, 0] = hb_pos[s, e, i, 0]
                            nb_pos[e, j, i, 1] = hb_pos[s, e, i, 1]
                            nb_vel[e, j, i, 0] = hb_vel[s, e, i, 0]
                            nb_vel[e, j, i, 1] = hb_vel[s, e, i, 1]
                            known[e, j] |= hb_known[s, e, i]
                            done[e, j] |= hb_done[s, e, i]
                            visited[e, j] |= hb_vis[s, e, i]
                        break
                if nb_tick[e, j, i] >= 0 and k - nb_heard[e, j, i] > timeout_ticks:
                    nb_tick[e, j, i] = -1


@nb.njit(parallel=True, cache=True)
def radio_send(k, alive, pos, prm, period, u_loss, u_jit, lagq, hb_tick):
    """Schedule this tick's broadcasts: for each live pair within range, lost with
    ``loss_at(d)``, else delivered after 1 + floor(delay / period) ticks (delay = fixed +
    uniform jitter, ms)."""
    E, N = alive.shape
    for e in nb.prange(E):
        _send_env(e, k, alive, pos, prm, period, u_loss, u_jit, lagq, hb_tick)


@nb.njit(cache=True)
def _send_env(e, k, alive, pos, prm, period, u_loss, u_jit, lagq, hb_tick):
    N = alive.shape[1]
    L = lagq.shape[0]
    s = k % L
    if True:
        rr = prm[e, 6]
        base, edge = prm[e, 7], prm[e, 8]
        dms, jms = prm[e, 9], prm[e, 10]
        for i in range(N):
            hb_tick[s, e, i] = k if alive[e, i] else -10
            for j in range(N):
                lagq[s, e, i, j] = -1
                if i == j or not alive[e, i] or not alive[e, j]:
                    continue
                dx = pos[e, i, 0] - pos[e, j, 0]
                dy = pos[e, i, 1] - pos[e, j, 1]
                d2 = dx * dx + dy * dy
                if d2 > rr * rr:
                    continue
                p = min(1.0, base + edge * d2 / (rr * rr))
                if u_loss[e, i, j] < p:
                    continue
                delay = (dms + u_jit[e, i, j] * jms) / 1000.0
                lag = int(delay / period)
                if lag > L - 2:
                    lag = L - 2
                lagq[s, e, i, j] = lag


@nb.njit(parallel=True, cache=True)
def beliefs(now_e, alive, pos, fix, task_xy, n_tasks, sense_r, tol, service, known, done,
            visited, dw_task, dw_since, W, H, grid, new_cell, visit_r):
    """The agent-side rules of ``agent/policy.py`` per agent: tasks within ``sense_r`` of
    the true position become known; the own coverage cell (from the fix) is visited once within ``VISIT_R`` of its centre; the
    dwell tracker believes a task done after ``service + DONE_MARGIN`` s within
    ``0.6 * tol`` .. ``tol`` of it (by the fix)."""
    E, N = alive.shape
    for e in nb.prange(E):
        now = now_e[e]
        for i in range(N):
            if not alive[e, i]:
                continue
            px, py = pos[e, i, 0], pos[e, i, 1]
            for m in range(n_tasks):
                dx, dy = task_xy[e, m, 0] - px, task_xy[e, m, 1] - py
                if dx * dx + dy * dy <= sense_r * sense_r:
                    known[e, i] |= np.int64(1) << m
            fx, fy = fix[e, i, 0], fix[e, i, 1]
            cx = min(grid - 1, max(0, int(fx / W * grid)))
            cy = min(grid - 1, max(0, int(fy / H * grid)))
            ccx, ccy = (cx + 0.5) * W / grid, (cy + 0.5) * H / grid
            new_cell[e, i] = False
            if (fx - ccx) ** 2 + (fy - ccy) ** 2 <= visit_r * visit_r:
                bit = np.int64(1) << (cy * grid + cx)
                new_cell[e, i] = (visited[e, i] & bit) == 0
                visited[e, i] |= bit
            open_ = known[e, i] & ~done[e, i]
            t = dw_task[e, i]
            if t >= 0:
                d = math.hypot(task_xy[e, t, 0] - fx, task_xy[e, t, 1] - fy)
                if d > tol or not (open_ >> t) & 1:
                    dw_task[e, i] = -1
                elif now - dw_since[e, i] >= service + DONE_MARGIN - 1e-9:
                    done[e, i] |= np.int64(1) << t
                    dw_task[e, i] = -1
            if dw_task[e, i] < 0:
                best, bm = 0.6 * tol, -1
                for m in range(n_tasks):
                    if (open_ >> m) & 1:
                        d = math.hypot(task_xy[e, m, 0] - fx, task_xy[e, m, 1] - fy)
                        if d < best:
                            best, bm = d, m
                if bm >= 0:
                    dw_task[e, i] = bm
                    dw_since[e, i] = now


@nb.njit(parallel=True, cache=True)
def judge_tasks(now_e, period, alive, pos, task_xy, n_tasks, tol, service, dwell, serviced_t,
                new_serviced, serv_i):
    """Truth service judge (``TaskBoard.judge``): per (task, agent) continuous time within
    ``tol``; a task is serviced when some agent's reaches ``service``."""
    E, N = alive.shape
    for e in nb.prange(E):
        now = now_e[e]
        new_serviced[e] = 0
        for i in range(N):
            serv_i[e, i] = 0
        for m in range(n_tasks):
            for i in range(N):
                if alive[e, i]:
                    dx, dy = task_xy[e, m, 0] - pos[e, i, 0], task_xy[e, m, 1] - pos[e, i, 1]
                    inside = dx * dx + dy * dy <= tol * tol
                else:
                    inside = False
                if inside:
                    dwell[e, m, i] += period
                    if dwell[e, m, i] >= service - 1e-9 and serviced_t[e, m] < 0:
                        serviced_t[e, m] = now
                        new_serviced[e] += 1
                        serv_i[e, i] += 1
                else:
                    dwell[e, m, i] = 0.0


@nb.njit(cache=True)
def _free(x, y, clear, W, H, edges, owner, n_poly):
    if not (clear <= x <= W - clear and clear <= y <= H - clear):
        return False
    for k in range(n_poly):
        depth, _, _ = _poly_push(x, y, clear, edges, owner, k)
        if depth > 0.0:
            return False
    return True


@nb.njit(cache=True)
def place(seed, envs, pos, task_xy, n_tasks, spawn, radius, W, H, edges, owner, n_poly):
    """Starts (``Arena.spawn_positions``: free at 2 r, 4 r apart, in the spawn box) and tasks
    (``place_tasks`` with ``anywhere``: free at 0.4 m, 1 m apart, 0.6 m from every start) for
    the listed envs, from numba's generator seeded with ``seed``."""
    np.random.seed(seed)
    N = pos.shape[1]
    x0, y0, x1, y1 = spawn[0], spawn[1], spawn[2], spawn[3]
    for q in range(envs.shape[0]):
        e = envs[q]
        n = 0
        for _ in range(200000):
            if n == N:
                break
            x, y = np.random.uniform(x0, x1), np.random.uniform(y0, y1)
            if not _free(x, y, 2 * radius, W, H, edges, owner, n_poly):
                continue
            ok = True
            for a in range(n):
                if (x - pos[e, a, 0]) ** 2 + (y - pos[e, a, 1]) ** 2 < (4 * radius) ** 2:
                    ok = False
                    break
            if ok:
                pos[e, n, 0], pos[e, n, 1] = x, y
                n += 1
        m = 0
        for _ in range(100000):
            if m == n_tasks:
                break
            x, y = np.random.uniform(0, W), np.random.uniform(0, H)
            if not _free(x, y, 0.4, W, H, edges, owner, n_poly):
                continue
            ok = True
            for a in range(m):
                if (x - task_xy[e, a, 0]) ** 2 + (y - task_xy[e, a, 1]) ** 2 < 1.0:
                    ok = False
                    break
            for a in range(N):
                if (x - pos[e, a, 0]) ** 2 + (y - pos[e, a, 1]) ** 2 < 0.36:
                    ok = False
                    break
            if ok:
                task_xy[e, m, 0], task_xy[e, m, 1] = x, y
                m += 1


# --------------------------------------------------------------------------------- twin
class Twin:
    """E envs x N agents of the service task. ``reset()`` then ``observe()`` / ``step(cmd)``.

    ``step`` takes velocity commands (E, N, 2) in m/s (what an agent publishes in ``Cmd``)
    and advances one control period; ``observe`` returns the policy observations (E, N, D)
    built by ``agent.policy_obs.build_obs`` from each agent's local view. Episodes end at
    the horizon or when every task is serviced; ``step`` resets those envs itself (the
    returned ``done`` says which did) when ``auto_reset`` is on.
    """

    def __init__(self, spec: TwinSpec, n_envs: int, seed: int = 0, params: np.ndarray | None = None,
                 dr=None, auto_reset: bool = True):
        self.spec = spec
        self.E, self.N, self.M = n_envs, spec.n_agents, spec.n_tasks
        if self.M > 62:
            raise ValueError("the twin keeps task sets as 64-bit masks: at most 62 tasks")
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.dr = dr
        self.fixed_params = params
        self.auto_reset = auto_reset
        ph = spec.phys
        self.edges, self.owner = _edges(spec.obstacles)
        self.n_poly = len(spec.obstacles)
        self.dirs = np.array([[math.cos(2 * math.pi * k / ph.scan_rays),
                               math.sin(2 * math.pi * k / ph.scan_rays)]
                              for k in range(ph.scan_rays)])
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
        self.task_xy = np.zeros((E, M, 2))
        self.dwell = np.zeros((E, M, N))
        self.serviced_t = np.full((E, M), -1.0)
        self.new_serviced = np.zeros(E, dtype=np.int64)
        self.serv_i = np.zeros((E, N), dtype=np.int64)      # services by each agent, this tick
        self.hit_i = np.zeros((E, N), dtype=np.int64)       # contact events of each agent
        self.new_cell = np.zeros((E, N), dtype=np.bool_)    # entered a cell it knew unvisited
        self.known = np.zeros((E, N), dtype=np.int64)
        self.done = np.zeros((E, N), dtype=np.int64)
        self.visited = np.zeros((E, N), dtype=np.int64)
        self.dw_task = np.full((E, N), -1, dtype=np.int64)
        self.dw_since = np.zeros((E, N))
        L = MAX_LAG
        self.lagq = np.full((L, E, N, N), -1, dtype=np.int64)
        self.hb_tick = np.full((L, E, N), -10, dtype=np.int64)
        self.hb_pos = np.zeros((L, E, N, 2))
        self.hb_vel = np.zeros((L, E, N, 2))
        self.hb_known = np.zeros((L, E, N), dtype=np.int64)
        self.hb_done = np.zeros((L, E, N), dtype=np.int64)
        self.hb_vis = np.zeros((L, E, N), dtype=np.int64)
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
        self._ids = np.arange(N)[None, :] / N * np.ones((E, 1))
        self._bits_m = np.int64(1) << np.arange(M, dtype=np.int64)
        self._bits_c = np.int64(1) << np.arange(GRID * GRID, dtype=np.int64)
        self.finished: list[dict] = []            # per finished episode: its scores
        self.ended = np.zeros(E, dtype=np.bool_)  # without auto_reset: episode over

    # -- episodes
    def reset(self, envs=None) -> None:
        envs = np.arange(self.E) if envs is None else np.asarray(envs, dtype=np.int64)
        if not len(envs):
            return
        spec = self.spec
        if self.fixed_params is not None:
            self.prm[envs] = np.broadcast_to(self.fixed_params, (len(envs), len(PARAMS)))
        elif self.dr is not None:
            self.prm[envs] = self.dr.sample(self.rng, len(envs), spec)
        else:
            self.prm[envs] = nominal_params(spec)
        lag_ticks = np.clip(np.round(self.prm[envs, P["act_lag"]] / 1000.0 / spec.period), 0, 3)
        self.lag[envs] = lag_ticks.astype(np.int64)
        seed = int(self.rng.integers(2**31 - 1))
        place(seed, envs, self.pos, self.task_xy, self.M, np.asarray(spec.spawn, dtype=float),
              spec.phys.radius, spec.arena[0], spec.arena[1], self.edges, self.owner, self.n_poly)
        for a in (self.vel, self.kick):
            a[envs] = 0.0
        self.cmd_q[:, envs] = 0.0
        self.alive[envs] = True
        die = self.rng.random((len(envs), self.N)) < self.prm[envs, P["die_p"]][:, None]
        when = self.rng.integers(1, spec.ticks, size=(len(envs), self.N))
        self.die_at[envs] = np.where(die, when, -1)
        self.contact_aa[envs] = False
        self.contact_ao[envs] = False
        self.ev_aa[envs] = 0
        self.ev_ao[envs] = 0
        self.hit_i[envs] = 0
        self.dwell[envs] = 0.0
        self.serviced_t[envs] = -1.0
        self.known[envs] = 0
        self.done[envs] = 0
        self.visited[envs] = 0
        self.dw_task[envs] = -1
        self.nb_tick[envs] = -1
        self.lagq[:, envs] = -1
        self.hb_tick[:, envs] = -10
        self.phase[envs] = self.rng.random((len(envs), self.N))
        self.k[envs] = 0
        self.k0[envs] = 0
        self.ended[envs] = False
        self._sense(deliver=False)

    def stagger(self) -> None:
        """Start each env's first episode at a random tick (decorrelates the envs' episode
        ends; those first episodes are marked ``partial`` in ``finished``)."""
        self.k[:] = self.rng.integers(0, self.spec.ticks, self.E)
        self.k0[:] = self.k

    def set_layout(self, e: int, starts, tasks) -> None:
        """Put env e's agents at ``starts`` (N, 2) and its tasks at ``tasks`` (M, 2), e.g. the
        world's own draws for a seed (``learn.evaluate.world_layout``); call after reset."""
        self.pos[e] = np.asarray(starts, dtype=float).reshape(self.N, 2)
        self.task_xy[e] = np.asarray(tasks, dtype=float).reshape(self.M, 2)
        self.vel[e] = 0.0
        self.known[e] = 0
        self.visited[e] = 0
        self.dw_task[e] = -1
        self._sense(deliver=False)

    # -- per tick
    def refresh(self) -> None:
        """Re-read sensors and beliefs after positions were set by hand (tests, layouts)."""
        self._sense(deliver=False)

    def _sense(self, deliver: bool = True) -> None:
        """Radio arrivals (``deliver``), sensors and beliefs at the current tick, before the
        agents decide. Re-running it within a tick (after a reset) only redraws the noise."""
        spec, ph = self.spec, self.spec.phys
        E, N = self.E, self.N
        if deliver:
            radio_deliver(self.kg, self.alive, self.lagq, self.hb_tick, self.nb_tick,
                          self.nb_heard, self.hb_pos, self.hb_vel, self.hb_known, self.hb_done,
                          self.hb_vis, self.nb_pos, self.nb_vel, self.known, self.done,
                          self.visited, self.timeout_ticks)
        noise = self.rng.standard_normal((E, N, 4), dtype=np.float32)
        self.fix = self.pos + noise[..., :2] * self.prm[:, None, P["gps_sigma"], None]
        self.fix_v = self.vel + noise[..., 2:] * self.prm[:, None, P["vel_sigma"], None]
        scan(self.pos, self.alive, ph.radius, ph.scan_range, spec.arena[0], spec.arena[1],
             self.edges, self.owner, self.dirs, self.scan_out)
        beliefs(self.k * spec.period, self.alive, self.pos, self.fix, self.task_xy, self.M,
                spec.task_sense_r, spec.service_tol, spec.task_service, self.known, self.done,
                self.visited, self.dw_task, self.dw_since, spec.arena[0], spec.arena[1], GRID,
                self.new_cell, VISIT_R)

    def views(self) -> dict:
        """Each agent's local view as arrays (what ``build_obs`` takes), plus ``alive``."""
        spec = self.spec
        P_ = spec.period
        heard = self.nb_tick >= 0                                   # (E, N(recv), N(send))
        age = ((self.kg - self.nb_tick) - self.phase[:, None, :]) * P_
        age = np.where(heard, np.maximum(age, 0.0), 0.0)
        open_ = (self.known & ~self.done)[..., None] & self._bits_m != 0
        vis = (self.visited[..., None] & self._bits_c) != 0
        return dict(xy=self.fix, v=self.fix_v, id_frac=self._ids, scan=self.scan_out,
                    nbr_rel=self.nb_pos - self.fix[:, :, None, :], nbr_vel=self.nb_vel,
                    nbr_age=age, nbr_valid=heard & self.alive[:, :, None],
                    task_xy=np.broadcast_to(self.task_xy[:, None], (self.E, self.N, self.M, 2)),
                    task_open=open_, visited=vis)

    def observe(self) -> np.ndarray:
        """(E, N, OBS_DIM) float32 observations; dead agents' rows are zero."""
        spec = self.spec
        obs = build_obs(**self.views(), arena=spec.arena, vmax=spec.speed,
                        radio_range=spec.radio.range, scan_range=spec.phys.scan_range)
        obs[~self.alive] = 0.0
        return obs

    def own_potential(self, cap: float = 5.0) -> np.ndarray:
        """(E, N): -(distance from each agent's true position to the nearest task it
        believes open, capped at ``cap``) / cap; -1 when it knows of none. The per-agent
        shaping term: discovering a task raises it, servicing one drops it to the next."""
        d = np.hypot(self.task_xy[:, None, :, 0] - self.pos[:, :, None, 0],
                     self.task_xy[:, None, :, 1] - self.pos[:, :, None, 1])
        open_ = ((self.known & ~self.done)[..., None] & self._bits_m) != 0
        d = np.where(open_, np.minimum(d, cap), cap).min(-1) if self.M else np.full((self.E, self.N), cap)
        return np.where(self.alive, -d / cap, 0.0)

    def potential(self) -> np.ndarray:
        """-(mean over unserviced tasks of the nearest live agent's distance, m), per env:
        the simple_spread-like shaping term."""
        d = np.hypot(self.task_xy[:, :, None, 0] - self.pos[:, None, :, 0],
                     self.task_xy[:, :, None, 1] - self.pos[:, None, :, 1])
        d = np.where(self.alive[:, None, :], d, 1e3).min(-1)
        open_ = self.serviced_t < 0
        return -(np.minimum(d, 10.0) * open_).sum(-1) / self.M

    def step(self, cmd: np.ndarray) -> dict:
        """Apply velocity commands (E, N, 2) for one control period. Returns per-env
        ``serviced`` (new this tick), ``hits_aa`` / ``hits_ao`` (new contact events),
        ``done`` (episode ended; reset when ``auto_reset``)."""
        spec, ph = self.spec, self.spec.phys
        E, N = self.E, self.N
        cmd = np.where(self.alive[..., None], np.asarray(cmd, dtype=np.float64), 0.0)
        # broadcast this tick's heartbeats (fix, gossip), schedule their deliveries
        L = MAX_LAG
        s = self.kg % L
        self.hb_pos[s] = self.fix
        self.hb_vel[s] = self.fix_v
        self.hb_known[s] = self.known
        self.hb_done[s] = self.done
        self.hb_vis[s] = self.visited
        u = self.rng.random((2, E, N, N), dtype=np.float32)
        radio_send(self.kg, self.alive, self.pos, self.prm, spec.period, u[0], u[1], self.lagq,
                   self.hb_tick)
        # motors: the command queue (actuation delay), force kicks
        self.cmd_q = np.roll(self.cmd_q, 1, axis=0)
        self.cmd_q[0] = cmd
        ks = self.prm[:, P["kick"]]
        if np.any(ks > 0):
            self.kick = self.rng.standard_normal((E, N, 2)) * ks[:, None, None]
        ev0_aa, ev0_ao, hit0 = self.ev_aa.copy(), self.ev_ao.copy(), self.hit_i.copy()
        physics(self.pos, self.vel, self.cmd_q, self.lag, self.alive, self.prm, ph.mass, ph.drag,
                ph.accel_max, ph.speed_max, ph.radius, spec.arena[0], spec.arena[1], self.edges,
                self.owner, self.n_poly, 1.0 / ph.hz, spec.n_sub, self.kick, self.contact_aa,
                self.contact_ao, self.ev_aa, self.ev_ao, self.hit_i)
        judge_tasks((self.k + 1) * spec.period, spec.period, self.alive, self.pos, self.task_xy,
                    self.M, spec.service_tol, spec.task_service, self.dwell, self.serviced_t,
                    self.new_serviced, self.serv_i)
        self.k += 1
        self.kg += 1
        dead = (self.die_at == self.k[:, None])
        if dead.any():
            self.alive &= ~dead
        all_done = (self.serviced_t >= 0).all(-1)
        done = all_done | (self.k >= spec.ticks)
        out = {"serviced": self.new_serviced.copy(), "serviced_by": self.serv_i.copy(),
               "hits_agent": self.hit_i - hit0, "hits_aa": self.ev_aa - ev0_aa,
               "hits_ao": self.ev_ao - ev0_ao, "done": done, "all_serviced": all_done}
        envs = np.nonzero(done & ~self.ended)[0]
        if not self.auto_reset:
            self.ended |= done
        for e in envs:
            st = self.serviced_t[e]
            self.finished.append({"env": int(e), "partial": bool(self.k0[e] > 0),
                                  "completion": float((st >= 0).mean()),
                                  "mean_time": float(st[st >= 0].mean()) if (st >= 0).any() else None,
                                  "time_all": float(self.k[e] * spec.period) if all_done[e] else None,
                                  "hits_aa": int(self.ev_aa[e]), "hits_ao": int(self.ev_ao[e]),
                                  "params": self.prm[e].tolist()})
        self.episodes += len(envs)
        if self.auto_reset and len(envs):
            self.reset(envs)
        self._sense()
        out["new_cell"] = self.new_cell & self.alive      # cells entered by this move
        return out

    def state(self) -> np.ndarray:
        """Global state for the centralized critic, per env (E, S): every agent's true
        position / arena and velocity / vmax and alive flag (by id), every task's position /
        arena and serviced flag, and the episode time fraction."""
        spec = self.spec
        w, h = spec.arena
        a = np.concatenate([self.pos[..., 0:1] / w * 2 - 1, self.pos[..., 1:2] / h * 2 - 1,
                            self.vel / spec.speed, self.alive[..., None]], axis=-1)
        t = np.concatenate([self.task_xy[..., 0:1] / w * 2 - 1, self.task_xy[..., 1:2] / h * 2 - 1,
                            (self.serviced_t >= 0)[..., None]], axis=-1)
        return np.concatenate([a.reshape(self.E, -1), t.reshape(self.E, -1),
                               (self.k / spec.ticks)[:, None]], axis=-1).astype(np.float32)

    @staticmethod
    def state_dim(spec: TwinSpec) -> int:
        return spec.n_agents * 5 + spec.n_tasks * 3 + 1
