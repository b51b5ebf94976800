"""The fcl continuous collision judge (world/judge.py) on known trajectories: colliding,
non-colliding, near misses and tunnelling that sampled positions alone would miss."""

import math

import numpy as np
import pytest

import world.judge as jmod
from world.judge import Judge, closest_approach

R = 0.25


def run(judge, tracks, dt=0.01):
    """Feed per-step positions (steps x n x 2) of bodies 0..n-1 to the judge."""
    tracks = np.asarray(tracks, float)
    ids = list(range(tracks.shape[1]))
    for k in range(1, len(tracks)):
        judge.step(ids, tracks[k - 1], tracks[k], t=k * dt, dt=dt)
    return judge


def line(a, b, steps):
    return [(a[0] + (b[0] - a[0]) * s / steps, a[1] + (b[1] - a[1]) * s / steps)
            for s in range(steps + 1)]


def test_parallel_tracks_never_collide_and_gap_is_exact():
    a = line((0, 0), (5, 0), 100)
    b = line((0, 0.8), (5, 0.8), 100)
    j = run(Judge(R), np.stack([a, b], axis=1))
    assert j.agent_agent == 0
    assert abs(j.min_separation - (0.8 - 2 * R)) < 1e-9
    assert j.near_misses == 0                        # 0.3 m gap is beyond NEAR_MISS
    assert j.disagreements == 0


def test_min_gap_of_a_pair_flying_in_line_is_not_mixed_across_instants():
    """Two drones one behind the other, 0.505 m apart centre to centre, both at 1 m/s: the
    gap is 5 mm all along. (Comparing one body's end pose with the other's start pose would
    read 5 mm - 1 cm = an overlap that never happened.)"""
    a = line((0, 0), (5, 0), 500)
    b = line((0.505, 0), (5.505, 0), 500)
    j = run(Judge(R), np.stack([a, b], axis=1))
    assert j.agent_agent == 0
    assert abs(j.min_separation - 0.005) < 1e-9


def test_head_on_collision_is_one_event_while_in_contact():
    # they meet at x = 2.5 and then stay overlapping (pushed together) for many steps
    a = line((0, 0), (2.4, 0), 100) + [(2.4, 0)] * 20
    b = line((5, 0), (2.6, 0), 100) + [(2.6, 0)] * 20
    j = run(Judge(R), np.stack([a, b], axis=1))
    assert j.agent_agent == 1
    assert j.min_separation < 0
    ev = j.events[0]
    assert ev["kind"] == "agent_agent" and ev["who"] == [0, 1]
    # first contact when the centres are 2R apart: a at x = 2.25, step 93.75 of 100
    assert abs(ev["at"][0] - 2.25) < 0.03
    assert abs(ev["t"] - 0.9375) < 0.011


def test_contact_again_after_separating_counts_twice():
    a = line((0, 0), (2.4, 0), 50) + line((2.4, 0), (1.0, 0), 30)[1:] \
        + line((1.0, 0), (2.4, 0), 30)[1:]
    b = [(2.6, 0)] * len(a)
    j = run(Judge(R), np.stack([a, b], axis=1))
    assert j.agent_agent == 2


def test_tunnelling_pair_is_caught_between_samples():
    """Two discs swap places within ONE step: at both samples they are 1 m apart (no
    overlap), yet their swept volumes met in between."""
    p0 = np.array([[0.0, 0.0], [1.0, 0.0]])
    p1 = np.array([[1.0, 0.0], [0.0, 0.0]])
    assert min(math.dist(*p0), math.dist(*p1)) > 2 * R        # no sample overlaps
    j = Judge(R)
    j.step([0, 1], p0, p1, t=0.01, dt=0.01)
    assert j.agent_agent == 1
    assert j.min_separation < 0                                # closest approach overlapped
    assert j.disagreements == 0                                # fcl agrees with the analytic


