"""ORCA as pure functions (agent/orca.py): head-on, crossing, an obstacle corner, the
infeasible fallback. The small holonomic simulator here is RVO2's doStep: every agent's new
velocity is computed from the same state first, then all are applied."""

import math

import numpy as np

from agent.orca import (SurfaceMemory, contact_guard, linear_program3, nearest, orca_line, orca_velocity, preferred_velocity,
                        scan_obstacles, solve)

R = 0.25
VMAX = 1.0


def simulate(starts, goals, *, obstacles=(), steps=400, dt=0.1, horizon=2.0, side=None):
    """Holonomic discs running ORCA toward their goals (``side``: each one's keep-right bias,
    m/s); returns (positions per step, feasible decisions, all decisions)."""
    p = np.array(starts, float)
    v = np.zeros_like(p)
    n = len(p)
    track = [p.copy()]
    feasible = total = 0
    for _ in range(steps):
        new_v = np.zeros_like(v)
        for i in range(n):
            b = side[i] if side is not None else 0.0
            pref = preferred_velocity(p[i, 0], p[i, 1], goals[i], VMAX, 3.0, b)
            nb = [(p[j, 0], p[j, 1], v[j, 0], v[j, 1], R, 0.5) for j in range(n) if j != i]
            vx, vy, ok = orca_velocity(p[i, 0], p[i, 1], v[i, 0], v[i, 1], pref[0], pref[1],
                                       R, VMAX, nb, obstacles, horizon=horizon, step=dt)
            new_v[i] = (vx, vy)
            feasible += ok
            total += 1
        v = new_v
        p = p + v * dt
        track.append(p.copy())
    return np.array(track), feasible, total


def min_pair_distance(track):
    n = track.shape[1]
    return min(float(np.min(np.hypot(*(track[:, i] - track[:, j]).T)))
               for i in range(n) for j in range(i + 1, n))


def test_exact_head_on_without_bias_deadlocks_safely():
    """Why the bias exists: a perfectly symmetric pair stops face to face (no contact)."""
    goals = [(4.0, 0.0), (0.0, 0.0)]
    track, _, _ = simulate([(0.0, 0.0), (4.0, 0.0)], goals, steps=120)
    assert min_pair_distance(track) >= 2 * R - 1e-6
    assert math.dist(track[-1, 0], goals[0]) > 1.0
    assert np.all(np.abs(track[:, :, 1]) < 1e-9)             # nobody ever steps aside


def test_head_on_pair_passes_without_contact_and_arrives():
    goals = [(4.0, 0.0), (0.0, 0.0)]
    track, _, _ = simulate([(0.0, 0.0), (4.0, 0.0)], goals, steps=120, side=[0.05, 0.05])
    assert min_pair_distance(track) >= 2 * R - 1e-6
    for i, g in enumerate(goals):
        assert math.dist(track[-1, i], g) < 0.05
    # reciprocal: they sidestep to opposite sides of the line y = 0, by about as much
    y0, y1 = track[:, 0, 1], track[:, 1, 1]
    side0 = y0[np.argmax(np.abs(y0))]
    side1 = y1[np.argmax(np.abs(y1))]
    assert side0 * side1 < 0
    assert abs(abs(side0) - abs(side1)) < 0.05


def test_head_on_velocity_leaves_the_velocity_obstacle():
    """One decision: the chosen relative velocity no longer collides within the horizon."""
    vx, vy, ok = orca_velocity(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, R, VMAX,
                               [(2.0, 0.0, -1.0, 0.0, R, 0.5)], [], horizon=2.0)
    assert ok
    # the other does the mirror image (reciprocity): relative velocity 2 * (vx, vy)
    rvx, rvy = 2 * vx, 2 * vy
    # time of first contact of relative motion from (-2, 0) with the disc of radius 2R
    a, b, c = rvx ** 2 + rvy ** 2, 2 * (-2.0 * rvx), 4.0 - (2 * R) ** 2
    disc = b * b - 4 * a * c
    assert disc <= 1e-9 or (-b - math.sqrt(disc)) / (2 * a) >= 2.0 - 1e-6   # 0: grazing
    assert math.hypot(vx, vy) <= VMAX + 1e-9


def test_crossing_groups_keep_apart():
    starts = [(0.0, 2.0), (0.0, 3.0), (2.0, 0.0), (3.0, 0.0)]
    goals = [(5.0, 2.0), (5.0, 3.0), (2.0, 5.0), (3.0, 5.0)]
    track, _, _ = simulate(starts, goals, steps=200, side=[0.05] * 4)
    assert min_pair_distance(track) >= 2 * R - 1e-6
    for i, g in enumerate(goals):
        assert math.dist(track[-1, i], g) < 0.1


