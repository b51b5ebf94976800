"""Crashed claimants, purely: the silence detector's verdicts, CBBA's gone declarations
(spread, refuted by newer news, never taken from a liar about an agent heard a moment ago),
the lease, re-auction of a dead winner's tasks by the survivors (an agent that has done its
work takes only what nobody holds), and the world-side scores of it (re-auction latency,
agents stuck at the end)."""

import math

import pytest

from agent.cbba import (NONE, CbbaParams, CbbaState, Task, declare_gone, decode_msg,
                        encode_msg, make_msg, mark_done, step)
from agent.failure_detector import DetectorParams, SilenceDetector
from mesh.progress import Reauction, StuckWatch


# -- the detector ---------------------------------------------------------------------------

def detector(silence=1.5, reach=6.0, top=1.0):
    return SilenceDetector(0, lambda k: reach, lambda k: top, DetectorParams(silence_s=silence))


def test_a_close_neighbour_that_goes_silent_is_suspected_once():
    d = detector()
    t = 0.0
    while t < 1.0:
        d.heard(1, 1.0, 0.0, t)
        assert d.tick(t, 0.0, 0.0) == []
        t += 0.05
    got = []
    while t < 4.0:                       # silent from 1.0: within 1 + v t < 5 m for 4 s
        got += [(round(t, 2), k) for k in d.tick(t, 0.0, 0.0)]
        t += 0.05
    assert [k for _, k in got] == [1] and 2.45 <= got[0][0] <= 2.6, got


def test_a_neighbour_that_may_have_flown_out_of_earshot_is_not_suspected():
    d = detector()
    d.heard(1, 4.0, 0.0, 0.0)            # 4 m away, top speed 1 m/s: out of 5 m after 1 s
    assert all(d.tick(0.05 * n, 0.0, 0.0) == [] for n in range(1, 200))
    d.heard(2, 1.0, 0.0, 10.0)           # near, but we fly away from where it was
    assert all(d.tick(10.0 + 0.05 * n, -2.0 * 0.05 * n, 0.0) == [] for n in range(1, 100))


def test_an_own_stall_restarts_the_silence_count():
    d = detector()
    d.heard(1, 0.5, 0.0, 0.0)
    assert d.tick(0.05, 0.0, 0.0) == []
    assert d.tick(1.4, 0.0, 0.0) == []   # our own loop stalled 1.35 s: packets were lost here
    got = [(round(1.4 + 0.05 * n, 2), k) for n in range(1, 60)
           for k in d.tick(1.4 + 0.05 * n, 0.0, 0.0)]
    assert got == [(2.9, 1)], got          # 1.5 s of our own ticks after the stall


def test_hearing_it_again_clears_the_verdict():
    d = detector()
    d.heard(1, 0.5, 0.0, 0.0)
    assert [k for n in range(1, 60) for k in d.tick(0.05 * n, 0.0, 0.0)] == [1]
    d.heard(1, 0.5, 0.0, 3.0)
    assert d.tick(3.05, 0.0, 0.0) == []
    assert [k for n in range(1, 60) for k in d.tick(3.0 + 0.05 * n, 0.0, 0.0)] == [1]


# -- CBBA: declarations, the lease, re-auction -----------------------------------------------

P = CbbaParams(lease_s=30.0, grace_s=1.5, open_capacity=True)


def two_tasks():
    return [Task(0, 10.0, 0.0, 1.0), Task(1, -10.0, 0.0, 1.0)]


def settle(sts, pos, t0, rounds=20, links=None, dt=0.05):
    """Synchronous rounds over ``links`` (i -> who it hears; default everyone)."""
    t = t0
    for _ in range(rounds):
        t += dt
        out = {st.me: make_msg(st) for st in sts}
        for st in sts:
            heard = [out[k] for k in (links or {}).get(st.me, out) if k != st.me and k in out]
            step(st, pos[st.me], heard, t)
    return t


def test_a_gone_winner_s_task_is_reauctioned_and_the_declaration_spreads():
    sts = [CbbaState(i, P) for i in range(3)]
    pos = {0: (9.0, 0.0), 1: (-9.0, 0.0), 2: (0.0, 0.0)}
    for st in sts:
        st.learn(two_tasks())
    t = settle(sts, pos, 0.0)
    assert [st.z[0] for st in sts] == [0, 0, 0] and [st.z[1] for st in sts] == [1, 1, 1]
    assert sts[2].bundle == []                          # 2 has no room: nothing left
    # agent 0 dies; agent 1 (its neighbour) hears nothing from it and declares it gone
    alive = sts[1:]
    t = settle(alive, pos, t, rounds=40)                 # 2 s of silence
    assert declare_gone(sts[1], 0)
    assert sts[1].z[0] == NONE and sts[1].released == 1
    # 2 has heard nothing of 0 for 2 s either: it takes the declaration, and bids
    t = settle(alive, pos, t, rounds=5)
    assert 0 in sts[2].gone and sts[2].z[0] == 2 and sts[2].bundle == [0]
    assert sts[1].z[0] == 2 and sts[1].bundle == [1]     # 1 keeps its own task


