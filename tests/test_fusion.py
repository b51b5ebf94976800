"""Map fusion as a pure mechanism: idempotent, order-free merges, no double counting over
relays, bounded bytes, and bad input rejected (counted), never a crash."""

import math

import numpy as np

from agent.fusion import HEADER, L_CLAMP, Q, MapFusion, dequantize, quantize
from mesh.rng import stream

ARENA = (8.0, 8.0)


def scanned(me, x, y, now=0.0, budget=100000):
    """A fusion state with one synthetic scan from (x, y): 8 rays, some hit at 1.5 m."""
    f = MapFusion(me, ARENA, 0.5, budget_bytes=budget)
    scan = [1.25 if k % 2 else 4.0 for k in range(8)]
    f.integrate_scan(x, y, scan, 4.0, 0.25, now)
    return f


def own_q(f):
    """The own layer as the receivers see it (int8 quantized)."""
    return dequantize(quantize(f.own.L), f.own.L.shape)


def test_own_scan_marks_free_and_hit():
    f = scanned(0, 4.0, 4.0)
    L = f.own.L
    assert (L < 0).sum() > 10 and (L > 0).sum() >= 4
    assert L.max() <= L_CLAMP and L.min() >= -L_CLAMP


def test_merge_idempotent_and_order_free():
    a, b = scanned(0, 2.0, 2.0), scanned(1, 6.0, 6.0)
    msg_a, msg_b = a.outgoing(1.0), b.outgoing(1.0)
    c1, c2 = MapFusion(2, ARENA), MapFusion(2, ARENA)
    for m in (msg_a, msg_b, msg_a, msg_b, msg_a):
        assert c1.receive(m)
    for m in (msg_b, msg_a):
        assert c2.receive(m)
    assert np.array_equal(c1.fused(), c2.fused())
    assert c1.duplicates > 0
    expect = np.clip(own_q(a) + own_q(b), -L_CLAMP, L_CLAMP)
    assert np.allclose(c1.fused(), expect, atol=1e-6)


def test_relay_does_not_double_count():
    """A -> B -> C and A -> C directly: C counts A's evidence once."""
    a, b, c = scanned(0, 2.0, 2.0), scanned(1, 6.0, 2.0), MapFusion(2, ARENA, budget_bytes=10**5)
    ma = a.outgoing(1.0)
    assert b.receive(ma)
    mb = b.outgoing(1.0)               # b relays a's tiles along with its own
    c.receive(mb)
    c.receive(ma)
    c.receive(b.outgoing(2.0))         # round-robin refresh: everything again
    expect = np.clip(own_q(a) + own_q(b), -L_CLAMP, L_CLAMP)
    assert np.allclose(c.fused(), expect, atol=1e-6)


def test_newer_version_replaces_older():
    a = scanned(0, 2.0, 2.0)
    c = MapFusion(2, ARENA, budget_bytes=10**5)
    c.receive(a.outgoing(1.0))
    a.integrate_scan(2.0, 2.0, [1.25] * 8, 4.0, 0.25, 2.0)    # more evidence, new versions
    c.receive(a.outgoing(5.0))
    assert np.allclose(c.fused(), np.clip(own_q(a), -L_CLAMP, L_CLAMP), atol=1e-6)


def test_budget_bounds_each_broadcast():
    f = scanned(0, 4.0, 4.0, budget=200)
    tile_rec = HEADER.size + 64
    for t in range(5):
        out = f.outgoing(1.0 + t)
        assert len(out) <= max(200, tile_rec)


def test_lossy_line_gossip_converges_to_sum_of_sources():
    """4 agents on a line (only neighbours hear each other), 30 % loss, small budget: after a
    while every agent's fused map is the sum of all four own layers."""
    rng = stream(1, "fusion-test")
    pos = [(1.5, 2.0), (3.5, 6.0), (5.5, 2.0), (6.5, 6.5)]
    fs = [scanned(i, *p, budget=300) for i, p in enumerate(pos)]
    for r in range(400):
        out = [f.outgoing(1.0 + r * 0.1) for f in fs]
        for i, f in enumerate(fs):
            for k in (i - 1, i + 1):
                if 0 <= k < 4 and out[k] and rng.random() > 0.3:
                    f.receive(out[k])
    expect = np.clip(sum(own_q(f) for f in fs), -L_CLAMP, L_CLAMP)
    for f in fs:
        assert np.allclose(f.fused(), np.clip(f.own.L - own_q(f) + expect, -L_CLAMP, L_CLAMP),
                           atol=Q), f.me