def test_antipodal_eight_resolve_with_keep_right_bias():
    n, rad = 8, 3.0
    starts = [(rad * math.cos(2 * math.pi * i / n), rad * math.sin(2 * math.pi * i / n))
              for i in range(n)]
    goals = [(-x, -y) for x, y in starts]
    side = list(0.05 * np.random.default_rng(3).uniform(0.5, 1.5, n))
    track, _, _ = simulate(starts, goals, steps=120, side=side)
    assert min_pair_distance(track) >= 2 * R - 1e-6
    assert max(math.dist(track[-1, i], goals[i]) for i in range(n)) < 0.1
    # without it the eight jam in the centre for good
    jam, _, _ = simulate(starts, goals, steps=120)
    assert max(math.dist(jam[-1, i], goals[i]) for i in range(n)) > 2.0


def wall_points(a, b, spacing=0.1):
    n = int(math.dist(a, b) / spacing)
    return [(a[0] + (b[0] - a[0]) * k / n, a[1] + (b[1] - a[1]) * k / n, 0.0)
            for k in range(n + 1)]


def test_obstacle_corner_is_never_entered():
    """A goal behind the inside corner of two walls (x = 2 and y = 2): the agent runs into
    the corner and must stop short of both walls, never through them."""
    walls = wall_points((2.0, -1.0), (2.0, 2.0)) + wall_points((-1.0, 2.0), (2.0, 2.0))
    p = np.array([0.0, 0.0])
    v = np.zeros(2)
    goal = (3.0, 3.0)
    closest = math.inf
    dt = 0.1
    for _ in range(150):
        pref = preferred_velocity(p[0], p[1], goal, VMAX, 3.0)
        vx, vy, _ = orca_velocity(p[0], p[1], v[0], v[1], pref[0], pref[1], R, VMAX, [],
                                  walls, horizon_obst=1.0, step=dt)
        v = np.array([vx, vy])
        p = p + v * dt
        closest = min(closest, min(math.dist(p, w[:2]) for w in walls))
    assert closest >= R - 1e-6
    assert p[0] < 2.0 and p[1] < 2.0                         # still inside the corner
    assert math.dist(p, (2.0 - R, 2.0 - R)) < 0.3           # it got as close as it may


def test_scan_of_a_corner_fills_the_surface_and_drops_heard_neighbours():
    # 8 rays; a wall at x = 1 (rays 0, 1, 7 hit), nothing else except a neighbour at ray 2
    scan_range = 4.0
    scan = [scan_range] * 8
    scan[0] = 1.0 - R
    scan[1] = math.sqrt(2) - R
    scan[7] = math.sqrt(2) - R
    scan[2] = 1.5 - R                                        # a heard neighbour at (0, 1.5)
    pts = scan_obstacles(scan, scan_range, R, [(0.0, 1.5)], ignore_r=0.6, join=1.2,
                         spacing=0.25)
    xs = sorted(p[1] for p in pts)
    assert all(abs(p[0] - 1.0) < 1e-9 for p in pts)          # only the wall, not the neighbour
    assert max(b - a for a, b in zip(xs, xs[1:])) <= 0.25 + 1e-9   # no gap a drone fits
    assert min(xs) < -0.99 and max(xs) > 0.99


def test_infeasible_program_falls_back_to_least_violation():
    """Four neighbours already overlapping from every side: no velocity satisfies all the
    lines; the fallback answers a bounded velocity that minimises the largest violation."""
    nb = [(0.3, 0.0, -0.5, 0.0, R, 0.5), (-0.3, 0.0, 0.5, 0.0, R, 0.5),
          (0.0, 0.3, 0.0, -0.5, R, 0.5), (0.0, -0.3, 0.0, 0.5, R, 0.5)]
    lines = [orca_line(x, y, 0.0 - nvx, 0.0 - nvy, 2 * R, 0.5, 10.0, 0.0, 0.0, 0.5)
             for x, y, nvx, nvy, _, _ in nb]
    vx, vy, ok = solve(lines, 0, VMAX, 1.0, 0.0)
    assert not ok
    assert math.hypot(vx, vy) <= VMAX + 1e-6

    def worst(x, y):
        return max((dx * (py - y) - dy * (px - x)) for px, py, dx, dy in lines)
    grid = [(r * math.cos(a), r * math.sin(a)) for r in np.linspace(0, VMAX, 41)
            for a in np.linspace(0, 2 * math.pi, 121)]
    best = min(worst(x, y) for x, y in grid)
    assert worst(vx, vy) <= best + 1e-3


