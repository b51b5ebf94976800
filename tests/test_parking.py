"""No deadlock, purely: an idle agent's parking spot (out of the arena's edges, off open
tasks and done ones, off the others' ways to theirs, on the own map's free space, spread by
id); a stalled approach plans round drones standing in the way (and still round walls); a
task in an obstacle's inflated margin stays reachable; the right-hand rule."""

from __future__ import annotations

import math

import numpy as np

from agent.detour import STALL_S, Detour, grown_grid, plan_on_map
from agent.missions import keep_right
from agent.parking import ParkParams, park_spot

ARENA = (20.0, 20.0)


def test_an_agent_out_of_the_way_stays_where_it_is():
    assert park_spot(0, (10.0, 10.0), ARENA, [(2.0, 2.0)]) == (10.0, 10.0)


def test_an_agent_on_a_task_area_leaves_it_to_the_nearest_clear_spot():
    p = ParkParams()
    tasks = [(10.0, 10.0), (11.0, 10.0)]
    spot = park_spot(0, (10.2, 10.0), ARENA, tasks)
    assert min(math.dist(spot, t) for t in tasks) >= p.clear_m
    assert math.dist(spot, (10.2, 10.0)) <= p.clear_m + 1.0 + p.ring_m   # nearest ring out


def test_a_done_task_is_no_parking_spot():
    """A drone waiting on a done task's spot is, to the judge, a second servicer of it."""
    p = ParkParams()
    done = [(10.0, 10.0)]
    assert park_spot(0, (10.1, 10.0), ARENA, [], done_tasks=done) != (10.1, 10.0)
    spot = park_spot(0, (10.1, 10.0), ARENA, [], done_tasks=done)
    assert p.done_m <= math.dist(spot, done[0]) < p.clear_m    # off it, yet not as far as open
    assert park_spot(0, (12.0, 10.0), ARENA, [], done_tasks=done) == (12.0, 10.0)


def test_spots_keep_off_the_edges_the_neighbours_their_ways_and_what_the_map_shows():
    p = ParkParams()
    way = ((5.0, 10.0), (15.0, 10.0))               # a neighbour flying east along y = 10
    spot = park_spot(1, (10.0, 10.0), ARENA, [], others=[(10.0, 11.5)], ways=[way])
    assert abs(spot[1] - 10.0) >= p.clear_m and math.dist(spot, (10.0, 11.5)) >= p.spacing_m
    corner = park_spot(0, (0.1, 0.1), ARENA, [])
    assert corner[0] >= p.wall_m and corner[1] >= p.wall_m
    wall = lambda x, y: not (9.0 <= x <= 12.0)      # the own map: a wall at x in [9, 12]
    spot = park_spot(0, (10.5, 5.0), ARENA, [], free=wall)
    assert not 9.0 <= spot[0] <= 12.0
    assert park_spot(0, (10.0, 10.0), ARENA, [], free=lambda x, y: False) is None


def test_two_idle_neighbours_pick_different_spots():
    tasks = [(10.0, 10.0)]
    spots = {park_spot(i, (10.0, 10.0), ARENA, tasks) for i in range(6)}
    assert len(spots) == 6


def _still_map():
    return np.zeros((40, 40), dtype=np.float32)     # 20 x 20 m, nothing known


def test_a_row_of_parked_drones_is_planned_round():
    """A wall of parked 0.35 m lifters 1 m apart (0.3 m gaps) between a drone and its task:
    ORCA alone deadlocks; the detour plans round the end of the row."""
    row = [(10.0, 6.0 + k, 0.35) for k in range(9)]          # x = 10, y = 6 .. 14
    d = Detour()
    x, y, goal = 9.2, 10.0, (12.0, 10.0)
    t, tgt = 0.0, goal
    while t < STALL_S + 0.5 and tgt == goal:
        tgt = d.target(t, x, y, goal, _still_map, 0.5, 0.35, others=row)
        t += 0.05
    assert tgt != goal and d.report()["detour"]["round_agents"] == 1
    path = d.path
    assert path[-1] == goal
    for a, b in zip(path, path[1:]):                 # no leg passes between the parked
        for s in np.linspace(0.0, 1.0, 100):
            px, py = a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s
            assert all(math.dist((px, py), r[:2]) >= 0.35 + 0.35 for r in row), (px, py)
    # nothing standing: no plan (slowed, not stuck)
    d2 = Detour()
    t = 0.0
    while t < STALL_S + 0.5:
        assert d2.target(t, x, y, goal, _still_map, 0.5, 0.35, others=()) == goal
        t += 0.05


def test_a_task_in_the_inflated_margin_of_a_wall_stays_reachable():
    """The mission's triangle: a task 0.5 m off an edge lies within the 0.35 m inflation of
    the map cells the edge touches; the inflation round the goal is lifted."""
    L = np.zeros((40, 40), dtype=np.float32)
    L[30:34, 9:11] = 3.0                             # cells x 4.5-5.5, y 15-17: occupied
    start, goal = (5.1, 14.6), (4.4, 16.9)
    g = grown_grid(L, 0.5, start, goal, 0.25)
    assert not g.blocked[g.cell(goal)]
    path = plan_on_map(L, 0.5, start, goal, 0.25)
    assert path is not None and path[-1] == goal
    for a, b in zip(path, path[1:]):                 # it never cuts through the obstacle
        for s in np.linspace(0.0, 1.0, 100):
            px, py = a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s
            assert not (4.5 <= px <= 5.5 and 15.0 <= py <= 17.0), (px, py)


def test_the_right_hand_rule():
    vx, vy = keep_right(1.0, 0.0, 0.1, 1.0)          # flying east: a little south
    assert vy < 0 and math.hypot(vx, vy) <= 1.0 + 1e-9
    assert keep_right(0.1, 0.0, 0.1, 1.0) == (0.1, 0.0)   # slow (arriving): as it is
