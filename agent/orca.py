"""ORCA: optimal reciprocal collision avoidance (van den Berg, Guy, Lin, Manocha 2011,
"Reciprocal n-body collision avoidance"), one agent's decision from its own local view.

Why: no planner routes the swarm. Each agent takes the neighbours it *heard* over the radio
(stale, lossy: positions are extrapolated by the packet's age) and the obstacles its range
scan *sees*, turns each into a half-plane of permitted velocities (an ORCA line: the agent
takes half the responsibility for a neighbour, all of it for a static obstacle), and picks
the velocity closest to its preferred one inside all of them: a 2-D linear program
(``linear_program1/2`` as in RVO2's ``linearProgram1/2``), with RVO2's fallback
``linear_program3`` when the half-planes have no common point (it then minimises the
largest violation of the agent lines, keeping the obstacle lines hard).

The geometry is plain floats on tuples (no numpy: a decision is ~a hundred tiny operations,
where numpy's per-call overhead would dominate). Lines are ``(px, py, dx, dy)``: a point on
the line and its unit direction; the permitted side is to the *left* of the direction.

The world's drones are not RVO2's ideal discs: they track the commanded velocity with a lag
(``tau``, bounded acceleration), their sensors are noisy and the radio adds delay. So the
behaviour (``OrcaMode``) inflates the radius, lengthens the collision-resolution time step
to the motor's time constant, and adds a tiny seeded bias to the preferred velocity so
symmetric set-ups (antipodal swaps) do not deadlock.
"""

from __future__ import annotations

import math
import time

EPS = 1e-5

Line = tuple[float, float, float, float]


def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


# ------------------------------------------------------------------------------ ORCA lines
def orca_line(rel_px: float, rel_py: float, rel_vx: float, rel_vy: float, combined_r: float,
              inv_horizon: float, inv_step: float, vx: float, vy: float,
              share: float = 0.5) -> Line:
    """The ORCA half-plane for one other body.

    ``rel_p`` = other's position - ours, ``rel_v`` = our velocity - other's (both as the agent
    believes them), ``combined_r`` = sum of the radii, horizons as inverses (1/tau), ``v`` our
    current velocity. ``share`` is our part of the avoidance: 0.5 between two ORCA agents
    (reciprocal), 1.0 against a static obstacle or a body that does not avoid us.
    """
    dist_sq = rel_px * rel_px + rel_py * rel_py
    r_sq = combined_r * combined_r
    if dist_sq > r_sq:
        # no collision yet: vector from the cut-off circle's centre to the relative velocity
        wx, wy = rel_vx - inv_horizon * rel_px, rel_vy - inv_horizon * rel_py
        w_sq = wx * wx + wy * wy
        dot1 = wx * rel_px + wy * rel_py
        if dot1 < 0.0 and dot1 * dot1 > r_sq * w_sq:
            # project on the cut-off circle
            w_len = math.sqrt(w_sq)
            ux_, uy_ = wx / w_len, wy / w_len
            dx, dy = uy_, -ux_
            s = combined_r * inv_horizon - w_len
            ux, uy = s * ux_, s * uy_
        else:
            # project on a leg of the truncated cone
            leg = math.sqrt(dist_sq - r_sq)
            if _det(rel_px, rel_py, wx, wy) > 0.0:      # left leg
                dx = (rel_px * leg - rel_py * combined_r) / dist_sq
                dy = (rel_px * combined_r + rel_py * leg) / dist_sq
            else:                                        # right leg
                dx = -(rel_px * leg + rel_py * combined_r) / dist_sq
                dy = -(-rel_px * combined_r + rel_py * leg) / dist_sq
            dot2 = rel_vx * dx + rel_vy * dy
            ux, uy = dot2 * dx - rel_vx, dot2 * dy - rel_vy
    else:
        # already overlapping: leave the overlap within one step (cut-off circle of 1/step)
        wx, wy = rel_vx - inv_step * rel_px, rel_vy - inv_step * rel_py
        w_len = math.hypot(wx, wy)
        if w_len < EPS:                     # same point, same velocity: any direction
            wx, wy, w_len = 1.0, 0.0, 1.0
        ux_, uy_ = wx / w_len, wy / w_len
        dx, dy = uy_, -ux_
        s = combined_r * inv_step - w_len
        ux, uy = s * ux_, s * uy_
    return (vx + share * ux, vy + share * uy, dx, dy)


