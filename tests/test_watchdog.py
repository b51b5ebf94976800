"""The claim checks against honest agents that are not flying straight, and against a liar
about its own position, purely: the watchdog waits for a claimant's phase, measures its
progress along the waypoints it states, does not count touring its claims as progress; a
heard position is checked against the radio's reach and the own scan; the ``ghost`` liar's
false track; the verdicts catch it, and never an honest drone beside a ray."""

from __future__ import annotations

import math

import numpy as np

from agent.adversary import Adversary
from agent.cbba import (LOCKED, NONE, CbbaMsg, CbbaParams, CbbaState, Task, decode_msg, encode_msg,
                        with_way)
from agent.claim_guard import ClaimGuard, GuardParams
from agent.position_check import out_of_reach, scan_verdict

P = CbbaParams(capacity=2)
TASKS = [Task(0, 10.0, 0.0, 1.0), Task(1, 0.0, 10.0, 1.0), Task(2, 12.0, 0.0, 1.0)]


def receiver():
    st = CbbaState(0, P)
    st.learn(TASKS)
    return st


def msg(sender, claims, t, path, flying=None, wp=()):
    return CbbaMsg(sender, {j: 60.0 for j in claims}, {j: sender for j in claims},
                   {sender: t}, [x.wire() for x in TASKS], list(path), {}, flying, list(wp))


def run(track, claims, path_at, flying=True, wp_at=lambda t: (), active_from=-math.inf,
        until=30.0, **kw):
    """Agent 4 at ``track(t)`` claims ``claims`` with the path ``path_at(t)``; the time it is
    banned at (or None)."""
    g = ClaimGuard(0, GuardParams(progress=True, settle_s=1.0, bound_s=4.0,
                                  active_from=active_from, **kw), P, {})
    for n in range(1, int(until * 10)):
        t = n * 0.1
        x, y = track(t)
        g.observe(4, x, y, t)
        g.check(receiver(), [msg(4, claims, t, path_at(t), flying, wp_at(t))], t)
        if g.banned(4, t):
            return t
    return None


def test_a_sweeping_claimant_is_watched_only_once_it_says_it_flies_or_the_service_starts():
    still = lambda t: (0.0, 0.0)
    later = 1e9                                    # the service phase has not begun
    assert run(still, [0], lambda t: [0], flying=False, active_from=later, until=20.0) is None
    assert 5.9 <= run(still, [0], lambda t: [0], flying=True, active_from=later) <= 6.4
    banned = run(still, [0], lambda t: [0], flying=False, active_from=10.0)
    assert 14.9 <= banned <= 15.4                  # from the service phase on: everyone


def test_the_reference_starts_afresh_when_it_becomes_due():
    """It swept past its task (0.3 m from it at t = 2) and away; once it says it flies it
    has to get closer than where it is then, not closer than 0.3 m."""
    def track(t):
        if t < 2.0:
            return (10.0 - 0.3 - (2.0 - t), 0.0)
        if t < 6.0:
            return (9.7 - (t - 2.0), 0.0)          # sweeps away to 5.7 m
        return (min(10.0, 5.7 + 0.3 * (t - 6.0)), 0.0)   # then back slowly (0.3 m/s)
    assert run(track, [0], lambda t: [0], flying=None, active_from=6.0, until=20.0) is None


def test_progress_along_a_stated_detour_counts_and_a_far_fetched_one_does_not():
    """Round a wall: 8 m north, 10 m east, 8 m south to task 0 at (10, 0). For 8 s the
    straight distance grows (10 -> 12.8 m): measured in a straight line it is banned; along
    the way it states it gets closer all the time. A stated way longer than detour_ratio x
    the straight line is not believed (a liar's loop)."""
    def track(t):
        if t < 8.0:
            return (0.0, t)
        if t < 18.0:
            return (t - 8.0, 8.0)
        return (10.0, max(0.0, 8.0 - (t - 18.0)))

    def wp(t):
        return [(0.0, 8.0), (10.0, 8.0)] if t < 8.0 else ([(10.0, 8.0)] if t < 18.0 else [])
    assert run(track, [0], lambda t: [0], until=25.0) is not None
    assert run(track, [0], lambda t: [0], wp_at=wp, until=25.0) is None
    loop = [(0.0, 40.0), (40.0, 40.0), (40.0, 0.0)]
    assert run(lambda t: (0.0, min(t, 2.0)), [0], lambda t: [0], wp_at=lambda t: loop,
               until=20.0) is not None