def test_fast_pair_missing_each_other_is_a_near_miss_not_a_collision():
    # they cross one step: centres pass 0.6 m apart (gap 0.1 m)
    p0 = np.array([[0.0, 0.0], [2.0, 0.6]])
    p1 = np.array([[2.0, 0.0], [0.0, 0.6]])
    j = Judge(R)
    j.step([0, 1], p0, p1, t=0.01, dt=0.01)
    assert j.agent_agent == 0
    assert j.near_misses == 1
    assert abs(j.min_separation - 0.1) < 1e-9
    assert abs(closest_approach(p0[0], p1[0], p0[1], p1[1]) - 0.6) < 1e-12


def test_tunnelling_through_a_thin_obstacle_is_counted():
    wall = [[(1.0, -2.0), (1.1, -2.0), (1.1, 2.0), (1.0, 2.0)]]
    j = Judge(R, obstacles=wall)
    j.step([0], np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]]), t=0.01, dt=0.01)
    assert j.agent_obstacle == 1
    assert j.min_obstacle_separation <= 0.0
    assert j.disagreements == 0
    ev = j.events[0]
    assert abs(ev["at"][0] - 0.75) < 0.01                     # first touch: x + R = 1.0
    assert ev["kind"] == "agent_obstacle" and ev["who"] == [0, 0]


def test_walk_past_an_obstacle_and_the_arena_walls_is_clean():
    box = [[(2.0, 2.0), (3.0, 2.0), (3.0, 3.0), (2.0, 3.0)]]
    a = line((1.0, 1.5), (4.0, 1.5), 200)       # 0.5 m below the box: gap 0.25
    j = run(Judge(R, obstacles=box, arena=(5.0, 5.0)), np.array(a)[:, None, :])
    assert j.agent_obstacle == 0
    assert abs(j.min_obstacle_separation - 0.25) < 1e-6


def test_skimming_over_an_obstacle_corner_in_one_step_is_a_near_miss():
    wall = [[(1.0, -2.0), (1.1, -2.0), (1.1, 2.0), (1.0, 2.0)]]
    j = Judge(R, obstacles=wall)
    j.step([0], np.array([[0.0, 2.3]]), np.array([[2.0, 2.3]]), t=0.01, dt=0.01)
    assert j.agent_obstacle == 0
    assert abs(j.min_obstacle_separation - 0.05) < 1e-9       # 0.3 m over the top, minus R


def test_hitting_an_arena_wall_is_counted():
    a = line((1.0, 2.5), (0.1, 2.5), 50)        # ends 0.1 m from the wall x = 0
    j = run(Judge(R, arena=(5.0, 5.0)), np.array(a)[:, None, :])
    assert j.agent_obstacle == 1