def test_a_declaration_is_refuted_by_newer_news_and_ignored_by_who_just_heard_it():
    a, b, c = (CbbaState(i, P) for i in range(3))
    for st in (a, b, c):
        st.learn(two_tasks())
    pos = {0: (9.0, 0.0), 1: (-9.0, 0.0), 2: (0.0, 0.0)}
    t = settle([a, b, c], pos, 0.0)
    declare_gone(b, 0)                    # a liar's (or a mistaken) declaration, at once
    step(c, pos[2], [make_msg(b)], t + 0.05)
    assert 0 not in c.gone and c.z[0] == 0   # c heard 0 a moment ago: not gone
    step(b, pos[1], [make_msg(a)], t + 0.1)  # 0 speaks: alive after all
    assert 0 not in b.gone and b.z[0] == 0


def test_the_lease_lapses_a_winner_nobody_has_news_of():
    a, b = CbbaState(0, P), CbbaState(1, P)
    for st in (a, b):
        st.learn(two_tasks())
    pos = {0: (9.0, 0.0), 1: (-9.0, 0.0)}
    t = settle([a, b], pos, 0.0)
    assert b.z[0] == 0
    mark_done(b, 1)                        # b has done its task: it has room again
    step(b, pos[1], [], t + 29.0)
    assert b.z[0] == 0 and not b.gone
    step(b, pos[1], [], t + 31.0)
    assert 0 in b.gone and b.z[0] == 1 and b.bundle == [1, 0]


def test_without_open_capacity_a_done_agent_takes_nothing_more():
    closed = CbbaParams(lease_s=30.0, grace_s=1.5, open_capacity=False)
    for params, expect in ((closed, []), (P, [0])):
        st = CbbaState(1, params)
        st.learn(two_tasks())
        step(st, (-10.0, 0.0), [], 0.0)
        assert st.bundle == [1]
        mark_done(st, 1)
        st.z[0], st.y[0] = NONE, 0.0          # released: nobody holds task 0
        step(st, (-10.0, 0.0), [], 0.1)
        assert [j for j in st.bundle if j not in st.done] == expect


def test_a_done_agent_never_outbids_a_live_claimant():
    a, b = CbbaState(0, P), CbbaState(1, P)
    for st in (a, b):
        st.learn(two_tasks())
    t = settle([a, b], {0: (-20.0, 0.0), 1: (-10.0, 0.0)}, 0.0)   # 0 far from task 0
    mark_done(b, 1)
    t = settle([a, b], {0: (-20.0, 0.0), 1: (9.0, 0.0)}, t)       # done b sits on task 0
    assert a.z[0] == 0 and b.z[0] == 0 and [j for j in b.bundle if j not in b.done] == []


def test_declarations_survive_the_wire_and_bad_ones_are_rejected():
    st = CbbaState(0, P)
    st.learn(two_tasks())
    st.s[3] = 12.5
    declare_gone(st, 3)
    d = encode_msg(make_msg(st), st.path, st.done)
    assert d["ga"] == [3] and d["gt"] == [12.5]
    assert decode_msg(0, d).gone == {3: 12.5}
    for bad in ({"ga": [3], "gt": []}, {"ga": ["x"], "gt": [1.0]}, {"ga": [3], "gt": [math.nan]},
                {"ga": [True], "gt": [1.0]}, {"ga": 3, "gt": 1.0}):
        assert decode_msg(0, {**d, **bad}) is None
    assert "ga" not in encode_msg(make_msg(CbbaState(1, P)))


# -- the world's scores --------------------------------------------------------------------

def test_reauction_latency_is_from_the_fault_to_the_first_claim_by_another_agent():
    r = Reauction()
    r.fault(4, 50.0)
    r.resolve({4: [2, 7], 5: [3]}, serviced={7: (4, 40.0)})   # 7 was done before the crash
    assert r.orphans == {2: (4, 50.0)}
    r.claimed(4, [2], 50.5)                # its own stale word: not a re-auction
    r.claimed(5, [3], 51.0)
    r.claimed(6, [2], 53.25)
    r.claimed(5, [3, 2], 60.0)             # only the first counts
    s = r.summary()
    assert s["orphaned"] == 1 and s["reauctioned"] == 1
    assert s["reauction_latency_s"]["values"] == [3.25] and s["reauction_latency_s"]["p50"] == 3.25


def test_stuck_is_an_open_target_without_progress_for_the_window():
    w = StuckWatch(window_s=20.0)
    for n in range(40):
        t = float(n)
        w.sample([0, 1, 2], [(5.0, 5.0), (0.1 * t, 0.0), (9.0, 9.0)], t)
    targets = {0: (0.0, 0.0), 1: (10.0, 0.0), 2: (9.1, 9.0)}
    assert w.stuck(targets, 39.0, tol=0.3) == [0]      # 1 moves, 2 is on its target
    w2 = StuckWatch(window_s=20.0)
    for n in range(10):
        w2.sample([0], [(5.0, 5.0)], float(n))
    assert w2.stuck({0: (0.0, 0.0)}, 9.0, tol=0.3) == []   # seen for less than the window
