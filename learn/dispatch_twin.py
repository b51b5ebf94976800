"""The dispatch mission batched over E envs x N agents, for training the learned dispatcher.

What it is: the twin (``learn/twin.py``: its integrator, the world's radio link, task
placement and arrivals, the service judge, all the world's own code compiled) with the
dispatch behaviour's beliefs and flight on top, one decision period per ``step``:

- each agent's beliefs, the rules of ``agent/dispatch.py``: known tasks (the own task sensor
  at the true position, the world's rule; a teammate's gossip), tasks believed done (the own
  dwell; gossip), the coverage memory of 0.5 m cells with their sweep times (the own 1 m
  footprint at the noisy fix, heard teammates' positions at their send time, teammates'
  recently-swept bitmaps dated a window before their send time), teammates' positions and
  current targets with their ages (the neighbour table's 0.6 s expiry);
- gossip on the agent's schedule: its task and done lists every ``GOSSIP_EVERY`` ticks, its
  coverage every ``SHARE_EVERY`` ticks, each on its own phase by id, carried by that tick's
  heartbeat, so they are lost or delayed with it;
- the decision every ``decide_s`` on the mission clock, from ``agent.macro.decide_inputs``
  (the function the agent process calls), skipped by an agent that is servicing a task;
- the flight: the go-to's speed profile (slowing within 1 m of a task), round obstacles by
  the corners of the obstacles grown by the drone's radius and a margin (the agent plans on
  its own fused map when stalled: ``agent/detour.py``; the twin knows the polygons), and a
  simple yield to teammates closer than ``YIELD_R`` in the direction of travel (the agent
  flies ORCA). These two are the twin's models of the agent's safety layer, not copies of
  it: the gap shows in the twin-to-mesh drop that ``learn eval`` measures.

A task is serviced when the world's judge says so (``mesh.tasks.judge_envs``: within
``service_tol`` for its service time while it is open), which is what the reward counts.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from agent import macro
from agent.macro import MacroSpec
from learn.jit import compiled, kernel
from learn.layout import WorldDraws
from learn.twin import MAX_LAG, NEIGHBOUR_TIMEOUT, P, TwinSpec, _edges, \
    episode_deaths, episode_params, judge_tasks, nominal_params, physics, radio_send
from mesh.geometry import ccw
from mesh.params import CoverParams, DispatchParams, parse
from mesh.tasks import task_open, within
from world.model.radio import radio_key

DONE_MARGIN = 0.3         # s beyond the service time (agent/dispatch.py)
GOSSIP_EVERY = 4          # ticks (agent/dispatch.py)
SHARE_EVERY = 10          # ticks between coverage broadcasts (agent/missions.py Cover)
SHARE_WINDOW_S = 2.0      # s (agent/missions.py Cover)
REACHED = 0.5             # m: a patrol target this close is reached (agent/dispatch.py)
YIELD_R = 0.8             # m, centre to centre: a teammate this close ahead slows the agent
CORNER_PAD = 0.3          # m beyond the drone's radius round an obstacle corner
MAX_TASKS = 160           # task slots per env (arrivals beyond are dropped, counted)


# ---------------------------------------------------------------------------- kernels
sense_open = compiled(task_open)      # the world's task sensor rules (mesh/tasks.py)
near = compiled(within)


@nb.njit(inline="always")
def _mark(seen, e, i, x, y, r, t, cell, ny, nx):
    c0, c1 = max(0, int((x - r) / cell)), min(nx, int((x + r) / cell) + 1)
    r0, r1 = max(0, int((y - r) / cell)), min(ny, int((y + r) / cell) + 1)
    for rr in range(r0, r1):
        cy = (rr + 0.5) * cell
        for cc in range(c0, c1):
            cx = (cc + 0.5) * cell
            if (cx - x) * (cx - x) + (cy - y) * (cy - y) <= r * r and seen[e, i, rr, cc] < t:
                seen[e, i, rr, cc] = t


@kernel(parallel=True)
def beliefs_own(now_e, alive, pos, fix, task_xy, arrive, expire, n_tasks, sense_r, known,
                seen, cov_r, cell):
    """The own sensors: open tasks within the task sensor of the true position become known
    (the world's sensor rule), and the coverage footprint at the fix is swept now."""
    E, N = alive.shape
    ny, nx = seen.shape[2], seen.shape[3]
    for e in nb.prange(E):
        now = now_e[e]
        for i in range(N):
            if not alive[e, i]:
                continue
            for m in range(n_tasks):
                if sense_open(arrive[e, m], expire[e, m], now) and \
                        near(task_xy[e, m, 0] - pos[e, i, 0], task_xy[e, m, 1] - pos[e, i, 1],
                             sense_r[i]):
                    known[e, i, m] = True
            _mark(seen, e, i, fix[e, i, 0], fix[e, i, 1], cov_r, now, cell, ny, nx)


@kernel(parallel=True)
def deliver(k, now_e, alive, lagq, hb_tick, hb_pos, hb_tgt, hb_t, nb_tick, nb_heard, nb_pos,
            nb_tgt, nb_sent, known, done, seen, open_known, timeout_ticks, cov_r, cell, window,
            gossip_every, share_every):
    """Heartbeats arriving at tick k (the newest of each sender whose scheduled lag ran
    out): the receiver's neighbour table (position, target, send time), the heard position
    swept at its send time, and on the sender's gossip ticks its open known tasks and its
    done list OR-merged, on its coverage ticks its recently swept cells (dated ``window``
    before the send time); silent neighbours expire."""
    E, N = alive.shape
    L = lagq.shape[0]
    M = known.shape[2]
    ny, nx = seen.shape[2], seen.shape[3]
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
                        tick = hb_tick[s, e, i]
                        if tick > nb_tick[e, j, i]:
                            nb_tick[e, j, i] = tick
                            nb_heard[e, j, i] = k
                            nb_pos[e, j, i, 0] = hb_pos[s, e, i, 0]
                            nb_pos[e, j, i, 1] = hb_pos[s, e, i, 1]
                            nb_tgt[e, j, i, 0] = hb_tgt[s, e, i, 0]
                            nb_tgt[e, j, i, 1] = hb_tgt[s, e, i, 1]
                            ts = hb_t[s, e, i]
                            nb_sent[e, j, i] = ts
                            _mark(seen, e, j, hb_pos[s, e, i, 0], hb_pos[s, e, i, 1], cov_r,
                                  ts, cell, ny, nx)
                            if tick % gossip_every == i % gossip_every:
                                for m in range(M):
                                    if open_known[e, i, m]:
                                        known[e, j, m] = True
                                    if done[e, i, m]:
                                        done[e, j, m] = True
                            if tick % share_every == i % share_every:
                                lo = ts - window
                                for rr in range(ny):
                                    for cc in range(nx):
                                        if seen[e, i, rr, cc] >= lo and seen[e, j, rr, cc] < lo:
                                            seen[e, j, rr, cc] = lo
                        break
                if nb_tick[e, j, i] >= 0 and k - nb_heard[e, j, i] > timeout_ticks:
                    nb_tick[e, j, i] = -1


@nb.njit(inline="always")
def _blocked(ax, ay, bx, by, edges, owner, n_poly, pad):
    """Does the segment a-b pass within ``pad`` of an obstacle polygon?"""
    n_rows = edges.shape[0]
    for p in range(n_poly):
        cx, cy, cr = edges[n_rows - n_poly + p, 0], edges[n_rows - n_poly + p, 1], \
            edges[n_rows - n_poly + p, 2]
        # the segment's distance to the bounding circle first
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        t = 0.0 if L2 <= 0 else max(0.0, min(1.0, ((cx - ax) * dx + (cy - ay) * dy) / L2))
        qx, qy = ax + t * dx - cx, ay + t * dy - cy
        if qx * qx + qy * qy > (cr + pad) * (cr + pad):
            continue
        inside = True
        for k in range(owner[p], owner[p + 1]):
            x0, y0, x1, y1 = edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3]
            # segment vs edge: distance between two segments below pad
            ex, ey = x1 - x0, y1 - y0
            # crossing test
            d1 = (x1 - x0) * (ay - y0) - (y1 - y0) * (ax - x0)
            d2 = (x1 - x0) * (by - y0) - (y1 - y0) * (bx - x0)
            d3 = (bx - ax) * (y0 - ay) - (by - ay) * (x0 - ax)
            d4 = (bx - ax) * (y1 - ay) - (by - ay) * (x1 - ax)
            if (d1 > 0) != (d2 > 0) and (d3 > 0) != (d4 > 0):
                return True
            for px, py in ((ax, ay), (bx, by)):
                le = ex * ex + ey * ey
                u = 0.0 if le <= 0 else max(0.0, min(1.0, ((px - x0) * ex + (py - y0) * ey) / le))
                wx, wy = x0 + u * ex - px, y0 + u * ey - py
                if wx * wx + wy * wy < pad * pad:
                    return True
            for px, py in ((x0, y0), (x1, y1)):
                u = 0.0 if L2 <= 0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / L2))
                wx, wy = ax + u * dx - px, ay + u * dy - py
                if wx * wx + wy * wy < pad * pad:
                    return True
            if d1 < 0:
                inside = False
        if inside:
            return True
    return False


