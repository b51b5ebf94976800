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
from world.physics import Arena, Body, over

PHYS = PhysicsConfig()
R = PHYS.radius
SCOUT = Body(radius=0.15, mass=0.5, speed_max=2.5, accel_max=6.0)     # small and fast
LIFTER = Body(radius=0.4, mass=3.0, speed_max=0.8, accel_max=1.0)     # big and slow


def mixed(i: int) -> Body | None:
    """A heterogeneous team: scouts, lifters and default bodies in turn."""
    return (SCOUT, LIFTER, None)[i % 3]


def pair(name: str, n: int, seed: int = 0, body=lambda i: None) -> tuple[Arena, Arena]:
    sc = Scenario.load(name)
    a, b = Arena(sc, PHYS), Arena(sc, PHYS)
    starts, _ = LAYOUTS[sc.layout](sc, n, stream(seed, "world", "spawn"), a)
    for arena in (a, b):
        for i, p in enumerate(starts):
            arena.add_agent(i, p, body(i))
    return a, b


@pytest.mark.parametrize("name,n", [("dense", 20), ("flock", 40), ("crossing", 5)])
@pytest.mark.parametrize("bodies", ["default", "mixed"])
def test_array_step_and_state_equal_the_per_body_loop_bit_for_bit(name, n, bodies):
    """Random commands (some beyond the speed limit, big turns that hit the acceleration
    limit), crowding and wall contacts, a drone leaving and another rejoining (it keeps its
    Body); the same with scouts, lifters and default bodies mixed."""
    a, b = pair(name, n, body=mixed if bodies == "mixed" else lambda i: None)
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
    assert a.body_of(2) == (mixed(2) or Body.of(PHYS))          # re-added with body=None


@pytest.mark.parametrize("path", ["step_arrays", "step_per_body"])
def test_each_body_keeps_its_own_speed_and_acceleration_limits(path):
    """The same command (5 m/s, beyond every limit) to a scout, a lifter and a default body:
    the scout speeds up fastest and reaches the highest speed, each settles at its own
    speed limit and never passes 1.05 times it."""
    a = Arena(Scenario.load("flock"), PHYS)                  # open space at x 10..16
    for i, (y, body) in enumerate([(15.0, SCOUT), (20.0, LIFTER), (25.0, None)]):
        a.add_agent(i, (10.0, y), body)
    top = np.zeros(3)
    for k in range(250):
        for i in range(3):
            a.command(i, 5.0, 0.0)
        getattr(a, path)(0.01)
        ids, _, vel = a.state()
        speed = np.hypot(vel[:, 0], vel[:, 1])
        top = np.maximum(top, speed)
        if k == 19:                                           # 0.2 s: accel-limited
            assert speed[0] > speed[2] > speed[1]
    limits = np.array([SCOUT.speed_max, LIFTER.speed_max, PHYS.speed_max])
    assert np.all(top <= limits * 1.05)
    assert np.allclose(speed, limits, rtol=1e-3)
    assert speed[0] > speed[2] > speed[1]


def test_bodies_per_agent_id():
    a = Arena(Scenario.load("flock"), PHYS)
    assert a.body_of(7) == Body.of(PHYS) == Body(R, PHYS.mass, PHYS.speed_max, PHYS.accel_max)
    a.add_agent(0, (10.0, 10.0), LIFTER)
    a.add_agent(1, (12.0, 10.0))
    assert a.shapes[0].radius == LIFTER.radius and a.bodies[0].mass == LIFTER.mass
    assert a.shapes[1].radius == R and a.bodies[1].mass == PHYS.mass
    a.remove_agent(0)
    assert a.body_of(0) == LIFTER
    a.add_agent(0, (10.0, 10.0))                              # a respawn keeps its Body
    assert a.shapes[0].radius == LIFTER.radius
    a.add_agent(3, (14.0, 10.0), SCOUT)
    assert a.radii([3, 0, 1, 9]).tolist() == [SCOUT.radius, LIFTER.radius, R, R]


