"""Coverage as pure functions: the agents' knowledge grid (idempotent OR merge), the target
choice from local knowledge, and the world's truth coverage / floor."""

import math

import numpy as np

from agent.coverage import CoverageGrid, choose_target
from mesh.coverage import TruthCoverage, random_search_fraction
from mesh.rng import stream


def test_mark_disc_and_fraction():
    g = CoverageGrid((10.0, 10.0), 0.5)
    new = g.mark_disc(5.0, 5.0, 1.0)
    assert new == int(g.covered.sum()) > 0
    assert g.mark_disc(5.0, 5.0, 1.0) == 0
    assert math.isclose(g.fraction(), new / 400)
    assert g.is_covered_point(5.0, 5.0) and not g.is_covered_point(0.2, 0.2)
    assert g.mark_disc(-50, -50, 1.0) == 0          # off the arena: nothing, no crash


def test_merge_is_idempotent_commutative_and_checks_size():
    a, b = CoverageGrid((8.0, 6.0)), CoverageGrid((8.0, 6.0))
    a.mark_disc(1, 1, 1.0)
    b.mark_disc(6, 4, 1.5)
    ab, ba = CoverageGrid((8.0, 6.0)), CoverageGrid((8.0, 6.0))
    for bits in (a.to_bits(), b.to_bits(), a.to_bits()):
        assert ab.merge_bits(bits)
    for bits in (b.to_bits(), a.to_bits()):
        assert ba.merge_bits(bits)
    assert np.array_equal(ab.covered, ba.covered)
    assert np.array_equal(ab.covered, a.covered | b.covered)
    before = ab.covered.copy()
    for bad in (b"", b"\x00" * 3, "nope", None):
        assert ab.merge_bits(bad) is False
    assert np.array_equal(ab.covered, before)


def test_target_stays_in_own_voronoi_region():
    g = CoverageGrid((10.0, 10.0), 0.5)
    me, other = (2.0, 5.0), (8.0, 5.0)
    for _ in range(30):
        t = choose_target(g, me, [other])
        assert math.dist(t, me) <= math.dist(t, other) + 1e-9
        g.mark_disc(*t, 1.0)
    g.covered[:] = True
    assert choose_target(g, me, [other]) is None


def test_empty_region_falls_back_to_anywhere():
    g = CoverageGrid((10.0, 10.0), 0.5)
    g.covered[:, :10] = True                       # everything near me is swept
    t = choose_target(g, (1.0, 5.0), [(6.0, 5.0)])
    assert t is not None and t[0] > 5.0


def sweep(n, arena=(12.0, 12.0), r=1.0, v=1.0, dt=0.1, share=True, t_max=400.0):
    """Kinematic agents running the real target choice; returns time to 95 % (truth)."""
    truth = TruthCoverage(arena, [], r, 0.5)
    grids = [CoverageGrid(arena, 0.5) for _ in range(n)]
    pos = np.array([[0.5 + 0.3 * i, 0.5] for i in range(n)])
    t = 0.0
    while t < t_max:
        for i, g in enumerate(grids):
            g.mark_disc(*pos[i], r)
            if share:
                for k in range(n):
                    if k != i:
                        g.mark_disc(*pos[k], r)
        if truth.sweep(pos, t) >= 0.95:
            return t
        for i, g in enumerate(grids):
            others = [tuple(pos[k]) for k in range(n) if k != i] if share else []
            tgt = choose_target(g, tuple(pos[i]), others)
            if tgt is None:
                continue
            d = np.subtract(tgt, pos[i])
            L = float(np.hypot(*d))
            pos[i] += d if L < v * dt else d / L * v * dt
        t += dt
    return None


def test_policy_beats_random_search_and_scales():
    t0 = lambda n: 144.0 / (n * 1.0 * 2.0)
    t1, t4 = sweep(1), sweep(4)
    assert t1 is not None and t4 is not None
    assert t1 / t0(1) < 3.0 and t4 / t0(4) < 3.0       # below Koopman's random search
    assert t1 / t4 > 2.0                               # roughly 1/n (4 agents, > 2x faster)


def test_truth_coverage_floor_and_obstacles():
    box = [[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]]
    tc = TruthCoverage((8.0, 8.0), [box], 1.0, 0.5)
    assert math.isclose(tc.area, 64.0 - 4.0)
    assert math.isclose(tc.floor_s(2, 1.0), 60.0 / 4.0)
    f = tc.sweep(np.array([[3.0, 3.0]]), 0.0)       # inside the obstacle: no valid cell there
    assert f == 0.0 and tc.t95 is None
    xs = np.array([[x + 0.5, y + 0.5] for x in range(8) for y in range(8)])
    assert tc.sweep(xs, 7.0) == 1.0 and tc.t95 == 7.0
    assert math.isclose(random_search_fraction(3.0), 0.9502, abs_tol=1e-3)


def test_marking_many_discs_at_once_is_marking_each():
    """The batched mark (a tick's heard neighbours) gives the same cells and the same sweep
    times as one call per disc, at the edges of the arena too."""
    rng = stream(3, "test", "mark-discs")
    for trial in range(40):
        one, many = CoverageGrid((10.0, 7.3), 0.5), CoverageGrid((10.0, 7.3), 0.5)
        k = int(rng.integers(1, 14))
        xs, ys = rng.uniform(-1.0, 11.0, k), rng.uniform(-1.0, 8.3, k)
        ts = rng.uniform(0.0, 50.0, k)
        r = float(rng.choice([0.3, 1.0, 1.5, 2.2]))
        timed = trial % 2 == 0
        for x, y, t in zip(xs, ys, ts):
            one.mark_disc(float(x), float(y), r, float(t) if timed else None)
        many.mark_discs(list(xs), list(ys), r, list(ts) if timed else None)
        assert np.array_equal(one.covered, many.covered)
        assert np.array_equal(one.seen, many.seen)
        assert one.covered.any()