@kernel(parallel=True)
def fly(now_e, alive, fix, pos, target, tgt_task, has_tgt, task_xy, service, expire_b, known,
        done, dw_since, corners, via, edges, owner, n_poly, radius, speed, tol, cmd, served_own):
    """The command towards each agent's choice (agent/dispatch.py ``_fly``): a task is flown
    to at the go-to's speed (slowing within 1 m) and serviced by the own dwell rule (within
    0.6 tol, then service + DONE_MARGIN s without leaving tol: believed done, then hold); a
    patrol block is flown to and held at within REACHED; round an obstacle in the way by its
    best corner (``via``: corner -> target lengths over the visibility graph, per agent);
    slowed by a teammate closer than YIELD_R ahead."""
    E, N = alive.shape
    C = corners.shape[0]
    for e in nb.prange(E):
        now = now_e[e]
        for i in range(N):
            cmd[e, i, 0] = 0.0
            cmd[e, i, 1] = 0.0
            served_own[e, i] = -1
            if not alive[e, i] or not has_tgt[e, i]:
                continue
            fx, fy = fix[e, i, 0], fix[e, i, 1]
            tx, ty = target[e, i, 0], target[e, i, 1]
            m = tgt_task[e, i]
            slow = 0.0
            if m >= 0:
                if done[e, i, m] or expire_b[e, m] < now:
                    has_tgt[e, i] = False
                    tgt_task[e, i] = -1
                    dw_since[e, i] = -1.0
                    continue
                d = math.hypot(task_xy[e, m, 0] - fx, task_xy[e, m, 1] - fy)
                if d < tol * 0.6:
                    if dw_since[e, i] < 0:
                        dw_since[e, i] = now
                    if now - dw_since[e, i] >= service[e, m] + DONE_MARGIN:
                        done[e, i, m] = True
                        served_own[e, i] = m
                        has_tgt[e, i] = False
                        tgt_task[e, i] = -1
                        dw_since[e, i] = -1.0
                        continue
                elif d > tol:
                    dw_since[e, i] = -1.0
                slow = 1.0
            else:
                if math.hypot(tx - fx, ty - fy) < REACHED:
                    continue
            # round obstacles: the best visible corner when the straight line is blocked
            pad = radius[i] + 0.05
            gx, gy = tx, ty
            if n_poly > 0 and _blocked(fx, fy, tx, ty, edges, owner, n_poly, pad):
                best, bc = 1e18, -1
                for c in range(C):
                    if via[e, i, c] >= 1e17:
                        continue
                    dc = math.hypot(corners[c, 0] - fx, corners[c, 1] - fy)
                    if dc + via[e, i, c] < best and dc > 0.05 and \
                            not _blocked(fx, fy, corners[c, 0], corners[c, 1], edges, owner,
                                         n_poly, pad):
                        best, bc = dc + via[e, i, c], c
                if bc >= 0:
                    gx, gy = corners[bc, 0], corners[bc, 1]
                    slow = 0.0
            dx, dy = gx - fx, gy - fy
            d = math.hypot(dx, dy)
            if d < 0.03:
                continue
            s = speed if (slow == 0.0 or d > 1.0) else max(0.15, speed * d)
            ux, uy = dx / d, dy / d
            # yield to a teammate close ahead (the agent flies ORCA)
            f = 1.0
            for j in range(N):
                if j == i or not alive[e, j]:
                    continue
                rx, ry = pos[e, j, 0] - pos[e, i, 0], pos[e, j, 1] - pos[e, i, 1]
                dj = math.hypot(rx, ry)
                if dj < YIELD_R and dj > 1e-6 and (rx * ux + ry * uy) / dj > 0.5:
                    f = min(f, max(0.2, (dj - 2 * radius[i]) / (YIELD_R - 2 * radius[i])))
            cmd[e, i, 0] = s * f * ux
            cmd[e, i, 1] = s * f * uy