def test_over_is_exactly_math_hypot_against_the_limit():
    rng = np.random.default_rng(1)
    x = rng.normal(0, 1.5, 200000)
    y = rng.normal(0, 1.5, 200000)
    lim = 1.5
    s = np.hypot(x, y)
    x[:1000], y[:1000] = lim * x[:1000] / s[:1000], lim * y[:1000] / s[:1000]  # on the limit
    want = np.array([math.hypot(p, q) > lim for p, q in zip(x.tolist(), y.tolist())])
    assert np.array_equal(over(x, y, lim), want)
    # one limit per element: half the points against 1.5, half against 0.8 (some on it)
    lims = np.where(np.arange(len(x)) % 2 == 0, lim, 0.8)
    x[1000:2000:2], y[1000:2000:2] = 0.8 * x[1000:2000:2] / s[1000:2000:2], \
        0.8 * y[1000:2000:2] / s[1000:2000:2]
    x[1001:2000:2], y[1001:2000:2] = lim * x[1001:2000:2] / s[1001:2000:2], \
        lim * y[1001:2000:2] / s[1001:2000:2]
    lims[1000:2000] = np.where(np.arange(1000, 2000) % 2 == 0, 0.8, lim)
    want = np.array([math.hypot(p, q) > m for p, q, m in zip(x.tolist(), y.tolist(),
                                                             lims.tolist())])
    assert np.array_equal(over(x, y, lims), want)


def assert_scans_match(arena: Arena) -> None:
    ids, got = arena.scan_all()
    want = np.array([arena.scan(i) for i in ids])
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= 1e-6, np.argwhere(np.abs(got - want) > 1e-6)
    # a sensor phase's subset (world/core.py): the same rows, every disc still in the way
    who = list(range(len(ids)))[::-3][:7]
    _, part = arena.scan_all(who=who)
    assert np.array_equal(part, got[who]) if len(ids) else part.shape[0] == 0


@pytest.mark.parametrize("name,n,seed", [("flock", 40, 0), ("mission", 30, 1),
                                         ("baseline", 30, 2), ("dense", 30, 3),
                                         ("mapping", 20, 4), ("flock_scale", 192, 5)])
@pytest.mark.parametrize("bodies", ["default", "mixed"])
def test_scan_of_every_agent_equals_pymunk_on_seeded_layouts(name, n, seed, bodies):
    a, _ = pair(name, n, seed, body=mixed if bodies == "mixed" else lambda i: None)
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


def test_scan_with_mixed_radii_equals_pymunk():
    """Scouts and lifters touching, overlapping and near walls: the hit disc's own radius
    stops the ray, the scanning agent's own radius is taken off."""
    sc = Scenario.load("flock")
    a = Arena(sc, PHYS)
    rs, rl = SCOUT.radius, LIFTER.radius
    spots = [
        ((20.0, 20.0), SCOUT), ((20.0 + rs + rl, 20.0), LIFTER),   # touching, mixed
        ((20.0, 23.0), LIFTER), ((21.5, 23.0), None),              # 1.5 m apart
        ((25.0, 25.0), LIFTER), ((25.1, 25.05), SCOUT),            # scout inside a lifter
        ((rl + 0.05, 30.0), LIFTER), ((rs + 0.05, 10.0), SCOUT),   # touching the left wall
        ((8.0, 8.0), LIFTER), ((7.0, 9.0), SCOUT),                 # by the box corner (7, 7)
        ((12.0, 12.0), SCOUT), ((15.0, 12.0), LIFTER), ((12.0, 15.9), None),
    ]
    for i, (p, body) in enumerate(spots):
        a.add_agent(i, p, body)
    assert_scans_match(a)
    ids, got = a.scan_all()
    assert got[ids.index(0), 0] == pytest.approx(0.0, abs=1e-9)       # touching the lifter
    assert got[ids.index(2), 0] == pytest.approx(1.5 - rl - R)        # lifter sees default
    assert got[ids.index(3), 4] == pytest.approx(1.5 - R - rl)
    assert got[ids.index(10), 0] == pytest.approx(3.0 - rs - rl)      # scout sees lifter
    assert got[ids.index(11), 4] == pytest.approx(3.0 - rl - rs)
    assert got[ids.index(10), 2] == pytest.approx(3.9 - rs - R)
