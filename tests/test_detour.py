"""A drone whose straight approach to a task stalls behind an obstacle plans round it on its
own fused map, and the path it follows keeps clear of what the map shows occupied."""

from __future__ import annotations

import math

import numpy as np

from agent.detour import STALL_S, Detour, dilate_disc, plan_on_map

CELL = 0.5


def _wall_map() -> np.ndarray:
    """A 10 x 10 m map (rows = y) with a known wall from y = 2 to 8 m at x = 5 m."""
    L = np.zeros((20, 20), dtype=np.float32)
    L[4:16, 10] = 3.0
    return L


def test_the_disc_growth_is_scipys_binary_dilation():
    """The agent grows obstacles in numpy (no scipy.ndimage at start-up); scipy's dilation
    with the same disc structure is the reference, on grids of every shape and density."""
    from scipy.ndimage import binary_dilation
    rng = np.random.default_rng(7)
    for _ in range(300):
        nx, ny = (int(v) for v in rng.integers(1, 60, 2))
        k = int(rng.integers(0, 9))
        occ = rng.random((nx, ny)) < rng.choice([0.005, 0.02, 0.1, 0.5])
        yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
        want = binary_dilation(occ, structure=(xx * xx + yy * yy) <= k * k)
        assert np.array_equal(dilate_disc(occ, k), want), (nx, ny, k)


def test_plan_goes_round_the_wall_and_keeps_clear_of_it():
    path = plan_on_map(_wall_map(), CELL, (2.0, 5.0), (8.0, 5.0), radius=0.25)
    assert path is not None and path[0] == (2.0, 5.0) and path[-1] == (8.0, 5.0)
    # the wall spans x in [5.0, 5.5], y in [2, 8]: every leg crosses x = 5.25 above or below it
    for a, b in zip(path, path[1:]):
        for s in np.linspace(0.0, 1.0, 200):
            x, y = a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s
            if 4.6 <= x <= 5.9:
                assert y < 2.0 - 0.25 or y > 8.0 + 0.25, (x, y)


def test_unknown_is_free_and_an_enclosed_goal_gives_no_path():
    assert plan_on_map(np.zeros((20, 20), np.float32), CELL, (1, 1), (9, 9), 0.25) is not None
    L = np.zeros((20, 20), dtype=np.float32)
    L[:, 10] = 3.0                           # a wall from side to side: no way through
    assert plan_on_map(L, CELL, (2.0, 5.0), (8.0, 5.0), radius=0.25) is None


def test_a_task_in_the_map_cell_of_a_wall_behind_an_obstacle_gets_a_path():
    """Measured (default mission, seed 1, spread sensor phases): task 11 at y = 19.55 m lies
    in the map's top row, which the scans mark occupied (the wall at y = 20); agent 8 stalled
    under the triangle at y = 14.8 planned 18 times and never found a path, since the lifted
    disc round the goal ended inside the growth band. The same situation on a 10 x 10 map."""
    L = np.zeros((20, 20), dtype=np.float32)
    L[19, :] = 3.0                           # the wall's row, y in [9.5, 10]
    L[12:14, 3:9] = 3.0                      # an obstacle between the drone and the task
    goal = (3.2, 9.55)
    path = plan_on_map(L, CELL, (3.0, 5.0), goal, radius=0.25)
    assert path is not None and path[-1] == goal
    for a, b in zip(path, path[1:]):         # round the obstacle, not through it
        for s in np.linspace(0.0, 1.0, 200):
            x, y = a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s
            assert not (1.5 <= x <= 4.5 and 6.0 <= y <= 7.0), (x, y)


def test_detour_steers_straight_until_the_approach_stalls_then_round():
    d, L = Detour(), _wall_map()
    reads = []

    def fused():
        reads.append(1)
        return L
    x, y, goal = 4.4, 5.0, (8.0, 5.0)        # pressed against the wall, going nowhere
    t = 0.0
    while t < STALL_S - 0.1:
        assert d.target(t, x, y, goal, fused, CELL, 0.25) == goal
        t += 0.05
    assert not reads                         # no plan, no map read, while it may still progress
    tgt = None
    while t < STALL_S + 0.5 and (tgt is None or tgt == goal):
        tgt = d.target(t, x, y, goal, fused, CELL, 0.25)
        t += 0.05
    assert tgt != goal and reads and d.report()["detour"]["plans"] == 1
    assert abs(tgt[1] - 5.0) > 2.5           # the waypoint is beyond one end of the wall
    # following the waypoints brings it to the goal side
    path = d.path
    for wp in path[1:]:
        x, y = wp
        t += 0.05
        d.target(t, x, y, goal, fused, CELL, 0.25)
    assert math.dist((x, y), goal) < 1e-9


def test_a_new_goal_forgets_the_old_path():
    d, L = Detour(), _wall_map()
    for k in range(100):
        d.target(k * 0.05, 4.4, 5.0, (8.0, 5.0), lambda: L, CELL, 0.25)
    assert d.path is not None
    assert d.target(5.1, 4.4, 5.0, (1.0, 1.0), lambda: L, CELL, 0.25) == (1.0, 1.0)
    assert d.path is None


def test_slowed_with_nothing_known_in_the_way_is_not_a_detour():
    d, L = Detour(), np.zeros((20, 20), dtype=np.float32)
    for k in range(200):                     # 10 s going nowhere on an empty map
        assert d.target(k * 0.05, 2.0, 5.0, (8.0, 5.0), lambda: L, CELL, 0.25) == (8.0, 5.0)
    assert d.report()["detour"]["plans"] == 0