def test_infeasible_fallback_keeps_obstacle_lines_hard():
    # obstacle line: y <= 0.2 is forbidden... permitted side is left of direction (-1, 0),
    # i.e. y <= 0.0 -> velocity must have vy <= 0
    obst = (0.0, 0.0, -1.0, 0.0)
    # two contradictory agent lines: vx >= 0.5 and vx <= -0.5
    a1 = (0.5, 0.0, 0.0, 1.0)      # left of (0, 1) at x=0.5: vx <= 0.5 ... build both ways
    a2 = (-0.5, 0.0, 0.0, -1.0)    # left of (0, -1) at x=-0.5: vx >= -0.5
    a3 = (0.8, 0.0, 0.0, -1.0)     # vx >= 0.8, contradicts a1
    lines = [obst, a1, a2, a3]
    rx, ry = linear_program3(lines, 1, 1, VMAX, 0.0, 0.0)
    assert ry <= 1e-9                                         # obstacle respected
    assert 0.5 <= rx <= 0.8                                   # violation split between a1, a3
    assert abs((rx - 0.5) - (0.8 - rx)) < 1e-6


def test_preferred_velocity_slows_to_stop_on_the_goal():
    vx, vy = preferred_velocity(0.0, 0.0, (10.0, 0.0), 1.0, 3.0)
    assert (vx, vy) == (1.0, 0.0)
    vx, _ = preferred_velocity(0.0, 0.0, (0.01, 0.0), 1.0, 3.0)
    assert 0 < vx <= math.sqrt(3.0 * 0.01) + 1e-12
    assert preferred_velocity(1.0, 1.0, None, 1.0, 3.0) == (0.0, 0.0)


def test_nearest_keeps_the_k_closest():
    pts = [(float(i), 0.0, i) for i in range(20, 0, -1)]
    assert [p[2] for p in nearest(pts, 3)] == [1, 2, 3]


def test_contact_guard_caps_closing_speed_near_contact():
    r = 0.25
    # 2 cm apart edge to edge, closing head-on at 1 m/s: our share of the closing speed is cut
    # so that (with the neighbour's guard doing the same) the gap takes >= t_close to shut
    vx, vy = contact_guard(0.0, 0.0, 0.5, 0.0, [(0.52, 0.0, -0.5, 0.0)], r, 0.1, 0.75)
    allowed = 0.02 / 0.75
    assert vx < 0.5 and abs(vy) < 1e-12
    assert (vx - (-0.5)) <= 0.5 * (1.0 - allowed) + allowed + 1e-9   # half the excess gone
    # both sides guarded: the pair closes no faster than allowed
    ovx, _ = contact_guard(0.52, 0.0, -0.5, 0.0, [(0.0, 0.0, 0.5, 0.0)], r, 0.1, 0.75)
    assert vx - ovx <= allowed + 1e-9
    # tangential motion, moving apart, or a neighbour beyond the guard distance: untouched
    assert contact_guard(0.0, 0.0, 0.0, 1.0, [(0.52, 0.0, 0.0, 0.0)], r, 0.1, 0.75) == (0.0, 1.0)
    assert contact_guard(0.0, 0.0, -0.3, 0.0, [(0.52, 0.0, 0.0, 0.0)], r, 0.1, 0.75) == (-0.3, 0.0)
    assert contact_guard(0.0, 0.0, 1.0, 0.0, [(0.7, 0.0, 0.0, 0.0)], r, 0.1, 0.75) == (1.0, 0.0)
    # already touching (believed overlap): no closing at all from our side
    vx, _ = contact_guard(0.0, 0.0, 0.4, 0.0, [(0.49, 0.0, 0.0, 0.0)], r, 0.1, 0.75)
    assert vx <= 1e-12


def test_surface_memory_keeps_faces_seen_before_and_forgets():
    mem = SurfaceMemory(keep_s=2.0)
    # flying along the top face of a box, the scan saw these points on it a second ago
    face = [(3.0 + 0.1 * k, 5.0, 0.0) for k in range(21)]
    mem.update(0.0, face, [], 0.5, 4.0, 5.5, 2.0)
    # now only one ray hits (elsewhere): the remembered face is still there, corner included
    got = mem.update(1.0, [(5.0, 4.8, 0.0)], [], 0.5, 5.2, 5.2, 2.0)
    assert any(abs(x - 5.0) < 0.06 and abs(y - 5.0) < 1e-9 for x, y, _ in got)
    assert (5.0, 4.8, 0.0) in got
    # beyond reach: not returned (still kept)
    assert mem.update(1.0, [], [], 0.5, 20.0, 20.0, 2.0) == []
    # after keep_s it is gone
    assert mem.update(2.5, [], [], 0.5, 5.2, 5.2, 2.0) == [(5.0, 4.8, 0.0)]
    assert mem.update(3.5, [], [], 0.5, 5.2, 5.2, 2.0) == []


def test_surface_memory_drops_what_turns_out_to_be_a_heard_drone():
    mem = SurfaceMemory(keep_s=5.0)
    mem.update(0.0, [(1.0, 1.0, 0.0), (3.0, 3.0, 0.0)], [], 0.4, 2.0, 2.0, 3.0)
    # a heartbeat now places a neighbour at (1.1, 1.0): that hit was the drone, not a wall
    got = mem.update(0.1, [], [(1.1, 1.0)], 0.4, 2.0, 2.0, 3.0)
    assert got == [(3.0, 3.0, 0.0)]