# ------------------------------------------------------------------------ linear programs
def linear_program1(lines: list[Line], line_no: int, radius: float, opt_x: float,
                    opt_y: float, direction_opt: bool) -> tuple[float, float] | None:
    """Optimum on line ``line_no`` subject to lines ``0..line_no-1`` and the speed circle;
    None if that part of the line is empty (RVO2 linearProgram1)."""
    px, py, dx, dy = lines[line_no]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return None                          # the speed circle misses this line
    sq = math.sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for i in range(line_no):
        qx, qy, ex, ey = lines[i]
        denom = _det(dx, dy, ex, ey)
        numer = _det(ex, ey, px - qx, py - qy)
        if abs(denom) <= EPS:
            if numer < 0.0:
                return None                  # parallel and on the wrong side
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)        # line i bounds on the right
        else:
            t_left = max(t_left, t)          # line i bounds on the left
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if opt_x * dx + opt_y * dy > 0.0 else t_left
    else:
        t = dx * (opt_x - px) + dy * (opt_y - py)
        t = t_left if t < t_left else (t_right if t > t_right else t)
    return (px + t * dx, py + t * dy)


def linear_program2(lines: list[Line], radius: float, opt_x: float, opt_y: float,
                    direction_opt: bool) -> tuple[int, float, float]:
    """Closest point to the optimum inside all half-planes and the speed circle
    (RVO2 linearProgram2). Returns (index of the first line that failed, or len(lines);
    the result so far)."""
    if direction_opt:
        rx, ry = opt_x * radius, opt_y * radius          # opt is a unit direction here
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        n = math.hypot(opt_x, opt_y)
        rx, ry = opt_x / n * radius, opt_y / n * radius
    else:
        rx, ry = opt_x, opt_y
    for i, (px, py, dx, dy) in enumerate(lines):
        if _det(dx, dy, px - rx, py - ry) > 0.0:        # result violates line i
            r = linear_program1(lines, i, radius, opt_x, opt_y, direction_opt)
            if r is None:
                return i, rx, ry
            rx, ry = r
    return len(lines), rx, ry


def linear_program3(lines: list[Line], n_obst: int, begin: int, radius: float,
                    rx: float, ry: float) -> tuple[float, float]:
    """Infeasible fallback (RVO2 linearProgram3): keep the first ``n_obst`` (obstacle) lines
    hard and find the velocity that minimises the largest penetration of the others."""
    distance = 0.0
    for i in range(begin, len(lines)):
        pix, piy, dix, diy = lines[i]
        if _det(dix, diy, pix - rx, piy - ry) > distance:
            proj = list(lines[:n_obst])
            for j in range(n_obst, i):
                pjx, pjy, djx, djy = lines[j]
                det = _det(dix, diy, djx, djy)
                if abs(det) <= EPS:
                    if dix * djx + diy * djy > 0.0:
                        continue                       # parallel, same direction
                    qx, qy = 0.5 * (pix + pjx), 0.5 * (piy + pjy)   # opposite: midway
                else:
                    t = _det(djx, djy, pix - pjx, piy - pjy) / det
                    qx, qy = pix + t * dix, piy + t * diy
                ex, ey = djx - dix, djy - diy
                n = math.hypot(ex, ey)
                if n < EPS:
                    continue
                proj.append((qx, qy, ex / n, ey / n))
            fail, nx, ny = linear_program2(proj, radius, -diy, dix, True)
            if fail >= len(proj):
                rx, ry = nx, ny
            distance = _det(dix, diy, pix - rx, piy - ry)
    return rx, ry