@kernel(parallel=True)
def route(target, update, corners, corner_dist, edges, owner, n_poly, pad, via):
    """``via[e, i, c]``: the length from corner c to agent i's target over the corners'
    visibility graph (1e18: none), for the agents to ``update``."""
    E, N = update.shape
    C = corners.shape[0]
    for e in nb.prange(E):
        for i in range(N):
            if not update[e, i]:
                continue
            tx, ty = target[e, i, 0], target[e, i, 1]
            for c in range(C):
                via[e, i, c] = 1e18
            for c2 in range(C):
                if _blocked(corners[c2, 0], corners[c2, 1], tx, ty, edges, owner, n_poly, pad):
                    continue
                last = math.hypot(corners[c2, 0] - tx, corners[c2, 1] - ty)
                for c in range(C):
                    v = corner_dist[c, c2] + last
                    if v < via[e, i, c]:
                        via[e, i, c] = v


# ---------------------------------------------------------------------------- geometry
def grown_corners(obstacles, pad: float) -> np.ndarray:
    """(C, 2) the obstacles' corners pushed out along their bisectors by ``pad``."""
    out = []
    for poly in obstacles:
        P_ = ccw(poly)
        n = len(P_)
        for a in range(n):
            p, q, r = P_[a - 1], P_[a], P_[(a + 1) % n]
            u = (q - p) / np.linalg.norm(q - p)
            w = (r - q) / np.linalg.norm(r - q)
            nrm = np.array([u[1], -u[0]]) + np.array([w[1], -w[0]])   # outward normals (CCW)
            nrm /= max(np.linalg.norm(nrm), 1e-9)
            out.append(q + nrm * pad * math.sqrt(2))
    return np.asarray(out, dtype=float).reshape(-1, 2)