def test_touring_its_claims_without_servicing_is_no_progress():
    """It flies to task 0, then on to task 2 while still claiming 0: measured on task 0."""
    def track(t):
        return (min(10.0, t), 0.0) if t < 12.0 else (min(12.0, 10.0 + 0.2 * (t - 12.0)), 0.0)
    path = lambda t: [0, 2] if t < 12.0 else [2, 0]
    banned = run(track, [0, 2], path, until=30.0)
    assert banned is not None and banned < 12.0 + 4.0 + 1.0 + 0.5
    # putting a nearer task in front (on the way) is honest
    track2 = lambda t: (min(12.0, t), 0.0)
    path2 = lambda t: [2] if t < 3.0 else [0, 2]
    assert run(track2, [0, 2], path2, until=14.0) is None


def test_the_phase_and_the_way_survive_the_wire():
    st = receiver()
    d = with_way(encode_msg(CbbaMsg(0, {}, {}, {0: 1.0})), True, [(1.0, 2.0), (3.5, 4.25)])
    m = decode_msg(0, d)
    assert m.flying is True and m.wp == [(1.0, 2.0), (3.5, 4.25)]
    assert decode_msg(0, encode_msg(CbbaMsg(0, {}, {}, {0: 1.0}))).flying is None
    for bad in ({"ph": 2}, {"ph": True}, {"wp": [1.0]}, {"wp": [1.0, math.inf]},
                {"wp": ["a", 1.0]}, {"wp": [0.0] * 40}):
        assert decode_msg(0, {**d, **bad}) is None
    assert st.tasks                                 # (the receiver is untouched)


# -- heard positions ---------------------------------------------------------------------

def test_a_packet_from_beyond_the_radio_range_is_a_lie():
    assert out_of_reach((0.0, 0.0), (6.6, 0.0), 6.0)
    assert not out_of_reach((0.0, 0.0), (6.4, 0.0), 6.0)


def test_a_ray_through_where_it_says_it_is_tells_whether_it_is_there():
    scan_free = [4.0] * 8                           # nothing anywhere
    scan_hit = [4.0] * 8
    scan_hit[0] = 2.0 - 0.25 - 0.25                 # ray 0 (east) stops at a body at 2 m
    here = (2.0, 0.0)
    assert scan_verdict((0.0, 0.0), scan_free, 4.0, here, 0.25, 0.25) is True
    assert scan_verdict((0.0, 0.0), scan_hit, 4.0, here, 0.25, 0.25) is False
    assert scan_verdict((0.0, 0.0), scan_free, 4.0, (2.0, 0.2), 0.25, 0.25) is None  # edge
    assert scan_verdict((0.0, 0.0), scan_free, 4.0, (5.0, 0.0), 0.25, 0.25) is None  # far
    wall = [4.0] * 8
    wall[0] = 1.0                                   # something nearer stops the ray
    assert scan_verdict((0.0, 0.0), wall, 4.0, here, 0.25, 0.25) is None