def test_bad_input_is_rejected_and_counted():
    a = scanned(0, 2.0, 2.0)
    good = a.outgoing(1.0)
    c = MapFusion(2, ARENA)
    bad = [None, "text", good[:3], good[:HEADER.size + 5], HEADER.pack(0, 60000, 1) + b"x" * 64]
    for b in bad:
        assert c.receive(b) is False
    assert c.rejected == len(bad)
    assert np.count_nonzero(c.fused()) == 0
    assert c.apply(0, 0, 1, b"short") is False and c.rejected == len(bad) + 1
    assert c.receive(good) and np.count_nonzero(c.fused()) > 0


def test_report_round_trips_for_scoring():
    from mesh.mapping import score_map, truth_labels
    f = scanned(0, 4.0, 4.0)
    rep = f.report()["map"]
    lab = truth_labels(ARENA, [], 0.5)
    s = score_map(rep, lab)
    assert s is not None and 0.0 < s["observed_fraction"] <= 1.0
    assert s["error"] is not None and s["error"] <= 0.2
    assert score_map({**rep, "nx": 3}, lab) is None
    assert math.isclose(rep["q"], Q)


def test_a_heard_drone_in_the_scan_is_no_obstacle():
    """Ray 0 (+x) ends 1.0 m out on a drone we hear at (5.5, 4.0); ray 2 (+y) on a wall."""
    scan = [4.0] * 8
    scan[0] = 1.0 - 0.25            # free distance from our edge to the drone's surface
    scan[2] = 1.0
    plain = MapFusion(0, ARENA, 0.5)
    plain.integrate_scan(4.0, 4.0, scan, 4.0, 0.25, 0.0)
    aware = MapFusion(0, ARENA, 0.5)
    aware.integrate_scan(4.0, 4.0, scan, 4.0, 0.25, 0.0, movers=[(5.25, 4.0)], mover_r=0.5)
    drone, wall = plain.own.cell_of(5.0, 4.0), plain.own.cell_of(4.0, 5.25)
    assert plain.own.L[drone] > 0 and aware.own.L[drone] == 0       # no hit painted
    assert aware.own.L[wall] > 0 and aware.own.L[wall] == plain.own.L[wall]
    between = plain.own.cell_of(4.6, 4.0)
    assert aware.own.L[between] < 0                                   # the free run stays


def ray_by_ray(layer, x, y, scan, scan_range, radius, movers=(), mover_r=0.0):
    """The scan as ``integrate_ray`` takes it, one ray after another (the reference the
    vectorized walk must match bit for bit)."""
    touched, n, r2 = set(), len(scan), mover_r * mover_r
    for k, d in enumerate(scan):
        hit = d < scan_range - 1e-6
        dist = d + radius if hit else scan_range
        a = 2 * math.pi * k / n
        mover = hit and any((x + dist * math.cos(a) - qx) ** 2
                            + (y + dist * math.sin(a) - qy) ** 2 < r2 for qx, qy in movers)
        touched |= layer.integrate_ray(x, y, a, dist, scan_range + radius if hit else scan_range,
                                       start=radius, mover=mover)
    return touched


def test_the_vectorized_scan_makes_the_ray_by_ray_updates_to_the_bit():
    """Many scans from random poses (near walls, rays of every length, drones heard near the
    hits, 8 and 24 rays, layers driven into the clamp): the same cells, the same floats."""
    from agent.fusion import OccupancyLayer
    rng = stream(7, "test", "vector-scan")
    clamped = 0
    for trial in range(60):
        n_rays = 8 if trial % 3 else 24
        fast, slow = OccupancyLayer((10.0, 7.5), 0.5), OccupancyLayer((10.0, 7.5), 0.5)
        for _ in range(25 if trial % 5 else 150):        # 150 scans: into the clamp
            x, y = rng.uniform(-0.5, 10.5), rng.uniform(-0.5, 8.0)
            scan = [float(s) for s in rng.uniform(0.0, 4.5, n_rays)]
            scan = [4.0 if s > 4.0 else s for s in scan]
            movers = [(x + rng.uniform(-3, 3), y + rng.uniform(-3, 3)) for _ in range(3)]
            a = fast.integrate_scan(x, y, scan, 4.0, 0.25, movers, 0.5)
            b = ray_by_ray(slow, x, y, scan, 4.0, 0.25, movers, 0.5)
            assert a == b and list(a) == list(b)     # the same cells, iterated alike
        assert np.array_equal(fast.L, slow.L)
        assert fast.L.min() >= -L_CLAMP and fast.L.max() <= L_CLAMP
        clamped += int(np.isclose(fast.L.min(), -L_CLAMP))
    assert clamped >= 5             # the clamp's order of updates was exercised