# ---------------------------------------------------------------------------- the twin
class DispatchTwin:
    """E envs x N agents of the dispatch mission. ``reset()``; then per decision period
    ``decide_inputs()`` (what each agent sees and may choose), ``step(actions)`` (fly the
    choices for one period: returns rewards and episode ends)."""

    def __init__(self, scenario, n_envs: int, n_agents: int = 12, seed: int = 0,
                 dr=None, params: np.ndarray | None = None, horizon: float | None = None,
                 header: dict | None = None):
        spec = self.spec = TwinSpec.from_scenario(scenario, n_agents=n_agents, horizon=horizon)
        sc = spec.world_scenario()
        self.cover = parse(CoverParams, sc.params)
        self.dp = parse(DispatchParams, sc.params)
        self.E, self.N = n_envs, n_agents
        self.M = min(MAX_TASKS, spec.n_tasks)
        self.decide_every = max(1, int(round(self.dp.decide_s / spec.period)))
        # the observation's scales: an exported actor's own (``header``), as the agent does
        self.macro = self.spec_only(scenario, n_agents)[0].flown_by(header)
        self.rng = np.random.default_rng(seed)
        self.dr, self.fixed = dr, params
        ph = spec.phys
        self.draws = WorldDraws(sc, ph, n_agents, spec.team())
        self.body = spec.bodies()
        self.radius = np.ascontiguousarray(self.body[:, 0])
        self.sense_r = spec.sensor_radii()
        self.ranges = spec.radio_ranges()
        self.edges, self.owner = _edges(spec.obstacles)
        self.n_poly = len(spec.obstacles)
        self.corners = grown_corners(spec.obstacles, float(self.radius.max()) + CORNER_PAD)
        self._corner_graph()
        E, N, M = self.E, n_agents, self.M
        ny, nx = self.macro.cells
        self.prm = np.tile(nominal_params(spec), (E, 1))
        self.pos = np.zeros((E, N, 2))
        self.vel = np.zeros((E, N, 2))
        self.cmd = np.zeros((E, N, 2))
        self.cmd_q = np.zeros((4, E, N, 2))
        self.lag = np.zeros(E, dtype=np.int64)
        self.alive = np.ones((E, N), dtype=np.bool_)
        self.die_at = np.full((E, N), -1, dtype=np.int64)
        self.kick = np.zeros((E, N, 2))
        self.contact_aa = np.zeros((E, N, N), dtype=np.bool_)
        self.contact_ao = np.zeros((E, N, 4 + self.n_poly), dtype=np.bool_)
        self.ev_aa = np.zeros(E, dtype=np.int64)
        self.ev_ao = np.zeros(E, dtype=np.int64)
        self.hit_i = np.zeros((E, N), dtype=np.int64)
        self.task_xy = np.zeros((E, M, 2))
        self.arrive = np.full((E, M), np.inf)
        self.expire = np.full((E, M), np.inf)
        self.service = np.full((E, M), spec.tasks.task_service)
        self.able = np.ones((E, M, N), dtype=np.bool_)
        self.dwell = np.zeros((E, M, N))
        self.serviced_t = np.full((E, M), -1.0)
        self.serviced_by = np.full((E, M), -1, dtype=np.int64)
        self.violated = np.zeros((E, M, N), dtype=np.bool_)
        self.new_serviced = np.zeros(E, dtype=np.int64)
        self.serv_i = np.zeros((E, N), dtype=np.int64)
        self.dropped = np.zeros(E, dtype=np.int64)         # arrivals beyond the slots
        # beliefs
        self.known = np.zeros((E, N, M), dtype=np.bool_)
        self.done = np.zeros((E, N, M), dtype=np.bool_)
        self.seen = np.full((E, N, ny, nx), -np.inf)
        self.target = np.zeros((E, N, 2))
        self.tgt_task = np.full((E, N), -1, dtype=np.int64)
        self.has_tgt = np.zeros((E, N), dtype=np.bool_)
        self.dw_since = np.full((E, N), -1.0)
        self.via = np.full((E, N, len(self.corners)), 1e18)
        self.fix = np.zeros((E, N, 2))
        self.fix_v = np.zeros((E, N, 2))
        self.served_own = np.zeros((E, N), dtype=np.int64)
        # radio
        L = MAX_LAG
        self.env_seed = np.zeros(E, dtype=np.int64)
        self.rkey = np.zeros(E, dtype=np.uint64)
        self.seq = np.zeros((E, N), dtype=np.int64)
        self.lagq = np.full((L, E, N, N), -1, dtype=np.int64)
        self.hb_tick = np.full((L, E, N), -10, dtype=np.int64)
        self.hb_pos = np.zeros((L, E, N, 2))
        self.hb_tgt = np.full((L, E, N, 2), np.nan)
        self.hb_t = np.zeros((L, E, N))
        self.nb_tick = np.full((E, N, N), -1, dtype=np.int64)
        self.nb_heard = np.zeros((E, N, N), dtype=np.int64)
        self.nb_pos = np.zeros((E, N, N, 2))
        self.nb_tgt = np.full((E, N, N, 2), np.nan)
        self.nb_sent = np.zeros((E, N, N))
        self.timeout_ticks = int(round(NEIGHBOUR_TIMEOUT / spec.period))
        self.k = np.zeros(E, dtype=np.int64)
        self.k0 = np.zeros(E, dtype=np.int64)
        self.kg = 0
        self.finished: list[dict] = []

    @staticmethod
    def spec_only(scenario, n_agents: int = 12):
        """(MacroSpec, decide_s) of a scenario, without building envs: what an exported
        actor's header records."""
        spec = TwinSpec.from_scenario(scenario, n_agents=n_agents)
        sc = spec.world_scenario()
        cover, dp = parse(CoverParams, sc.params), parse(DispatchParams, sc.params)
        return (MacroSpec(arena=tuple(spec.arena), speed=spec.speed, horizon=spec.horizon,
                          deadline=spec.tasks.deadline_s or dp.deadline_scale_s,
                          revisit=cover.revisit_s or 20.0, cell=cover.cell,
                          radio_range=spec.radio.range,
                          sectors=min(cover.home_sectors, n_agents)),   # as world/core.py
                dp.decide_s)

    # -- the corners' visibility graph (fixed obstacles)
    def _corner_graph(self) -> None:
        from scipy.sparse.csgraph import shortest_path
        C = len(self.corners)
        pad = float(self.radius.max()) + 0.05
        G = np.full((C, C), np.inf)
        for a in range(C):
            for b in range(a + 1, C):
                pa, pb = self.corners[a], self.corners[b]
                if not _blocked(pa[0], pa[1], pb[0], pb[1], self.edges, self.owner, self.n_poly,
                                pad):
                    G[a, b] = G[b, a] = float(np.hypot(*(pa - pb)))
        D = shortest_path(np.where(np.isfinite(G), G, 0.0), directed=False) \
            if C else np.zeros((0, 0))
        self.corner_dist = np.where(np.isfinite(D), D, 1e18)
        self._pad = pad

    # -- episodes
    def now(self) -> np.ndarray:
        return (self.k * self.spec.n_sub) * (1.0 / self.spec.phys.hz)

    def reset(self, envs=None) -> None:
        envs = np.arange(self.E) if envs is None else np.asarray(envs, dtype=np.int64)
        if not len(envs):
            return
        spec = self.spec
        self.prm[envs], self.lag[envs] = episode_params(self.rng, len(envs), spec, self.dr,
                                                        self.fixed)
        for e, s in zip(envs.tolist(), self.rng.integers(2**31 - 1, size=len(envs)).tolist()):
            self.set_seed(e, s)
        self.die_at[envs] = episode_deaths(self.rng, self.prm[envs], self.N, spec.ticks)
        self.k0[envs] = 0

    def set_seed(self, e: int, seed: int) -> None:
        """Env e plays the world run of ``seed``: its starts, tasks (arrivals, deadlines)
        and radio draws."""
        starts, ts = self.draws.draw(int(seed))
        M = self.M
        m = min(len(ts.tasks), M)
        self.dropped[e] = len(ts.tasks) - m
        self.pos[e] = starts
        self.task_xy[e] = 0.0
        self.arrive[e] = np.inf
        self.expire[e] = np.inf
        for j, t in enumerate(ts.tasks[:m]):
            self.task_xy[e, j] = t[0], t[1]
            self.service[e, j] = t[2]
        self.arrive[e, :m] = ts.arrive[:m]
        self.expire[e, :m] = ts.expire[:m]
        self.env_seed[e] = seed
        self.rkey[e] = np.uint64(radio_key(int(seed)))
        for a in (self.vel, self.kick, self.cmd, self.target):
            a[e] = 0.0
        self.cmd_q[:, e] = 0.0
        self.alive[e] = True
        self.contact_aa[e] = False
        self.contact_ao[e] = False
        self.ev_aa[e] = self.ev_ao[e] = 0
        self.hit_i[e] = 0
        self.dwell[e] = 0.0
        self.serviced_t[e] = -1.0
        self.serviced_by[e] = -1
        self.known[e] = False
        self.done[e] = False
        self.seen[e] = -np.inf
        self.tgt_task[e] = -1
        self.has_tgt[e] = False
        self.dw_since[e] = -1.0
        self.nb_tick[e] = -1
        self.nb_tgt[e] = np.nan
        self.lagq[:, e] = -1
        self.hb_tick[:, e] = -10
        self.seq[e] = 0
        self.k[e] = 0
        self.die_at[e] = -1
        self._noise(np.array([e]))
        beliefs_own(self.now(), self.alive, self.pos, self.fix, self.task_xy, self.arrive,
                    self.expire, self.M, self.sense_r, self.known, self.seen,
                    self.cover.sensor_r, self.cover.cell)

    def stagger(self) -> None:
        """Start each env's first episode at a random decision (those episodes are marked
        ``partial``): the envs' episode ends decorrelate."""
        d = self.decide_every
        self.k[:] = self.rng.integers(0, self.spec.ticks // d, self.E) * d
        self.k0[:] = self.k

    def _noise(self, envs) -> None:
        E_ = len(envs)
        z = self.rng.standard_normal((E_, self.N, 4))
        self.fix[envs] = self.pos[envs] + z[..., :2] * self.prm[envs, None, P["gps_sigma"], None]
        self.fix_v[envs] = self.vel[envs] + z[..., 2:] * self.prm[envs, None, P["vel_sigma"], None]

    # -- what the agents see and may choose
    def open_known(self) -> np.ndarray:
        """(E, N, M) tasks each agent believes open: known, not believed done, not past due."""
        now = self.now()
        return self.known & ~self.done & (self.expire[:, None, :] >= now[:, None, None])

    def decide_inputs(self) -> macro.DecideInputs:
        E, N, M = self.E, self.N, self.M
        B = E * N
        now = self.now()
        ok = self.open_known().reshape(B, M)
        # each agent's open known tasks, compacted to the most any agent has (often a few
        # of the M slots): the same candidates, far smaller arrays
        k = max(1, int(ok.sum(1).max()))
        cols = np.argsort(~ok, axis=1, kind="stable")[:, :k]             # (B, k) slots
        rows = np.arange(B)[:, None]
        env = np.repeat(np.arange(E), N)[:, None]
        ok = ok[rows, cols]
        txy = self.task_xy[env, cols]
        due = self.expire[env, cols]
        serv = self.service[env, cols]
        tid = cols
        t_rep = np.repeat(now, N)
        heard = self.nb_tick >= 0
        heard &= ~np.eye(N, dtype=bool)[None]
        heard &= self.alive[:, :, None]
        rel = self.nb_pos - self.fix[:, :, None, :]
        tgt = self.nb_tgt - self.fix[:, :, None, :]
        age = np.where(heard, np.maximum(0.0, now[:, None, None] - self.nb_sent), 0.0)
        return macro.decide_inputs(self.macro, self.fix.reshape(B, 2), self.fix_v.reshape(B, 2),
                                   t_rep, t_rep, txy, due, serv, tid, ok,
                                   self.seen.reshape(B, *self.seen.shape[2:]),
                                   rel.reshape(B, N, 2), tgt.reshape(B, N, 2),
                                   age.reshape(B, N), heard.reshape(B, N),
                                   agent_id=np.tile(np.arange(N), E))

    def acting(self) -> np.ndarray:
        """(E, N): who decides now (alive, and not servicing a task)."""
        return self.alive & ~((self.dw_since >= 0) & (self.tgt_task >= 0))

    def apply(self, inp: macro.DecideInputs, actions: np.ndarray) -> None:
        """Set the choices of the acting agents (others keep theirs)."""
        E, N = self.E, self.N
        a = np.asarray(actions, dtype=np.int64).reshape(E * N)
        act = self.acting().reshape(-1)
        b = np.arange(E * N)
        tgt = inp.target[b, a].reshape(E, N, 2)
        tid = inp.task_id[b, a].reshape(E, N)
        hold = (a == macro.HOLD).reshape(E, N)
        act = act.reshape(E, N)
        self.dw_since = np.where(act & (tid != self.tgt_task), -1.0, self.dw_since)
        self.target = np.where(act[..., None], tgt, self.target)
        self.tgt_task = np.where(act, tid, self.tgt_task)
        self.has_tgt = np.where(act, ~hold, self.has_tgt)
        if len(self.corners):
            route(self.target, act & ~hold, self.corners, self.corner_dist, self.edges,
                  self.owner, self.n_poly, self._pad, self.via)

    # -- one decision period
    def step(self, inp: macro.DecideInputs, actions: np.ndarray) -> dict:
        """Fly the acting agents' choices for one decision period. Returns ``reward`` (E,)
        tasks serviced in time by the team in this period, ``own`` (E, N) tasks each agent
        serviced, ``done`` (E,) episodes that ended (reset here), and ``episodes``."""
        self.apply(inp, actions)
        spec, ph = self.spec, self.spec.phys
        E, N = self.E, self.N
        reward = np.zeros(E)
        own = np.zeros((E, N))
        for _ in range(self.decide_every):
            now = self.now()
            fly(now, self.alive, self.fix, self.pos, self.target, self.tgt_task, self.has_tgt,
                self.task_xy, self.service, self.expire, self.known, self.done, self.dw_since,
                self.corners, self.via, self.edges, self.owner, self.n_poly, self.radius,
                float(spec.speed), spec.tasks.service_tol, self.cmd, self.served_own)
            # heartbeats: the fix and the current target, gossip on the agent's schedule
            s = self.kg % MAX_LAG
            self.hb_pos[s] = self.fix
            self.hb_tgt[s] = np.where(self.has_tgt[..., None], self.target, self.fix)
            self.hb_t[s] = now[:, None]
            radio_send(self.kg, self.alive, self.pos, self.prm, self.ranges,
                       float(spec.radio.range), spec.period, self.rkey, self.seq, self.lagq,
                       self.hb_tick)
            self.cmd_q = np.roll(self.cmd_q, 1, axis=0)
            self.cmd_q[0] = np.where(self.alive[..., None], self.cmd, 0.0)
            ks = self.prm[:, P["kick"]]
            if np.any(ks > 0):
                self.kick = self.rng.standard_normal((E, N, 2)) * ks[:, None, None]
            physics(self.pos, self.vel, self.cmd_q, self.lag, self.alive, self.prm, self.body,
                    ph.mass, ph.drag, spec.arena[0], spec.arena[1], self.edges, self.owner,
                    self.n_poly, 1.0 / ph.hz, spec.n_sub, self.kick, self.contact_aa,
                    self.contact_ao, self.ev_aa, self.ev_ao, self.hit_i)
            t1 = ((self.k + 1) * spec.n_sub) * (1.0 / ph.hz)
            judge_tasks(t1, spec.period, self.alive, self.pos, self.task_xy, self.arrive,
                        self.expire, self.service, self.able, self.M, spec.tasks.service_tol,
                        self.dwell, self.serviced_t, self.serviced_by, self.new_serviced,
                        self.serv_i, self.violated)
            reward += self.new_serviced
            own += self.serv_i
            self.k += 1
            self.kg += 1
            dead = self.die_at == self.k[:, None]
            if dead.any():
                self.alive &= ~dead
                self.has_tgt &= ~dead
            self._noise(np.arange(E))
            ok = self.open_known()
            deliver(self.kg, self.now(), self.alive, self.lagq, self.hb_tick, self.hb_pos,
                    self.hb_tgt, self.hb_t, self.nb_tick, self.nb_heard, self.nb_pos,
                    self.nb_tgt, self.nb_sent, self.known, self.done, self.seen, ok,
                    self.timeout_ticks, self.cover.sensor_r, self.cover.cell, SHARE_WINDOW_S,
                    GOSSIP_EVERY, SHARE_EVERY)
            beliefs_own(self.now(), self.alive, self.pos, self.fix, self.task_xy, self.arrive,
                        self.expire, self.M, self.sense_r, self.known, self.seen,
                        self.cover.sensor_r, self.cover.cell)
        done = self.k >= spec.ticks
        eps = []
        for e in np.nonzero(done)[0]:
            eps.append(self.score(int(e)))
        if done.any():
            self.reset(np.nonzero(done)[0])
        return {"reward": reward, "own": own, "done": done, "episodes": eps}

    def score(self, e: int) -> dict:
        """Env e's episode as the world's ``tasks`` section scores it."""
        end = self.now()[e]
        real = np.isfinite(self.arrive[e]) & (self.arrive[e] <= end)
        served = real & (self.serviced_t[e] >= 0)
        waits = (self.serviced_t[e] - self.arrive[e])[served]
        n = int(real.sum())
        return {"env": e, "seed": int(self.env_seed[e]), "partial": bool(self.k0[e] > 0),
                "arrived": n, "serviced_in_time": int(served.sum()),
                "completion": float(served.sum() / n) if n else None,
                "wait_p50_s": float(np.median(waits)) if len(waits) else None,
                "hits_aa": int(self.ev_aa[e]), "hits_ao": int(self.ev_ao[e]),
                "dropped": int(self.dropped[e])}

    # -- the critic's view (CTDE)
    STATE_TASKS = 16

    def state(self, obs: np.ndarray) -> np.ndarray:
        """(E, N, S) agent-specific global state: the agent's own observation, every agent's
        true position, velocity and target (by id), the STATE_TASKS open tasks nearest their
        deadline (position, time left, known by anyone), and the episode's time."""
        E, N = self.E, self.N
        w, h = self.spec.arena
        now = self.now()
        agents = np.concatenate([
            self.pos[..., :1] / w * 2 - 1, self.pos[..., 1:] / h * 2 - 1,
            self.vel / self.spec.speed,
            np.where(self.has_tgt[..., None], (self.target - self.pos) / np.array([w, h]), 0.0),
            self.alive[..., None].astype(float)], axis=-1).reshape(E, -1)
        open_ = task_open(self.arrive, self.expire, now[:, None]) & (self.serviced_t < 0)
        left = np.where(open_, self.expire - now[:, None], np.inf)
        order = np.argsort(left, axis=1)[:, :self.STATE_TASKS]
        eb = np.arange(E)[:, None]
        sel = open_[eb, order]
        anyone = self.known.any(1)[eb, order]
        txy = self.task_xy[eb, order]
        tasks = np.concatenate([
            txy[..., :1] / w * 2 - 1, txy[..., 1:] / h * 2 - 1,
            np.clip(left[eb, order] / self.macro.deadline, 0, 3)[..., None],
            anyone[..., None].astype(float), sel[..., None].astype(float)], axis=-1)
        tasks = np.where(sel[..., None], tasks, 0.0).reshape(E, -1)
        if order.shape[1] < self.STATE_TASKS:          # fewer task slots than the state holds
            tasks = np.pad(tasks, ((0, 0), (0, (self.STATE_TASKS - order.shape[1]) * 5)))
        glob = np.concatenate([agents, tasks, (now / self.spec.horizon)[:, None]], axis=-1)
        return np.concatenate([obs.reshape(E, N, -1),
                               np.broadcast_to(glob[:, None], (E, N, glob.shape[-1]))],
                              axis=-1).astype(np.float32)

    @property
    def state_dim(self) -> int:
        return macro.OBS_DIM + self.N * 7 + self.STATE_TASKS * 5 + 1