def test_scan_verdicts_catch_a_ghost_but_hits_in_between_clear_an_honest_drone():
    g = ClaimGuard(0, GuardParams(plausible=True), P, {})
    for t in (1.0, 2.0):
        assert not g.position_lie(4, t, scan=True)
    assert g.position_lie(4, 3.0, scan=True) and 4 in g.liars and g.banned(4, 1e9)
    h = ClaimGuard(0, GuardParams(plausible=True), P, {})
    for n in range(20):                             # a miss now and then, hits between
        h.position_lie(5, float(n), scan=n % 3 == 0)
    assert 5 not in h.liars
    r = ClaimGuard(0, GuardParams(plausible=True), P, {})
    assert not r.position_lie(6, 1.0) and r.position_lie(6, 2.0)    # the radio's reach, twice
    r.observe(6, 1.0, 1.0, 3.0)
    assert 6 not in r.track                         # a caught liar's positions are not kept


def test_an_honest_drone_just_beside_a_ray_is_never_caught_by_noise():
    """The worst case for the scan check: a drone standing 0.26 m off ray 0 (its body just
    misses the ray), both positions with the filtered estimate's noise (2 cm). Over 10,000
    checks no miss is counted."""
    rng = np.random.default_rng(3)
    scan = [4.0] * 8
    misses = 0
    for _ in range(10_000):
        me = tuple(rng.normal(0.0, 0.02, 2))
        there = (2.0 + rng.normal(0.0, 0.02), 0.26 + rng.normal(0.0, 0.02))
        misses += scan_verdict(me, scan, 4.0, there, 0.25, 0.25) is True
    assert misses == 0


def test_the_ghost_flies_a_false_track_to_its_claims_and_bids_from_it():
    st = CbbaState(3, CbbaParams(speed=1.0))
    st.learn(TASKS)
    ghost = Adversary("ghost", agent_id=3, bid="plausible")
    poses = [ghost.pose(st, (0.0, 1.0), 0.1 * n) for n in range(60)]
    assert poses[-1][0] == 0.0 and poses[-1][1] > 6.0       # towards task 1 (0, 10), nearest
    m = ghost.cbba_msg(st, (0.0, 1.0), 6.0)
    # no more claims than an honest bundle holds (capacity 1 here): the nearest, task 1
    assert m.flying and m.path == [1] and [j for j in range(3) if m.z.get(j) == 3] == [1]
    near = 100.0 * 0.95 ** math.hypot(0.0 - poses[-1][0], 10.0 - poses[-1][1])
    assert abs(m.y[1] - near) < 1.0                          # as if from the false position
    honest = Adversary("grab", agent_id=3)
    assert not honest.fakes_position and honest.pose(st, (1.0, 2.0), 0.0)[:2] == (1.0, 2.0)
    assert decode_msg(3, ghost.cbba_ext(st, (0.0, 1.0), 6.1)).flying is True


def test_a_claimant_that_passes_task_after_task_without_servicing_one_is_overdue():
    """It flies down a row of tasks claiming the nearest ones, so it always gets closer to
    what it claims and the progress clock never runs; but a target has to be serviced in
    the flight time its way allows (3 x at top speed, + service + bound), and moving the
    head of its path to the next task does not buy more time."""
    row = [Task(j, 2.0 * (j + 1), 1.0, 1.0) for j in range(12)]
    g = ClaimGuard(0, GuardParams(progress=True, settle_s=1.0, bound_s=4.0), P, {})
    for n in range(1, 400):
        t = n * 0.1
        x = t                                        # 1 m/s along y = 0
        ahead = sorted((j.id for j in row if j.x >= x), key=lambda j: row[j].x)[:2]
        st = CbbaState(0, P)
        st.learn(row)
        g.observe(4, x, 0.0, t)
        m = CbbaMsg(4, {j: 60.0 for j in ahead}, {j: 4 for j in ahead}, {4: t},
                    [r.wire() for r in row], ahead, {}, True, [])
        g.check(st, [m], t)
        if g.banned(4, t):
            break
    assert g.counts["overdue"] == 1 and 10.0 <= t <= 13.0, t


