"""Start layouts for any number of agents (world/layouts.py): every scenario either places n
agents inside its arena, on free ground, at its spacing, or says in one line how many its
arena holds (and that many do fit, one more does not); the layouts the scenarios were drawn
for stay exactly as they were."""

from __future__ import annotations

import hashlib
import json
import math
import re

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mesh.rng import stream
from world.config import SCENARIO_DIR, PhysicsConfig, Scenario
from world.layouts import (LAYOUTS, clip_area, free_area, hex_subset, pack, ring_counts,
                           saturate)
from world.physics import Arena

SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
SIZES = (1, 7, 30, 96, 192)
R = PhysicsConfig().radius

# sha256 (first 16 hex) of the seed-0 starts and goals, rounded to 1e-9 m, for the swarm
# sizes the tests and benchmarks run each scenario with: the layouts as the scenarios were
# drawn. A change here moves every recorded figure of that scenario.
DRAWN = {
    "flock/1": "42da8fb031f17346",
    "flock/3": "f2f28be967c01673",
    "flock/4": "c8107791c69f9ae6",
    "flock/6": "d385a0decedd01c3",
    "flock/12": "4cde8fff9b0a9c5d",
    "mission/12": "047cc87377b67793",
    "coverage/1": "1b15672cb9524bed",
    "coverage/2": "85ca7ab58c685e2e",
    "coverage/4": "c32e0b0bd0cb413f",
    "coverage/8": "0a0d0d450693b58d",
    "coverage/12": "e05e630fb27306e4",
    "mapping/1": "e40bb6302f0e507d",
    "mapping/6": "1b02963a61ea408c",
    "mapping/12": "73492bfea0944213",
    "allocation/6": "e28abc83c8a9f488",
    "allocation/12": "7d4a6cc5a61625b4",
    "antipodal/12": "756e87c32728400d",
    "antipodal/24": "4e1b4a57e28bb777",
    "dense/20": "2e70dc10c76c553a",
    "crossing/12": "cca8035573139547",
    "baseline/1": "3af8f19cd1e331e7",
    "flock_scale/12": "6c2821ee867ca4ed",
    "flock_scale/24": "3679ccc106b6ba10",
    "flock_scale/48": "42238f2578258935",
    "flock_scale/96": "e75545991f248418",
}


def place(sc: Scenario, n: int, seed: int = 0):
    arena = Arena(sc, PhysicsConfig())
    starts, goals = LAYOUTS[sc.layout](sc, n, stream(seed, "world", "spawn"), arena)
    return arena, starts, goals


def spacing_of(sc: Scenario) -> float:
    """The least distance the scenario's layout promises between two starts (or goals)."""
    p = sc.params
    if sc.layout == "antipodal":
        return 2 * float(p["circle_radius"]) * math.sin(math.pi / sc.reference_agents)
    if sc.layout == "crossing":
        return float(p.get("gap", 1.0))
    if sc.layout == "dense":
        return float(p.get("min_spacing", 4 * R))
    if sc.layout == "lattice":
        return min(0.8 * float(p.get("lattice_spacing", 4.0)), 4 * R)
    return 4 * R


def check_points(sc: Scenario, arena: Arena, pts, n: int) -> None:
    assert len(pts) == n
    p = np.asarray(pts, dtype=float).reshape(-1, 2)
    w, h = sc.arena
    assert (p >= 2 * R - 1e-9).all() and (p[:, 0] <= w - 2 * R + 1e-9).all() \
        and (p[:, 1] <= h - 2 * R + 1e-9).all(), "outside the arena"
    assert all(arena.free_at(x, y, R) for x, y in pts), "a disc overlaps an obstacle"
    if n > 1:
        d, _ = cKDTree(p).query(p, k=2)
        assert d[:, 1].min() >= spacing_of(sc) - 1e-9, d[:, 1].min()


def check_layout(sc: Scenario, n: int) -> None:
    arena, starts, goals = place(sc, n)
    check_points(sc, arena, starts, n)
    if goals is not None:
        check_points(sc, arena, goals, n)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_places_any_n_or_says_what_it_holds(name):
    sc = Scenario.load(name)
    for n in SIZES:
        try:
            check_layout(sc, n)
            continue
        except SystemExit as e:
            msg = str(e)
        assert "\n" not in msg and msg.startswith(f"{name}: {n} agents"), msg
        m = re.search(r"holds at most (\d+);.* need an arena of about (\d+) x (\d+) m$", msg)
        assert m, msg
        most = int(m.group(1))
        assert 1 <= most < n
        assert int(m.group(2)) >= sc.arena[0] and int(m.group(3)) >= sc.arena[1]
        check_layout(sc, most)                   # that many do fit ...
        with pytest.raises(SystemExit):          # ... and one more does not
            place(sc, most + 1)


def scaled(base: Scenario, k: float) -> Scenario:
    """The scenario in an arena k times as wide and high: obstacles and the spawn region's
    centre move with it; the spawn region keeps its size, the circle its spacing."""
    sc = Scenario.load(base.name)
    sc.arena = (base.arena[0] * k, base.arena[1] * k)
    sc.obstacles = [[[x * k, y * k] for x, y in poly] for poly in base.obstacles]
    x0, y0, x1, y1 = base.spawn
    dx, dy = (k - 1) * (x0 + x1) / 2, (k - 1) * (y0 + y1) / 2
    sc.spawn = (x0 + dx, y0 + dy, x1 + dx, y1 + dy)
    if sc.layout == "antipodal":           # the same wall margin, the same spacing or wider
        R0 = base.params["circle_radius"]
        R = R0 + (k - 1) * min(base.arena) / 2
        spacing = 2 * R0 * math.sin(math.pi / base.reference_agents)
        sc.params = {**base.params, "circle_radius": R}
        sc.reference_agents = math.floor(math.pi / math.asin(spacing / (2 * R)))
    return sc