def test_far_apart_crowd_costs_no_pair_checks():
    """Candidates come from a KD-tree: 200 bodies on a 3 m grid need no fcl call at all."""
    g = np.array([(3.0 * (k % 20), 3.0 * (k // 20)) for k in range(200)])
    j = Judge(R)
    j.step(list(range(200)), g, g + 0.01, t=0.01, dt=0.01)
    assert j.checks == 0 and j.agent_agent == 0
    assert j.agent_steps == 200


# -- the array broad phase against the per-pair visit ------------------------------------------
OBSTACLES = [[(2, 2), (3, 2), (3, 3), (2, 3)], [(5, 5), (6.5, 5.2), (5.8, 6.4)]]
# what the per-pair judge counted on random_walks(1, 20, 1500): agent-agent, agent-obstacle,
# near misses, disagreements, min separation, min obstacle separation (as reported)
PINNED = (34, 56, 55, 0, -0.4565, -0.25)


def random_walks(seed, n, steps, arena=(8.0, 8.0), speed=1.2, dt=0.01):
    """Seeded drone-like tracks at 100 Hz: smoothly varying velocities around 1 m/s, bouncing
    off the walls with some overshoot (wall contacts), a burst of 40x speed now and then (a
    pair tunnels within one step), and a body leaving or rejoining every half second.
    Yields (ids, p0, p1) per step."""
    rng = np.random.default_rng(seed)
    w, h = arena
    p = rng.uniform(0.3, [w - 0.3, h - 0.3], size=(n, 2))
    v = rng.normal(0, speed / 2, size=(n, 2))
    present = np.ones(n, dtype=bool)
    for k in range(steps):
        v += -5 * v * dt + rng.normal(0, speed * 0.6, size=(n, 2)) * np.sqrt(10 * dt)
        if k % 97 == 0:
            v[rng.integers(n)] *= 40
        q = p + v * dt
        for d, L in ((0, w), (1, h)):
            v[(q[:, d] < 0.1) | (q[:, d] > L - 0.1), d] *= -1
        if k % 50 == 0:
            present[rng.integers(n)] ^= True
        yield [i for i in range(n) if present[i]], p[present], q[present]
        p = q


def judged(step, walk, arena=(8.0, 8.0)) -> Judge:
    j = Judge(R, OBSTACLES, arena)
    for k, (ids, p0, p1) in enumerate(walk):
        getattr(j, step)(ids, p0, p1, t=(k + 1) * 0.01, dt=0.01)
    return j


def outcome(j: Judge) -> dict:
    rep = j.report()
    rep.pop("judge_checks")                 # work done, not a result
    return {**rep, "events": j.events, "min_sep": j.min_separation,
            "min_obst": j.min_obstacle_separation, "near": j._near, "contact": j.in_contact}


@pytest.mark.parametrize("seed,n,side", [(2, 40, 8.0), (4, 30, 8.0), (5, 12, 25.0)])
@pytest.mark.parametrize("few", [1, jmod._FEW])
def test_array_broad_phase_equals_visiting_every_pair(seed, n, side, few, monkeypatch):
    """Every result (counts, events in order, near misses, both minimum separations to the
    last bit, disagreements, the contact and near-miss state) is the same; few=1 forces the
    array path on every step, the default leaves steps with few candidates to the visit.
    The 25 m arena is sparse: most steps have no candidate pair at all."""
    monkeypatch.setattr(jmod, "_FEW", few)
    arena = (side, side)
    new = judged("step", random_walks(seed, n, 1000, arena=arena), arena)
    old = judged("step_per_pair", random_walks(seed, n, 1000, arena=arena), arena)
    assert outcome(new) == outcome(old)
    if few == 1 and side == 8.0:
        assert new.checks < old.checks             # fcl ran only inside the near-miss band
    assert new.agent_obstacle > 0 and new.near_misses > 0


def test_random_walk_counts_are_the_per_pair_judges():
    """Pinned: what the per-pair judge counted on one walk (its independent check of fcl
    against the analytic closest approach found no disagreement)."""
    j = judged("step", random_walks(1, 20, 1500))
    r = j.report()
    assert (r["judge_agent_agent"], r["judge_agent_obstacle"], r["judge_near_misses"],
            r["judge_disagreements"], r["judge_min_separation"],
            r["judge_min_obstacle_separation"]) == PINNED


# -- discs of several radii ---------------------------------------------------------------------
RS, RL = 0.2, 0.35          # a small and a large disc: they touch at centres 0.55 m apart


def test_mixed_radii_head_on_collide_once_when_centres_are_within_their_sum():
    a = line((0, 0), (2.4, 0), 100) + [(2.4, 0)] * 20
    b = line((5, 0), (2.6, 0), 100) + [(2.6, 0)] * 20
    j = run(Judge(R, radii={0: RS, 1: RL}), np.stack([a, b], axis=1))
    assert j.agent_agent == 1 and j.disagreements == 0
    ev = j.events[0]
    assert ev["kind"] == "agent_agent" and ev["who"] == [0, 1]
    # first contact when the centres are 0.55 m apart: a at x = 2.225, step 92.7 of 100
    assert abs(ev["at"][0] - (2.5 - (RS + RL) / 2)) < 0.03
    assert abs(ev["t"] - 0.927) < 0.011
    assert abs(j.min_separation - (0.2 - RS - RL)) < 1e-9      # end: 0.2 m apart


@pytest.mark.parametrize("offset,hits", [(0.6, 0), (0.54, 1), (0.52, 1)])
def test_mixed_radii_passing_pairs_collide_only_within_the_sum(offset, hits):
    """Crossing within one step with centres ``offset`` apart at the closest: 0.6 m is a near
    miss (gap 0.05), 0.52 m a collision that two default discs (0.5 m) would not have."""
    p0 = np.array([[0.0, 0.0], [2.0, offset]])
    p1 = np.array([[2.0, 0.0], [0.0, offset]])
    j = Judge(R)
    j.set_radius(0, RS)
    j.set_radius(1, RL)
    j.step([0, 1], p0, p1, t=0.01, dt=0.01)
    assert j.agent_agent == hits and j.disagreements == 0
    assert abs(j.min_separation - (offset - RS - RL)) < 1e-9
    assert j.near_misses == 1 - hits
    plain = Judge(R)
    plain.step([0, 1], p0, p1, t=0.01, dt=0.01)
    assert plain.agent_agent == 0


@pytest.mark.parametrize("step", ["step", "step_per_pair"])
def test_a_big_disc_hits_an_obstacle_a_small_one_on_the_same_path_clears(step):
    """Both fly 0.3 m below a box, one after the other: the 0.35 m disc touches it, the
    0.2 m disc clears it by 0.1 m."""
    box = [[(2.0, 2.0), (3.0, 2.0), (3.0, 3.0), (2.0, 3.0)]]
    small = np.array(line((0.0, 1.7), (6.0, 1.7), 300))
    big = small - [2.5, 0.0]                                   # 2.5 m behind
    j = Judge(R, obstacles=box, radii={0: RS, 1: RL})
    tracks = np.stack([small, big], axis=1)
    for k in range(1, len(tracks)):
        getattr(j, step)([0, 1], tracks[k - 1], tracks[k], t=k * 0.01, dt=0.01)
    assert j.agent_obstacle == 1 and j.disagreements == 0
    assert [e["who"] for e in j.events] == [[1, 0]]
    assert abs(j.events[0]["at"][1] - 1.7) < 1e-9
    alone = run(Judge(R, obstacles=box, radii={0: RS}), small[:, None, :])
    assert alone.agent_obstacle == 0
    assert abs(alone.min_obstacle_separation - (0.3 - RS)) < 1e-6


def test_radii_equal_to_the_default_change_nothing():
    walk = list(random_walks(3, 20, 600))
    plain = Judge(R, OBSTACLES, (8.0, 8.0))
    same = Judge(R, OBSTACLES, (8.0, 8.0), radii={i: R for i in range(20)})
    for k, (ids, p0, p1) in enumerate(walk):
        plain.step(ids, p0, p1, t=(k + 1) * 0.01, dt=0.01)
        same.step(ids, p0, p1, t=(k + 1) * 0.01, dt=0.01)
    assert outcome(same) == outcome(plain) and same.checks == plain.checks


def mixed_radii(n):
    return {i: (0.15, 0.4, R)[i % 3] for i in range(n)}


@pytest.mark.parametrize("seed,n,side", [(2, 40, 8.0), (5, 12, 25.0), (6, 3, 25.0)])
@pytest.mark.parametrize("few", [1, jmod._FEW])
def test_array_broad_phase_equals_visiting_every_pair_with_mixed_radii(seed, n, side, few,
                                                                       monkeypatch):
    """As the single-radius test, with discs of 0.15, 0.4 and 0.25 m: every result equal,
    the minimum separation too (the least gap need not be between the nearest centres)."""
    monkeypatch.setattr(jmod, "_FEW", few)
    arena = (side, side)
    out = {}
    for step in ("step", "step_per_pair"):
        j = Judge(R, OBSTACLES, arena, radii=mixed_radii(n))
        for k, (ids, p0, p1) in enumerate(random_walks(seed, n, 1000, arena=arena)):
            getattr(j, step)(ids, p0, p1, t=(k + 1) * 0.01, dt=0.01)
        out[step] = outcome(j)
    assert out["step"] == out["step_per_pair"]
    assert out["step"]["judge_disagreements"] == 0
    if side == 8.0:
        assert out["step"]["judge_agent_agent"] > 0 and out["step"]["judge_agent_obstacle"] > 0


def test_least_gap_of_mixed_radii_is_not_the_nearest_centres():
    """Two small discs 1.0 m apart (gap 0.7) and two big ones 1.3 m apart (gap 0.5): the
    minimum separation is the big pair's, at an instant and over a step."""
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0], [11.3, 0.0]])
    radii = {0: 0.15, 1: 0.15, 2: 0.4, 3: 0.4}
    for step in ("step", "step_per_pair"):
        j = Judge(R, radii=radii)
        getattr(j, step)([0, 1, 2, 3], pos, pos, t=0.01, dt=0.01)
        assert abs(j.min_separation - 0.5) < 1e-9
    j = Judge(R, radii=radii)
    j.instant(pos, [0, 1, 2, 3])
    assert abs(j.min_separation - 0.5) < 1e-9
    j = Judge(R)
    j.instant(pos)
    assert abs(j.min_separation - 0.5) < 1e-9                # four default discs: 1.0 - 0.5
    # every body's nearest centre is at a gap of 0.3; the two big ones are 0.2 apart
    pos = np.array([[-0.75, 0.0], [0.0, 0.0], [1.0, 0.0], [1.75, 0.0]])
    radii = {0: 0.05, 1: 0.4, 2: 0.4, 3: 0.05}
    for step in ("step", "step_per_pair", "instant"):
        j = Judge(R, radii=radii)
        if step == "instant":
            j.instant(pos, [0, 1, 2, 3])
        else:
            getattr(j, step)([0, 1, 2, 3], pos, pos, t=0.01, dt=0.01)
        assert abs(j.min_separation - 0.2) < 1e-9


def test_watch_passes_radii_to_its_judge():
    from world.config import PhysicsConfig, Scenario
    sc, phys = Scenario.load("flock"), PhysicsConfig()
    w = jmod.Watch(sc, phys, radii={3: 0.4})
    assert w.judge.radius_of(3) == 0.4 and w.judge.radius_of(0) == phys.radius
    assert jmod.Watch(sc, phys).judge.radii == {}


def test_watch_area_fraction_sums_each_disc():
    """The summary's area fraction: n discs of the default radius, or each agent's own."""
    from types import SimpleNamespace as NS

    from world.config import PhysicsConfig, Scenario
    sc, phys = Scenario.load("flock"), PhysicsConfig()
    area = sc.arena[0] * sc.arena[1]
    spawn = [(5.0, 5.0), (10.0, 10.0), (15.0, 15.0)]
    got = []
    for radii in (None, {0: 0.4, 1: 0.15}):
        w = jmod.Watch(sc, phys, radii=radii)
        w.start(NS(info=NS(goals=[(1.0, 1.0)] * 3, n=3, spawn=spawn),
                   request_stop=lambda why: None))
        end = NS(pymunk_collisions={"agent_agent": 0, "agent_obstacle": 0}, statuses={},
                 spawn=spawn, alive=(0, 1, 2), sim_t=0.0)
        got.append(w.summary(end)["avoidance"]["area_fraction"])
    assert got == [round(3 * math.pi * phys.radius ** 2 / area, 5),
                   round(math.pi * (0.4 ** 2 + 0.15 ** 2 + phys.radius ** 2) / area, 5)]