def solve(lines: list[Line], n_obst: int, radius: float, pref_x: float,
          pref_y: float) -> tuple[float, float, bool]:
    """The velocity closest to ``pref`` permitted by all lines within speed ``radius``;
    the flag says whether the program was feasible (False: the lp3 fallback answered)."""
    fail, rx, ry = linear_program2(lines, radius, pref_x, pref_y, False)
    if fail < len(lines):
        rx, ry = linear_program3(lines, n_obst, fail, radius, rx, ry)
        return rx, ry, False
    return rx, ry, True


# ---------------------------------------------------------------- one agent's full decision
def orca_velocity(px: float, py: float, vx: float, vy: float, pref_x: float, pref_y: float,
                  radius: float, max_speed: float, neighbours, obstacles, *,
                  horizon: float = 2.0, horizon_obst: float = 1.0, step: float = 0.25,
                  ) -> tuple[float, float, bool]:
    """ORCA for one agent at ``p`` with velocity ``v`` wanting ``pref``.

    ``neighbours``: iterable of (x, y, vx, vy, radius, share) of other agents as believed now;
    ``obstacles``: iterable of (x, y, radius) static points (scan hits), each avoided with
    full responsibility. Returns (vx, vy, feasible).
    """
    inv_h, inv_ho, inv_s = 1.0 / horizon, 1.0 / horizon_obst, 1.0 / step
    lines: list[Line] = []
    for ox, oy, orad in obstacles:
        lines.append(orca_line(ox - px, oy - py, vx, vy, radius + orad, inv_ho, inv_s,
                               vx, vy, 1.0))
    n_obst = len(lines)
    for nx, ny, nvx, nvy, nrad, share in neighbours:
        lines.append(orca_line(nx - px, ny - py, vx - nvx, vy - nvy, radius + nrad, inv_h,
                               inv_s, vx, vy, share))
    return solve(lines, n_obst, max_speed, pref_x, pref_y)


def contact_guard(px: float, py: float, vx: float, vy: float, neighbours, body_r: float,
                  guard: float, t_close: float, share: float = 0.5) -> tuple[float, float]:
    """Last resort under ORCA: against each neighbour closer than ``guard`` (edge to edge,
    physical radii), cap the speed at which we close on it so the gap cannot shut within
    ``t_close`` (our ``share`` of it; the neighbour's guard takes the rest). ORCA's own
    lines are soft when the program is infeasible (a compressed crowd): this keeps the
    bodies apart there. ``neighbours``: (x, y, vx, vy) as believed now."""
    for nx, ny, nvx, nvy in neighbours:
        dx, dy = nx - px, ny - py
        d = math.hypot(dx, dy)
        gap = d - 2.0 * body_r
        if gap >= guard or d < 1e-6:
            continue
        ux, uy = dx / d, dy / d
        closing = (vx - nvx) * ux + (vy - nvy) * uy
        allowed = max(0.0, gap) / t_close
        if closing > allowed:
            cut = share * (closing - allowed) if gap > 0.0 else closing - allowed
            vx, vy = vx - cut * ux, vy - cut * uy
    return vx, vy


# ------------------------------------------------------------------ from the agent's senses
def scan_obstacles(scan, scan_range: float, radius: float, neighbours_rel,
                   ignore_r: float, join: float = 1.2, spacing: float = 0.25
                   ) -> list[tuple[float, float, float]]:
    """Static obstacles (relative x, y, radius 0) from a world-frame range scan.

    A ray's hit lies at ``(d + radius)`` along its angle (the scan reports free distance from
    the agent's edge). Hits of adjacent rays closer than ``join`` are taken to be one surface
    and the segment between them is filled with points every ``spacing`` m (8 rays alone leave
    gaps a drone fits through). Hits within ``ignore_r`` of a heard neighbour's believed
    position are that neighbour, avoided reciprocally instead (``neighbours_rel``: relative
    (x, y) of the neighbours)."""
    n = len(scan)
    hits: list[tuple[float, float] | None] = []
    for k, d in enumerate(scan):
        if d >= scan_range - 1e-6:
            hits.append(None)
            continue
        a = 2.0 * math.pi * k / n
        r = d + radius
        hx, hy = r * math.cos(a), r * math.sin(a)
        if any((hx - qx) ** 2 + (hy - qy) ** 2 < ignore_r * ignore_r for qx, qy in neighbours_rel):
            hits.append(None)
            continue
        hits.append((hx, hy))
    out: list[tuple[float, float, float]] = []
    for k in range(n):
        h = hits[k]
        if h is None:
            continue
        out.append((h[0], h[1], 0.0))
        g = hits[(k + 1) % n]
        if g is None or n < 3:
            continue
        gap = math.hypot(g[0] - h[0], g[1] - h[1])
        if gap < join:
            m = int(gap / spacing)
            for s in range(1, m + 1):
                f = s / (m + 1)
                out.append((h[0] + f * (g[0] - h[0]), h[1] + f * (g[1] - h[1]), 0.0))
    return out