def test_a_ban_stops_trusting_claims_not_what_was_serviced():
    """Agent 4, banned, serviced task 0 where we saw it stay: its lock stands (else another
    agent services it again); a lock where it never was does not."""
    g = ClaimGuard(0, GuardParams(progress=True, plausible=True), P, {})
    for n in range(40):
        g.observe(4, 10.0, 0.0, 0.1 * n)              # on task 0 for 4 s
    g.ban_until[4] = 1e9
    st = receiver()
    lock = CbbaMsg(4, {0: LOCKED, 1: LOCKED}, {0: 4, 1: 4}, {4: 4.0},
                   [x.wire() for x in TASKS], [], {})
    out = g.check(st, [lock], 4.0)[0]
    assert out.z[0] == 4 and out.y[0] == LOCKED       # it was there: serviced
    assert out.z.get(1, NONE) == NONE                 # 10 m away all along: not


def test_a_neighbour_bidding_itself_or_a_winner_we_hear_frees_nothing():
    """Agent 5 says it wins task 0, which we think agent 4 wins, with the same news of 4 as
    ours: CBBA weighs the bids, no release. A neighbour that says the task is free releases
    it, unless we hear 4 ourselves."""
    def setup(hear_4):
        g = ClaimGuard(0, GuardParams(progress=True), P, {})
        st = receiver()
        st.z[0], st.y[0], st.s[4] = 4, 90.0, 1.0
        if hear_4:
            g.check(st, [msg(4, [0], 1.0, [0])], 1.0)
        return g, st
    g, st = setup(False)
    g.check(st, [CbbaMsg(5, {0: 50.0}, {0: 5}, {4: 1.0, 5: 1.5}, [], [0], {})], 1.5)
    assert st.z[0] == 4
    g, st = setup(False)
    g.check(st, [CbbaMsg(5, {0: 0.0}, {0: NONE}, {4: 1.0, 5: 1.5}, [], [], {})], 1.5)
    assert st.z[0] == NONE
    g, st = setup(True)
    g.check(st, [CbbaMsg(5, {0: 0.0}, {0: NONE}, {4: 1.0, 5: 1.5}, [], [], {})], 1.5)
    assert st.z[0] == 4


def test_the_tie_release_never_frees_a_serviced_lock():
    """Agent 4 serviced task 0 (its lock is in our table); a neighbour with the same news of
    4 says the task is free: the lock stays, or a second agent would service it again."""
    g = ClaimGuard(0, GuardParams(progress=True), P, {})
    st = receiver()
    st.z[0], st.y[0], st.s[4] = 4, LOCKED, 1.0
    st.z[1], st.y[1] = 4, 90.0
    g.check(st, [CbbaMsg(5, {0: 0.0, 1: 0.0}, {0: NONE, 1: NONE}, {4: 1.0, 5: 1.5}, [], [], {})],
            1.5)
    assert st.z[0] == 4 and st.y[0] == LOCKED
    assert st.z[1] == NONE                # a claim not yet serviced is released as before


def test_a_drone_caught_lying_about_its_position_is_not_flown_round():
    """ORCA and the detour fly by the trusted view: without the neighbour caught lying
    about where it is (its phantom may sit on a task), and the very same view when nobody
    was caught."""
    import numpy as np

    from agent.behaviour import View
    from agent.missions import Allocate
    from agent.neighbours import Neighbour, NeighbourTable
    a = Allocate(0, np.random.default_rng(0))
    a.guard = ClaimGuard(0, GuardParams(plausible=True), P, {})
    nt = NeighbourTable(0)
    for k in (4, 5):
        nt.table[k] = Neighbour(k, 1, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0, {})
    v = View(0, 1.0, 0.0, 0.0, 0.0, 0.0, [], 4.0, nt, None, np.random.default_rng(0))
    assert a.trusted_view(v) is v
    for t in (1.0, 2.0):                           # the radio's reach contradicts it twice
        a.guard.position_lie(4, t)
    tv = a.trusted_view(v)
    assert [n.id for n in tv.neighbours.values()] == [5]
    assert [n.id for n in v.neighbours.values()] == [4, 5]      # the CBBA side still hears it
