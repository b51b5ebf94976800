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

import numpy as np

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
    bodies apart there. ``neighbours``: (x, y, vx, vy) as believed now, or (x, y, vx, vy,
    radius) where the neighbour's body differs from ours (a team of classes)."""
    for nb in neighbours:
        nx, ny, nvx, nvy = nb[:4]
        dx, dy = nx - px, ny - py
        d = math.hypot(dx, dy)
        gap = (d - 2.0 * body_r if len(nb) < 5 or nb[4] == body_r
               else d - body_r - nb[4])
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
        if not pts:
            return []
        old = now - self.keep_s
        r2, i2 = reach * reach, ignore_r * ignore_r
        keys = list(pts)
        px, py, t = np.array(list(pts.values())).T      # (the same float64 arithmetic)
        drop = t < old
        if len(neighbours_world):
            q = np.asarray(neighbours_world, dtype=float).reshape(-1, 2)
            drop |= (((px[:, None] - q[:, 0]) ** 2 + (py[:, None] - q[:, 1]) ** 2) < i2).any(1)
        near = ~drop & ((px - x) ** 2 + (py - y) ** 2 < r2)
        out = [(px_, py_, 0.0) for px_, py_ in zip(px[near].tolist(), py[near].tolist())]
        for n in np.flatnonzero(drop).tolist():
            del pts[keys[n]]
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