class SurfaceMemory:
    """Scan hits remembered for ``keep_s`` seconds in the world frame (one per ``cell``).

    Why: eight rays see a convex corner only when one happens to point at it; a drone
    sliding past an obstacle sees its faces, then nothing at the corner it is about to round
    (measured: every agent-obstacle contact of the mission was at a corner). Hits seen from
    the last positions fill that in. Points near a neighbour heard now are dropped (a drone
    the scan saw before its heartbeat arrived is not a wall)."""

    def __init__(self, keep_s: float = 2.0, cell: float = 0.1, max_points: int = 600):
        self.keep_s, self.cell, self.max_points = keep_s, cell, max_points
        self.points: dict[tuple[int, int], tuple[float, float, float]] = {}

    def update(self, now: float, hits_world, neighbours_world, ignore_r: float,
               x: float, y: float, reach: float) -> list[tuple[float, float, float]]:
        """Add this tick's hits; return the remembered points within ``reach`` of (x, y)
        as (x, y, 0.0) obstacle points."""
        c = self.cell
        pts = self.points
        for hx, hy, _ in hits_world:
            pts[(int(math.floor(hx / c)), int(math.floor(hy / c)))] = (hx, hy, now)
        old = now - self.keep_s
        r2, i2 = reach * reach, ignore_r * ignore_r
        out = []
        drop = []
        for key, (px, py, t) in pts.items():
            if t < old or any((px - qx) ** 2 + (py - qy) ** 2 < i2 for qx, qy in neighbours_world):
                drop.append(key)
            elif (px - x) ** 2 + (py - y) ** 2 < r2:
                out.append((px, py, 0.0))
        for key in drop:
            del pts[key]
        if len(pts) > self.max_points:           # keep the newest
            for key, _ in sorted(pts.items(), key=lambda kv: kv[1][2])[:len(pts) - self.max_points]:
                del pts[key]
        return out


def nearest(points, k: int) -> list:
    """The k points (tuples starting with relative x, y) closest to the origin."""
    if len(points) <= k:
        return list(points)
    return sorted(points, key=lambda p: p[0] * p[0] + p[1] * p[1])[:k]


def preferred_velocity(px: float, py: float, goal, vmax: float, accel: float,
                       side: float = 0.0) -> tuple[float, float]:
    """Straight at the goal at cruise speed, slowing so the drone can stop on it
    (v <= sqrt(a d)), plus ``side`` m/s to the *right* of the goal direction while far from
    it: the symmetry breaker. A fixed random bias direction per agent can still lock a
    crowd in the centre of an antipodal swap; "everybody keeps a little right" turns the
    jam into a roundabout (measured in tests/test_orca.py)."""
    if goal is None:
        return 0.0, 0.0
    dx, dy = goal[0] - px, goal[1] - py
    d = math.hypot(dx, dy)
    if d < 1e-6:
        return 0.0, 0.0
    s = min(vmax, math.sqrt(accel * d), 2.0 * d)
    ux, uy = dx / d, dy / d
    b = side if d > 0.5 else 0.0
    return s * ux + b * uy, s * uy - b * ux


