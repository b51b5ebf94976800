"""CBBA as a pure function: conflict resolution, ties, lossy and reordered message delivery."""

import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from agent.cbba import (NONE, CbbaMsg, CbbaParams, CbbaState, Task, build_bundle, decode_msg,
                        encode_msg, make_msg, receive, step)
from mesh.rng import stream


def simulate(n, m, capacity=1, graph="line", loss=0.0, seed=0, rounds=400, shuffle=False):
    """Synchronous rounds over a fixed graph; every agent knows its own tasks at first only
    (tasks spread by gossip). Returns (states, positions, round of the last change)."""
    rng = stream(seed, "cbba-test")
    pos = [tuple(rng.uniform(0, 20, 2)) for _ in range(n)]
    tasks = [Task(j, *rng.uniform(0, 20, 2), 1.0) for j in range(m)]
    p = CbbaParams(capacity=capacity, speed=1.0)
    sts = [CbbaState(i, p) for i in range(n)]
    for j, t in enumerate(tasks):      # each task is first known by one agent only
        sts[j % n].learn([t])
    if graph == "line":
        nbrs = [[k for k in (i - 1, i + 1) if 0 <= k < n] for i in range(n)]
    else:
        nbrs = [[k for k in range(n) if k != i] for i in range(n)]
    last_change = 0
    for r in range(1, rounds + 1):
        out = [make_msg(st) for st in sts]
        changed = False
        for i, st in enumerate(sts):
            heard = [out[k] for k in nbrs[i] if rng.random() >= loss]
            if shuffle:
                rng.shuffle(heard)
            changed |= step(st, pos[i], heard, now=float(r))
        if changed:
            last_change = r
    return sts, pos, tasks, last_change


def check_conflict_free(sts, m):
    owners = {}
    for st in sts:
        for j in st.bundle:
            owners.setdefault(j, []).append(st.me)
    doubles = [j for j, o in owners.items() if len(o) > 1]
    agree = all(st.winners() == sts[0].winners() for st in sts)
    return owners, doubles, agree


@pytest.mark.parametrize("graph,loss,shuffle", [("full", 0.0, False), ("line", 0.0, False),
                                                ("line", 0.2, True), ("full", 0.2, True)])
def test_converges_conflict_free(graph, loss, shuffle):
    n, m = 8, 8
    sts, pos, tasks, last = simulate(n, m, graph=graph, loss=loss, shuffle=shuffle)
    owners, doubles, agree = check_conflict_free(sts, m)
    assert doubles == []
    assert agree, "all agents hold the same winner list"
    assert sorted(owners) == list(range(m)), "every task claimed"
    # converged well within the N_tasks * diameter bound (line graph: diameter n-1)
    diameter = n - 1 if graph == "line" else 1
    assert last <= m * diameter * (3 if loss else 1) + 10, last


def test_capacity_two_assigns_everything_once():
    sts, pos, tasks, last = simulate(4, 8, capacity=2, graph="line")
    owners, doubles, agree = check_conflict_free(sts, 8)
    assert doubles == [] and agree and len(owners) == 8
    assert all(len(st.bundle) == 2 for st in sts)


def test_greedy_cost_close_to_hungarian():
    """CBBA with capacity 1 is sequential greedy: measured gap vs Hungarian stays modest."""
    gaps = []
    for seed in range(5):
        sts, pos, tasks, _ = simulate(8, 8, graph="full", seed=seed)
        cost = sum(math.dist(pos[st.me], (tasks[st.bundle[0]].x, tasks[st.bundle[0]].y))
                   for st in sts)
        c = np.array([[math.dist(p, (t.x, t.y)) for t in tasks] for p in pos])
        r, k = linear_sum_assignment(c)
        opt = c[r, k].sum()
        assert cost >= opt - 1e-9
        gaps.append(cost / opt - 1)
    assert np.mean(gaps) < 0.35, gaps


def test_tie_goes_to_lower_id():
    p = CbbaParams()
    a, b = CbbaState(3, p), CbbaState(5, p)
    t = Task(0, 1.0, 0.0)
    a.learn([t]), b.learn([t])
    build_bundle(a, (0.0, 0.0))       # both 1 m away: identical bids
    build_bundle(b, (2.0, 0.0))
    assert a.y[0] == pytest.approx(b.y[0])
    receive(b, make_msg(a), 1.0)
    receive(a, make_msg(b), 1.0)
    assert a.z[0] == b.z[0] == 3
    assert b.bundle == [] and a.bundle == [0]