@pytest.mark.parametrize("name", SCENARIOS)
def test_each_layout_grows_to_192_in_an_arena_that_holds_them(name):
    """Each layout at 192 agents, in its scenario's arena made as large as the refusal said
    (and 25 % larger steps if that was not yet enough)."""
    base = Scenario.load(name)
    try:
        check_layout(base, 192)
        return
    except SystemExit as e:
        m = re.search(r"need an arena of about (\d+) x", str(e))
    k = int(m.group(1)) / base.arena[0]
    for _ in range(4):
        try:
            check_layout(scaled(base, k), 192)
            return
        except SystemExit:
            k *= 1.25
    raise AssertionError(f"{name}: 192 agents fit in no arena up to {k:.2f} x its own")


@pytest.mark.parametrize("case", sorted(DRAWN))
def test_the_layouts_scenarios_were_drawn_for_do_not_change(case):
    name, n = case.split("/")
    _, starts, goals = place(Scenario.load(name), int(n), seed=0)
    blob = json.dumps([[[round(float(v), 9) for v in p] for p in starts],
                       None if goals is None else [[round(float(v), 9) for v in p] for p in goals]])
    assert hashlib.sha256(blob.encode()).hexdigest()[:16] == DRAWN[case]


def test_the_default_mission_takes_30_agents():
    """`python -m world --agents 30 --seed 2027` (the default scenario) has room for them."""
    sc = Scenario.load("mission")
    arena, starts, _ = place(sc, 30, seed=2027)
    check_points(sc, arena, starts, 30)


def test_a_grown_spawn_region_keeps_the_reference_density():
    """flock: 30 agents (its reference) in its 8 x 8 m start square; 120 spread over about
    4 x the area (sqrt(120 / 30) = 2 x the side), about the same centre."""
    sc = Scenario.load("flock")
    _, s12, _ = place(sc, 30)
    _, s48, _ = place(sc, 120)
    a12, a48 = (np.ptp(np.asarray(s), axis=0).prod() for s in (s12, s48))
    assert 3.0 < a48 / a12 < 5.0
    assert np.allclose(np.mean(s48, axis=0), (20, 20), atol=1.5)
    x0, y0, x1, y1 = sc.spawn
    assert np.all(np.abs(np.asarray(s48) - (20, 20)) <= (x1 - x0))  # 2 x the half side


def test_antipodal_rings_keep_the_reference_spacing_and_swap_sides():
    sc = Scenario.load("antipodal")
    _, starts, goals = place(sc, 40)
    c = np.array(sc.arena) / 2
    s, g = np.asarray(starts), np.asarray(goals)
    assert np.allclose(s + g, 2 * c)                        # each goal is its opposite point
    radii = np.round(np.hypot(*(s - c).T), 6)
    spacing = 2 * 8.5 * math.sin(math.pi / 24)
    assert radii.max() == pytest.approx(8.5)
    assert len(set(radii)) == 2 and radii.min() == pytest.approx(8.5 - spacing)


def test_ring_counts_fill_as_few_rings_as_hold_n():
    assert ring_counts(8.5, 2 * 8.5 * math.sin(math.pi / 24), 24) == [24]
    c = ring_counts(8.5, 2.2, 30)
    assert sum(c) == 30 and len(c) == 2 and c[0] > c[1]
    assert ring_counts(1.0, 2.2, 3) is None


def test_crossing_adds_columns_only_when_two_do_not_fit():
    sc = Scenario.load("crossing")
    _, s30, _ = place(sc, 30)
    assert len({round(x, 6) for x, _ in s30[:15]}) == 2     # two columns of eight
    _, s50, _ = place(sc, 50)
    assert len({round(x, 6) for x, _ in s50[:25]}) > 2


def test_dense_keeps_its_arena_and_packs_past_random_placement():
    sc = Scenario.load("dense")
    for n in (21, 30, 40):
        check_layout(sc, n)
    with pytest.raises(SystemExit, match="holds at most 46"):   # a 1 m hexagonal lattice
        place(sc, 47)


def test_pack_and_hex_subset_keep_their_spacing_and_the_taken_points():
    free = lambda x, y: not (2 <= x <= 3 and 2 <= y <= 3)      # noqa: E731
    taken = [(1.0, 1.0)]
    pts = pack(np.random.default_rng(3), None, (0, 0, 5, 5), 1.0, free, taken=taken)
    p = np.asarray(pts + taken)
    d, _ = cKDTree(p).query(p, k=2)
    assert d[:, 1].min() >= 1.0 and all(free(x, y) for x, y in pts) and len(pts) > 15
    h = hex_subset(np.random.default_rng(4), 30, (0, 0, 6, 6), 1.0, free)
    q = np.asarray(h)
    d, _ = cKDTree(q).query(q, k=2)
    assert len(h) == 30 and d[:, 1].min() >= 1.0 - 1e-9 and all(free(x, y) for x, y in h)
    assert len(saturate(np.random.default_rng(5), 40, (0, 0, 6, 6), 1.0, free)) == 40


def test_free_area_subtracts_the_obstacles_inside_the_box():
    tri = [(0, 0), (2, 0), (0, 2)]
    assert clip_area(tri, (0, 0, 1, 1)) == pytest.approx(1.0)
    assert clip_area(tri, (5, 5, 6, 6)) == 0.0
    assert free_area((0, 0, 4, 4), [tri]) == pytest.approx(14.0)