# ---------------------------------------------------------------------------- behaviours
class OrcaMode:
    """Agent behaviour ``orca``: go to the mission goal, avoiding what it hears and senses.

    It decides from its own filtered state (``PoseFilter``: fixes blended into a prediction
    from its commands), which the heartbeat broadcasts (``Decision.est``).

    Parameters (mission ``params``, defaults here): ``orca_margin`` base radius inflation (m),
    ``orca_margin_speed`` / ``orca_margin_rel`` (s: inflation per m/s of own / relative
    speed), ``orca_filter`` (false: decide from the raw fixes), ``orca_guard`` (m, 0 = off) /
    ``orca_guard_t`` (s) the contact guard, ``orca_memory_s`` (s: scan hits remembered,
    ``SurfaceMemory``), ``orca_obstacle_pad`` (m: radius of a sensed surface point),
    ``orca_horizon`` /
    ``orca_horizon_obst`` (s),
    ``orca_neighbours`` (nearest k considered), ``orca_bias`` (m/s keep-right symmetry
    breaker, scaled per agent by a seeded factor in [0.5, 1.5]).

    ``report()`` (Status ext ``orca``) gives the decision count, how many fell back to the
    infeasible program, the neighbours considered and the decision time measured here in
    the agent process (p50/p99/max ms): the world puts it into the summary.
    """

    # The margin is what the drones' *uncertainty* adds to their radius, and it grows with
    # speed: the estimate (agent/estimator.py) leaves ~2 cm of position noise; the motor's lag
    # and the radio's delay leave an error that scales with how fast we move (MARGIN_SPEED s
    # per m/s of our speed) and how fast a neighbour closes (MARGIN_REL s per m/s of the
    # relative speed, added to the pair). A flat 0.1 m (the first version) kept 0.12 m gaps
    # but at the packing of `dense` the margin, not the drones, filled the arena: drones
    # crept past each other and the last arrival took 2.1x the centralized planner's.
    # Chosen in an in-process replica of the world (bench/orca_replica.py: pymunk, sensor
    # noise, 55 ms delay, 10 % loss) over dense seeds 0-15 and antipodal-24 seeds 0-7
    # (bench/avoidance.py has the real-mesh figures).
    MARGIN = 0.03       # m: base inflation (filtered position noise, both sides)
    MARGIN_SPEED = 0.04  # s: extra inflation per m/s of our own speed
    MARGIN_REL = 0.03   # s: extra combined radius per m/s of relative speed (each side)
    HORIZON = 1.5       # s
    # contact guard (``contact_guard``): within 0.1 m edge to edge, close no faster than the
    # gap shuts in 0.75 s (three motor time constants). With the thin margins above, the
    # replica's antipodal-24 roundabout grazed once in 8 seeds (-0.001 m) where the program
    # was infeasible; with the guard its closest gap was 0.016 m, dense unchanged
    GUARD = 0.1         # m
    GUARD_T = 0.75      # s
    HORIZON_OBST = 1.0  # s
    STEP = 0.25         # s: overlap resolution at the motor's time constant, not 1/rate
    K = 10              # nearest neighbours considered
    BIAS = 0.1          # m/s to the right of the goal direction
    ACCEL = 3.0         # m/s^2 for the stopping profile (the world's accel_max)
    TAU = 0.25          # s: the motor's velocity time constant (the drone's spec)
    MAX_AGE = 0.5       # s: older heartbeats are not extrapolated further than this
    # a neighbour heard late is a bigger disc: its radius grows by its report's staleness
    # (age beyond the channel delay and one own period) times its top speed, capped. Late or
    # lost packets then cost speed (wider berths), never a collision with where it really is
    STALE_CAP = 1.0     # m
    # our own lateness counts the same way: when our ticks come late (a starved CPU), our
    # last command ran longer than planned and the neighbours extrapolate us from older
    # news, so our own disc grows by how late our recent ticks were times our speed
    LATE_WINDOW = 20    # ticks over which the worst lateness is remembered
    MEMORY_S = 0.0      # s: scan hits remembered (SurfaceMemory; 0 = this tick's only)
    MEMORY_REACH = 2.0  # m: remembered hits farther than this are not considered
    OBSTACLE_PAD = 0.0  # m: radius given to each sensed surface point

    def __init__(self, agent_id: int, rng=None):
        from agent.modes import Decision          # late: agent.modes registers this class
        self._decision = Decision
        # rng None: used as a guard under another behaviour, which brings its own preference
        self.bias_scale = float(rng.uniform(0.5, 1.5)) if rng is not None else 1.0
        from agent.estimator import PoseFilter
        self.filter = PoseFilter(tau=self.TAU, accel=self.ACCEL)
        self.command = (0.0, 0.0)
        self.memory = None                # SurfaceMemory when asked for (orca_memory_s > 0)
        self.heading = 0.0
        self.infeasible = 0
        self.guarded = 0
        self.decisions = 0
        self.max_neighbours = 0
        self.ms: list[float] = []       # decision wall times since the last report (ms)
        self.cpu_ms: list[float] = []   # the same decisions' thread CPU time (no preemption)
        self.ms_k: list[float] = []     # wall times of decisions with >= K neighbours
        self._k = 0
        self._last_now: float | None = None
        self._late: list[float] = []    # recent tick lateness beyond one period (s)

    def report(self) -> dict:
        def pct(xs, f):
            return round(xs[min(len(xs) - 1, int(f * len(xs)))], 4)
        ms, cpu, mk = sorted(self.ms), sorted(self.cpu_ms), sorted(self.ms_k)
        self.ms, self.cpu_ms, self.ms_k = [], [], []
        out = {"decisions": self.decisions, "infeasible": self.infeasible,
               "guarded": self.guarded,
               "max_neighbours": self.max_neighbours, "n_ms": len(ms)}
        if ms:
            out.update(ms_p50=pct(ms, 0.5), ms_p99=pct(ms, 0.99), ms_max=round(ms[-1], 4),
                       cpu_p50=pct(cpu, 0.5), cpu_p99=pct(cpu, 0.99))
        if mk:
            out.update(n_k=len(mk), k_ms_p50=pct(mk, 0.5), k_ms_p99=pct(mk, 0.99))
        return {"orca": out}

    def step(self, v):
        t0, c0 = time.perf_counter(), time.thread_time()
        d = self._step(v)
        self._time(t0, c0)
        return d

    def _time(self, t0: float, c0: float) -> None:
        if len(self.ms) < 4096:
            ms = (time.perf_counter() - t0) * 1000.0
            self.ms.append(ms)
            self.cpu_ms.append((time.thread_time() - c0) * 1000.0)
            if self._k >= self.K:
                self.ms_k.append(ms)

    def _step(self, v):
        m = v.mission
        x, y, vx, vy = self.estimate(v)
        b = float(m.params.get("orca_bias", self.BIAS))
        pref = preferred_velocity(x, y, m.goal, m.vmax, self.ACCEL, b * self.bias_scale)
        ovx, ovy = self.avoid(v, x, y, vx, vy, pref)
        if math.hypot(ovx, ovy) > 1e-3:
            self.heading = math.atan2(ovy, ovx)
        return self._decision(ovx, ovy, self.heading, est=(x, y, vx, vy))

    def estimate(self, v) -> tuple[float, float, float, float]:
        """Own (x, y, vx, vy): filtered from the fix and the last command (or the raw fix)."""
        if v.mission.params.get("orca_filter", True):
            return self.filter.update(v.now, (v.x, v.y, v.vx, v.vy), self.command)
        return v.x, v.y, v.vx, v.vy       # raw fixes (the first version's behaviour)

    def avoid(self, v, x, y, vx, vy, pref) -> tuple[float, float]:
        """The velocity to fly: ORCA round the heard neighbours and the sensed surfaces,
        closest to ``pref``, then the contact guard. Remembers it as the command the
        filter predicts from."""
        m = v.mission
        p = m.params
        keep = float(p.get("orca_memory_s", self.MEMORY_S))
        if keep > 0 and self.memory is None:
            self.memory = SurfaceMemory(keep)
        speed = math.hypot(vx, vy)
        margin = (float(p.get("orca_margin", self.MARGIN))
                  + float(p.get("orca_margin_speed", self.MARGIN_SPEED)) * speed
                  + min(self.STALE_CAP, self.lateness(v.now, v.period) * speed))
        r = m.radius + margin
        nbrs = []
        rel = []
        vmax_other = m.vmax
        for n in v.neighbours.values():
            age = min(self.MAX_AGE, max(0.0, v.now - n.sent_t))
            nx, ny = n.x + n.vx * age, n.y + n.vy * age
            stale = min(self.STALE_CAP, n.staleness(v.now, v.period) * vmax_other)
            rel.append((nx - x, ny - y, n.vx, n.vy, stale))
        near = nearest(rel, int(p.get("orca_neighbours", self.K)))
        self.max_neighbours = max(self.max_neighbours, len(near))
        self._k = len(near)
        k_rel = float(p.get("orca_margin_rel", self.MARGIN_REL))
        for dx, dy, nvx, nvy, stale in near:
            nr = r + 2.0 * k_rel * math.hypot(vx - nvx, vy - nvy) + stale
            nbrs.append((x + dx, y + dy, nvx, nvy, nr, 0.5))
        ignore_r = m.radius + margin + 0.15
        obst = scan_obstacles(v.scan, v.scan_range, m.radius, [(q[0], q[1]) for q in rel],
                              ignore_r=ignore_r)                 # relative to us
        if self.memory is not None:
            seen = self.memory.update(v.now, [(x + ox, y + oy, 0.0) for ox, oy, _ in obst],
                                      [(x + q[0], y + q[1]) for q in rel], ignore_r, x, y,
                                      self.MEMORY_REACH)
            obst = [(ox - x, oy - y, 0.0) for ox, oy, _ in seen]
        pad = float(p.get("orca_obstacle_pad", self.OBSTACLE_PAD))
        obst = [(x + ox, y + oy, orad + pad) for ox, oy, orad in nearest(obst, 12)]
        ovx, ovy, ok = orca_velocity(x, y, vx, vy, pref[0], pref[1], r, m.vmax, nbrs,
                                     obst, horizon=float(p.get("orca_horizon", self.HORIZON)),
                                     horizon_obst=float(p.get("orca_horizon_obst",
                                                              self.HORIZON_OBST)),
                                     step=self.STEP)
        gd = float(p.get("orca_guard", self.GUARD))
        if gd > 0:
            g = contact_guard(x, y, ovx, ovy, [(x + q[0], y + q[1], q[2], q[3]) for q in near],
                              m.radius, gd, float(p.get("orca_guard_t", self.GUARD_T)))
            if g != (ovx, ovy):
                self.guarded += 1
                ovx, ovy = g
        self.decisions += 1
        if not ok:
            self.infeasible += 1
        self.command = (ovx, ovy)
        return ovx, ovy

    def lateness(self, now: float, period: float) -> float:
        """The worst delay of our recent ticks beyond one control period (s)."""
        if self._last_now is not None:
            self._late.append(max(0.0, now - self._last_now - period))
            del self._late[:-self.LATE_WINDOW]
        self._last_now = now
        return max(self._late) if self._late else 0.0

    def guard_velocity(self, v, pref_x: float, pref_y: float):
        """For other behaviours (the mission): fly ``pref`` through ``avoid``, timed like
        ``step``. Returns (vx, vy, est)."""
        t0, c0 = time.perf_counter(), time.thread_time()
        x, y, vx, vy = self.estimate(v)
        ovx, ovy = self.avoid(v, x, y, vx, vy, (pref_x, pref_y))
        self._time(t0, c0)
        return ovx, ovy, (x, y, vx, vy)


class Direct:
    """Agent behaviour ``direct``: the no-avoidance baseline. Straight at the goal with the
    same speed profile as ``orca`` and nothing else, so the judge has collisions to catch."""

    def __init__(self, agent_id: int, rng):
        from agent.modes import Decision
        self._decision = Decision
        self.heading = 0.0

    def step(self, v):
        m = v.mission
        vx, vy = preferred_velocity(v.x, v.y, m.goal, m.vmax, OrcaMode.ACCEL)
        if math.hypot(vx, vy) > 1e-3:
            self.heading = math.atan2(vy, vx)
        return self._decision(vx, vy, self.heading)
