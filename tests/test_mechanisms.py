"""Pure mechanisms of the core: consensus, neighbour table, planner, truth metrics."""

import math

import numpy as np
import pytest

from agent.consensus import vicsek_heading
from mesh.geometry import wrap
from agent.neighbours import NeighbourTable
from agent.planner import GridMap, astar, path_length, plan
from agent.steering import scan_repulsion
from mesh.messages import Heartbeat
from mesh.rng import stream
from mesh.metrics import order_parameter, steady_mean
from world.shortest import shortest_path


def test_vicsek_averages_unit_vectors_not_angles():
    rng = stream(0, "t")
    # +179 deg and -179 deg average to 180 deg, not to 0
    h = vicsek_heading(math.radians(179), [math.radians(-179)], 0.0, rng)
    assert abs(abs(h) - math.pi) < 1e-9


def test_vicsek_noise_is_bounded_by_eta():
    rng = stream(0, "t")
    for _ in range(1000):
        h = vicsek_heading(0.5, [0.5, 0.5], 0.3, rng)
        assert abs(wrap(h - 0.5)) <= 0.15 + 1e-12


def test_vicsek_model_converges_on_a_connected_graph():
    """Discrete-time Vicsek over a fixed ring+chords graph: order -> ~1 with eta = 0.3."""
    rng = stream(1, "t")
    n = 12
    th = rng.uniform(-math.pi, math.pi, n)
    nbrs = [[(i - 1) % n, (i + 1) % n, (i + 3) % n] for i in range(n)]
    for _ in range(200):
        th = np.array([vicsek_heading(th[i], [th[j] for j in nbrs[i]], 0.3, rng) for i in range(n)])
    phi = abs(np.exp(1j * th).mean())
    assert phi > 0.97


def hb(i, seq, t, heading=0.0):
    return Heartbeat(id=i, seq=seq, t=t, x=0, y=0, vx=0, vy=0, heading=heading)


def test_neighbour_table_expiry_gaps_and_restart():
    nt = NeighbourTable(own_id=0, timeout=0.5)
    assert not nt.update(hb(0, 1, 1.0), 1.0)          # our own
    assert nt.update(hb(1, 1, 1.0), 1.0)
    assert nt.update(hb(1, 4, 1.1), 1.1)              # seq 2, 3 missing
    assert nt.gaps == 2
    assert not nt.update(hb(1, 3, 1.05), 1.12)        # late, older packet
    assert nt.stale == 1
    assert nt.update(hb(1, 1, 5.0), 1.2)              # restarted sender: seq 1 again, later stamp
    assert nt.ids() == [1]
    assert nt.expire(1.6) == []
    assert nt.expire(1.8) == [1]
    assert nt.ids() == []


def test_planner_optimal_on_empty_map():
    p = plan((10.0, 10.0), [], (1.0, 1.0), (9.0, 9.0), clearance=0.3)
    assert path_length(p) == pytest.approx(math.dist((1, 1), (9, 9)), rel=1e-6)


def test_planner_near_shortest_around_a_wall():
    wall = [[4.0, 0.0], [5.0, 0.0], [5.0, 7.0], [4.0, 7.0]]
    start, goal = (1.0, 1.0), (8.0, 1.0)
    p = plan((10.0, 10.0), [wall], start, goal, clearance=0.3)
    ref, _ = shortest_path(start, goal, [wall], 0.3, (10.0, 10.0))
    grid = GridMap((10.0, 10.0), [wall], 0.3)
    assert all(grid.free_line(a, b) for a, b in zip(p, p[1:]))
    assert path_length(p) <= ref * 1.03
    assert path_length(p) >= ref * 0.99


def test_planner_reports_unreachable():
    box = [[3.0, 0.0], [4.0, 0.0], [4.0, 10.0], [3.0, 10.0]]
    grid = GridMap((10.0, 10.0), [box], 0.3)
    assert astar(grid, (1.0, 5.0), (8.0, 5.0)) is None


def test_shortest_path_reference_exact_case():
    # unit square obstacle, straight line blocked: path hugs two corners
    sq = [[2.0, -1.0], [3.0, -1.0], [3.0, 1.0], [2.0, 1.0]]
    L, path = shortest_path((0.0, 0.0), (5.0, 0.0), [sq], 0.0, (10.0, 10.0))
    expect = math.dist((0, 0), (2, 1)) + 1.0 + math.dist((3, 1), (5, 0))
    # the arena is (0..10) so it cannot go below y = 0 - it goes over the top
    assert L == pytest.approx(expect, rel=1e-5)


def test_order_parameter_extremes():
    aligned = np.array([[1.0, 0.0]] * 5)
    assert order_parameter(aligned) == pytest.approx(1.0)
    opposed = np.array([[1.0, 0.0], [-1.0, 0.0]])
    assert order_parameter(opposed) == pytest.approx(0.0, abs=1e-12)
    assert order_parameter(np.zeros((3, 2))) == 0.0
    assert steady_mean([(0, 0.0), (1, 0.0), (2, 1.0), (3, 1.0)]) == 1.0


def test_flock_push_bends_away_from_what_lies_ahead_not_from_what_it_passes():
    """8 rays (0, 45, ..., 315 degrees); flying along +x (heading 0)."""
    far = 10.0
    abeam = [far] * 8
    abeam[2] = 0.3                     # a drone 0.3 m off to the left (+y), beyond NEAR
    assert math.hypot(*scan_repulsion(abeam, 1.2, heading=0.0, near=0.2)) < 1e-12
    assert scan_repulsion(abeam, 1.2)[1] < -0.7          # the all-round push: a swerve
    ahead = [far] * 8
    ahead[1] = 0.3                     # the same drone 45 degrees ahead-left
    rx, ry = scan_repulsion(ahead, 1.2, heading=0.0, near=0.2)
    assert rx < 0 and ry < 0 and math.isclose(math.hypot(rx, ry), 0.75 * math.cos(math.pi / 4))
    close = [far] * 8
    close[2] = 0.1                     # within NEAR: pushes from abeam too
    assert scan_repulsion(close, 1.2, heading=0.0, near=0.2)[1] < -0.9