def test_outbid_releases_later_tasks():
    p = CbbaParams(capacity=2)
    a = CbbaState(0, p)
    a.learn([Task(0, 1, 0), Task(1, 2, 0)])
    build_bundle(a, (0.0, 0.0))
    assert a.bundle == [0, 1]
    # agent 1 is much closer to task 0 and says so: a loses 0 and must release 1 as well
    msg = CbbaMsg(1, {0: 99.0}, {0: 1}, {1: 1.0})
    receive(a, msg, 1.0)
    assert a.bundle == []
    assert a.z[0] == 1 and a.z[1] == NONE


def test_old_information_does_not_override_newer():
    """A relayed message with an older timestamp about agent 2 must not undo newer news."""
    p = CbbaParams()
    a = CbbaState(0, p)
    a.learn([Task(0, 5, 5)])
    a.y[0], a.z[0], a.s[2] = 50.0, 2, 10.0
    stale = CbbaMsg(1, {0: 0.0}, {0: 3}, {1: 11.0, 3: 1.0, 2: 5.0})
    receive(a, stale, 11.0)
    # sender's news about 3 is newer than ours (we have none) but its news about 2 is older
    # (5 < 10) and its bid does not beat 2's: the table says leave
    assert a.z[0] == 2


def test_wire_roundtrip_and_bad_input():
    p = CbbaParams()
    a = CbbaState(0, p)
    a.learn([Task(0, 1, 2, 0.5), Task(1, 3, 4, 0.5)])
    build_bundle(a, (0, 0))
    a.s[0] = 7.0
    d = encode_msg(make_msg(a), a.bundle)
    m = decode_msg(0, d)
    assert m.z == a.z and m.y == pytest.approx(a.y) and m.s == a.s
    bad = [None, {}, {**d, "z": ["x"] * len(d["ids"])}, {**d, "y": [float("nan")] * len(d["ids"])},
           {**d, "ids": d["ids"] + [9]}, {**d, "z": [10**6] * len(d["ids"])},
           {**d, "tasks": [[1, 2]]}, {**d, "st": [float("inf")]}]
    for b in bad:
        assert decode_msg(0, b) is None


def test_late_tasks_rebid_matches_sequential_greedy_on_a_line():
    """Tasks known by one agent each spread hop by hop; rebuilding the bundle on news makes
    the converged assignment equal the centralized sequential greedy one (not worse)."""
    for seed in range(3):
        sts, pos, tasks, _ = simulate(10, 10, graph="line", seed=seed)
        c = np.array([[math.dist(p, (t.x, t.y)) for t in tasks] for p in pos])
        cost = sum(c[st.me, st.bundle[0]] for st in sts)
        g, total = c.copy(), 0.0
        for _ in range(10):
            i, j = np.unravel_index(int(np.argmin(g)), g.shape)
            total += c[i, j]
            g[i, :], g[:, j] = np.inf, np.inf
        assert cost == pytest.approx(total)


def test_serviced_task_is_never_reauctioned():
    from agent.cbba import mark_done
    p = CbbaParams()
    a, b = CbbaState(0, p), CbbaState(1, p)
    t = Task(0, 5.0, 0.0)
    a.learn([t])
    build_bundle(a, (0.0, 0.0))          # a wins from 5 m away and services it
    mark_done(a, 0)
    b.learn([t])
    step(b, (5.0, 0.0), [make_msg(a)], 1.0)   # b is now on top of the task: still a's
    assert b.z[0] == 0 and b.bundle == []
    step(a, (9.0, 9.0), [make_msg(b)], 2.0)   # news makes a replan: the done task stays
    assert a.bundle == [0] and a.z[0] == 0


def test_allocate_shell_counts_malformed_input_and_never_crashes():
    from types import SimpleNamespace as NS
    from agent.missions import Allocate
    from agent.neighbours import NeighbourTable
    a = Allocate(0, np.random.default_rng(0))
    m = NS(params={}, vmax=1.0)
    readings = ([[0, 1.0, 2.0, 1.0]], [["x"]], [[1, 2]], "bad", [None], [[0, 1, 2, math.nan]])
    for sensed in readings:
        v = NS(mission=m, sensed={"tasks": sensed}, neighbours=NeighbourTable(0, 0.6),
               x=0.0, y=0.0, now=1.0)
        a.cbba_tick(v)
    assert a.bad == 4 and list(a.st.tasks) == [0]
    assert a.st.bundle == [0]
