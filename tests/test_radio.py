"""The radio model's statistics: range, loss vs distance, delay, fault overlays."""

import numpy as np
import pytest

from mesh.rng import stream
from world.config import RadioConfig
from world.radio import PerfectRadio, RadioEffect, RadioModel
from world.spatial import Snapshot


def line_snapshot(distances):
    """Agent 0 at the origin, agent k at (distances[k-1], 0)."""
    xs = [0.0] + list(distances)
    pos = np.array([[x, 0.0] for x in xs])
    return Snapshot(0.0, list(range(len(xs))), pos, np.zeros_like(pos))


def test_out_of_range_never_delivered():
    cfg = RadioConfig(range=5.0, base_loss=0.0, edge_loss=0.0)
    m = RadioModel(cfg, stream(1, "t"))
    snap = line_snapshot([1.0, 4.99, 5.01, 30.0])
    got = set()
    for _ in range(2000):
        got |= {j for j, _ in m.route(0, snap, 0.0)}
    assert got == {1, 2}
    assert m.counters.dropped_range == 2 * 2000
    assert m.counters.delivered == 2 * 2000


def test_loss_grows_with_distance_as_configured():
    cfg = RadioConfig(range=10.0, base_loss=0.05, edge_loss=0.4)
    m = RadioModel(cfg, stream(2, "t"))
    snap = line_snapshot([0.5, 5.0, 9.5])
    trials = 20000
    hits = {1: 0, 2: 0, 3: 0}
    for _ in range(trials):
        for j, _ in m.route(0, snap, 0.0):
            hits[j] += 1
    for j, d in ((1, 0.5), (2, 5.0), (3, 9.5)):
        expected = 1 - cfg.loss_at(d)
        assert abs(hits[j] / trials - expected) < 0.015, (j, hits[j] / trials, expected)
    assert hits[1] > hits[2] > hits[3]


def test_delay_fixed_plus_jitter():
    cfg = RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0, delay_ms=20.0, jitter_ms=10.0)
    m = RadioModel(cfg, stream(3, "t"))
    snap = line_snapshot([1.0])
    delays = np.array([m.route(0, snap, 0.0)[0][1] for _ in range(5000)]) * 1000
    assert delays.min() >= 20.0 and delays.max() <= 30.0
    assert abs(delays.mean() - 25.0) < 0.3


def test_seeded_reproducible():
    cfg = RadioConfig(range=10.0, base_loss=0.3)
    snap = line_snapshot([1.0, 2.0, 3.0, 8.0])
    a = [RadioModel(cfg, stream(9, "r")).route(0, snap, 0.0) for _ in range(1)]
    runs = []
    for _ in range(2):
        m = RadioModel(cfg, stream(9, "r"))
        runs.append([tuple(m.route(0, snap, 0.0)) for _ in range(200)])
    assert runs[0] == runs[1]
    assert a


def test_partition_and_burst_loss_effects_have_windows():
    cfg = RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0)
    m = RadioModel(cfg, stream(4, "t"))
    snap = line_snapshot([1.0, 2.0])
    m.effects.append(RadioEffect(start=1.0, end=2.0, agents=frozenset({2}), partition=True))
    assert {j for j, _ in m.route(0, snap, 0.5)} == {1, 2}
    assert {j for j, _ in m.route(0, snap, 1.5)} == {1}
    assert {j for j, _ in m.route(0, snap, 2.5)} == {1, 2}
    m.effects.append(RadioEffect(start=3.0, end=4.0, loss=1.0))
    assert m.route(0, snap, 3.5) == []


def test_perfect_radio_is_all_to_all():
    m = PerfectRadio(RadioConfig(), stream(0, "p"))
    snap = line_snapshot([1.0, 100.0, 1000.0])
    assert sorted(j for j, _ in m.route(0, snap, 0.0)) == [1, 2, 3]


def test_snapshot_degree_and_components():
    pos = np.array([[0, 0], [1, 0], [2, 0], [10, 0]], dtype=float)
    s = Snapshot(0.0, [0, 1, 2, 3], pos, np.zeros_like(pos))
    assert s.mean_degree(1.5) == pytest.approx(2 * 2 / 4)
    assert s.components(1.5) == 2
    assert sorted(j for j, _ in s.within(1, 1.5)) == [0, 2]
