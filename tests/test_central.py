"""The centralized baseline's planner (world/central.py) and its tracker (agent/central.py),
as pure functions: plans keep the clearance over every step, reach every goal, go around
obstacles, and the tracker follows a reference."""

import math

import numpy as np

from agent.central import track
from world.central import FreeGrid, Plan, prioritized_plan

R = 0.25


def padded(plan):
    L = max(len(p) for p in plan.paths)
    return np.stack([np.vstack([p, np.repeat(p[-1:], L - len(p), axis=0)])
                     for p in plan.paths], axis=1)


def test_four_way_crossing_keeps_clearance_and_arrives():
    starts = [(1.0, 5.0), (9.0, 5.0), (5.0, 1.0), (5.0, 9.0)]
    goals = [(9.0, 5.0), (1.0, 5.0), (5.0, 9.0), (5.0, 1.0)]
    plan = prioritized_plan(starts, goals, radius=R, speed=1.0, arena=(10.0, 10.0),
                            margin=0.3)
    assert not plan.failed
    P = padded(plan)
    for i, g in enumerate(goals):
        assert np.allclose(plan.paths[i][-1], g)
        assert np.allclose(plan.paths[i][0], starts[i])
    # clearance at samples and at mid-steps (linear motion between samples)
    mids = 0.5 * (P[1:] + P[:-1])
    for A in (P, mids):
        for i in range(4):
            for j in range(i + 1, 4):
                assert np.hypot(*(A[:, i] - A[:, j]).T).min() >= 2 * R + 0.3 - 1e-6
    # speed never above cruise
    steps = np.hypot(*np.diff(P, axis=0).transpose(2, 0, 1))
    assert steps.max() <= 1.0 * plan.dt + 1e-9
    # near time-optimal: the straight line is 8 s
    assert 8.0 <= plan.makespan <= 8.0 * 1.4


def test_plan_goes_around_an_obstacle():
    wall = [[(4.5, 2.0), (5.5, 2.0), (5.5, 8.0), (4.5, 8.0)]]
    plan = prioritized_plan([(2.0, 5.0)], [(8.0, 5.0)], radius=R, speed=1.0,
                            arena=(10.0, 10.0), obstacles=wall, margin=0.2)
    grid = FreeGrid((10.0, 10.0), wall, R + 0.2)
    path = plan.paths[0]
    assert grid.ok(path).all()
    assert grid.ok(0.5 * (path[1:] + path[:-1])).all()
    assert not grid.ok(np.array([[5.0, 5.0]]))[0]
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    assert length > 6.0 + 1.0                      # it had to go round


def test_reference_interpolates_and_holds_the_goal():
    plan = Plan(0.5, [np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])])
    assert plan.reference(0, 0.25) == (0.25, 0.0, 1.0, 0.0)
    assert plan.reference(0, 10.0) == (1.0, 0.0, 0.0, 0.0)
    assert plan.reference(0, -1.0) == (0.0, 0.0, 0.0, 0.0)
    assert plan.makespan == 1.0


def test_tracker_feeds_forward_and_pulls_onto_the_reference():
    assert track(0.0, 0.0, (0.0, 0.0, 1.0, 0.0), 1.0) == (1.0, 0.0)
    vx, vy = track(0.0, -0.1, (0.0, 0.0, 1.0, 0.0), 1.0)
    assert vx == 1.0 and math.isclose(vy, 0.2)
    vx, vy = track(0.0, -5.0, (0.0, 0.0, 1.0, 0.0), 1.0)      # far off: capped
    assert math.isclose(math.hypot(vx, vy), 1.25)
