"""The arena's array paths (world/physics.py, world/raycast.py) against pymunk's own
per-body and per-ray answers: the motor step and the state are the same numbers bit for
bit; every scan equals pymunk's segment queries within 1e-6 m, including rays grazing
obstacle corners, drones touching walls or each other, and starts inside a shape."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mesh.rng import stream
from world.config import PhysicsConfig, Scenario
from world.layouts import LAYOUTS
from world.physics import Arena, over

PHYS = PhysicsConfig()
R = PHYS.radius


def pair(name: str, n: int, seed: int = 0) -> tuple[Arena, Arena]:
    sc = Scenario.load(name)
    a, b = Arena(sc, PHYS), Arena(sc, PHYS)
    starts, _ = LAYOUTS[sc.layout](sc, n, stream(seed, "world", "spawn"), a)
    for arena in (a, b):
        for i, p in enumerate(starts):
            arena.add_agent(i, p)
    return a, b


@pytest.mark.parametrize("name,n", [("dense", 20), ("flock", 40), ("crossing", 5)])
def test_array_step_and_state_equal_the_per_body_loop_bit_for_bit(name, n):
    """Random commands (some beyond the speed limit, big turns that hit the acceleration
    limit), crowding and wall contacts, a drone leaving and another rejoining."""
    a, b = pair(name, n)
    rng = np.random.default_rng(7)
    for k in range(1500):
        if k % 5 == 0:
            for i in list(a.bodies):
                v = rng.normal(0.0, 1.0, 2) * (4.0 if rng.uniform() < 0.1 else 1.0)
                a.command(i, *v)
                b.command(i, *v)
        if k == 400:
            a.remove_agent(2)
            b.remove_agent(2)
        if k == 800:
            a.add_agent(2, tuple(np.array(Scenario.load(name).arena) / 2))
            b.add_agent(2, tuple(np.array(Scenario.load(name).arena) / 2))
        a.step_arrays(0.01)
        b.step_per_body(0.01)
        ia, pa, va = a.state()
        ib, pb, vb = b.state_per_body()
        assert ia == ib
        assert np.array_equal(pa, pb) and np.array_equal(va, vb), k
    assert a.collisions == b.collisions
    assert a.positions()[0] == ia and np.array_equal(a.positions()[1], pa)


def test_over_is_exactly_math_hypot_against_the_limit():
    rng = np.random.default_rng(1)
    x = rng.normal(0, 1.5, 200000)
    y = rng.normal(0, 1.5, 200000)
    lim = 1.5
    s = np.hypot(x, y)
    x[:1000], y[:1000] = lim * x[:1000] / s[:1000], lim * y[:1000] / s[:1000]  # on the limit
    want = np.array([math.hypot(p, q) > lim for p, q in zip(x.tolist(), y.tolist())])
    assert np.array_equal(over(x, y, lim), want)


def assert_scans_match(arena: Arena) -> None:
    ids, got = arena.scan_all()
    want = np.array([arena.scan(i) for i in ids])
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= 1e-6, np.argwhere(np.abs(got - want) > 1e-6)


@pytest.mark.parametrize("name,n,seed", [("flock", 40, 0), ("mission", 30, 1),
                                         ("baseline", 30, 2), ("dense", 30, 3),
                                         ("mapping", 20, 4), ("flock_scale", 192, 5)])
def test_scan_of_every_agent_equals_pymunk_on_seeded_layouts(name, n, seed):
    a, _ = pair(name, n, seed)
    assert_scans_match(a)
    rng = np.random.default_rng(seed)
    for i in list(a.bodies):                 # fly a little so they crowd and meet walls
        a.command(i, *rng.normal(0, 1.0, 2))
    for _ in range(300):
        a.step(0.01)
    assert_scans_match(a)


def test_scan_equals_pymunk_at_corners_walls_and_contacts():
    sc = Scenario.load("flock")             # 40 x 40 m, boxes [4,7]^2 and [32,36]x[31,34]
    a = Arena(sc, PHYS)
    spots = [
        (2.0, 7.0),                          # ray 0 runs along the box's top edge (corner)
        (2.0, 4.0),                          # ... and along its bottom edge
        (7.0, 9.0),                          # ray 6 (straight down) grazes the corner (7, 7)
        (8.0, 8.0),                          # the diagonal ray 5 points at the corner (7, 7)
        (R + 0.05, 20.0),                    # touching the left wall's capsule
        (20.0, 40.0 - R - 0.05),             # touching the top wall
        (0.02, 30.0),                        # centre inside the wall capsule
        (0.3, 0.3),                          # in the corner of two walls
        (5.5, 5.5),                          # inside an obstacle
        (20.0, 20.0), (20.0 + 2 * R, 20.0),  # two drones touching
        (25.0, 25.0), (25.1, 25.05),         # overlapping: each centre inside the other
        (32.0 - 4.0 - R, 34.0),              # ray 0 along the other box's top edge
        (30.0, 30.0),                        # diagonal towards the corner (32, 31)
    ]
    for i, p in enumerate(spots):
        a.add_agent(i, p)
    assert_scans_match(a)
    ids, got = a.scan_all()
    k = {p: ids.index(i) for i, p in enumerate(spots)}
    assert got[k[(2.0, 7.0)], 0] == pytest.approx(2.0 - R)          # hits the corner
    assert got[k[(R + 0.05, 20.0)], 4] == pytest.approx(0.0, abs=1e-9)
    assert (got[k[(5.5, 5.5)]] == 0.0).all() and (got[k[(0.02, 30.0)]] == 0.0).all()
    assert got[k[(20.0, 20.0)], 0] == pytest.approx(0.0, abs=1e-9)  # the touching drone


def test_scan_with_a_single_agent_and_with_none():
    sc = Scenario.load("baseline")
    a = Arena(sc, PHYS)
    ids, got = a.scan_all()
    assert ids == [] and got.shape == (0, PHYS.scan_rays)
    a.add_agent(0, (1.0, 1.0))
    assert_scans_match(a)
