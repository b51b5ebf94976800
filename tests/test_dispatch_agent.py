"""The scripted swarm's side of tasks that arrive and expire (pure): CBBA bids only on what it
can still service before the deadline and forgets expired tasks for good, and persistent
coverage sends agents back to cells that went stale."""

import math

import numpy as np

from agent import cbba
from agent.cbba import CbbaParams, CbbaState, Task
from agent.coverage import CoverageGrid, choose_target


def _state(me=0, **kw):
    return CbbaState(me, CbbaParams(capacity=kw.pop("capacity", 3), speed=1.0, **kw))


def test_a_task_out_of_reach_before_its_deadline_gets_no_bid():
    st = _state()
    near = Task(1, 2.0, 0.0, 1.0, due=10.0)       # 2 s away + 1 s service: in time
    far = Task(2, 20.0, 0.0, 1.0, due=10.0)       # 20 s away: expires first
    st.learn([near, far])
    cbba.step(st, (0.0, 0.0), [], now=100.0, now_m=5.0)
    assert st.path == [1] and st.z.get(2, cbba.NONE) == cbba.NONE
    # the same far task with time to spare is bid on
    st2 = _state()
    st2.learn([Task(2, 20.0, 0.0, 1.0, due=40.0)])
    cbba.step(st2, (0.0, 0.0), [], now=100.0, now_m=5.0)
    assert st2.path == [2]


def test_an_expired_task_leaves_the_path_with_what_was_added_after_it_and_never_returns():
    st = _state()
    st.learn([Task(1, 1.0, 0.0, 1.0, due=8.0), Task(2, 2.0, 0.0, 1.0, due=50.0)])
    cbba.step(st, (0.0, 0.0), [], now=100.0, now_m=0.0)
    assert st.path == [1, 2]
    assert st.bundle[0] == 1
    # the deadline of task 1 passes: it goes, task 2 (bid assuming 1) is re-auctioned
    cbba.step(st, (0.0, 0.0), [], now=109.0, now_m=9.0)
    assert 1 not in st.tasks and 1 in st.expired
    assert st.path == [2]
    # a neighbour still gossips task 1: it is not learned again
    msg = cbba.decode_msg(1, cbba.encode_msg(cbba.CbbaMsg(
        1, {1: 50.0}, {1: 1}, {1: 108.0}, [Task(1, 1.0, 0.0, 1.0, due=8.0).wire()])))
    cbba.step(st, (0.0, 0.0), [msg], now=109.5, now_m=9.5)
    assert 1 not in st.tasks and st.z.get(1) is None


def test_deadline_round_trips_on_the_wire_and_bad_ones_are_refused():
    t = Task(3, 1.5, 2.5, 2.0, due=61.25)
    w = t.wire()
    assert w == [3, 1.5, 2.5, 2.0, "", 0.0, 61.25]
    assert Task.of(w) == t
    assert Task(4, 1.0, 1.0, 1.0).wire() == [4, 1.0, 1.0, 1.0]     # no deadline: as before
    ok = cbba.decode_msg(2, {"ids": [], "y": [], "z": [], "sa": [], "st": [], "tasks": [w]})
    assert ok is not None and ok.tasks == [w]
    for bad in ([3, 1.5, 2.5, 2.0, "", 0.0, "soon"], [3, 1.5, 2.5, 2.0, "", 0.0, math.nan],
                [3, 1.5, 2.5, 2.0, "", 0.0, True]):
        assert cbba.decode_msg(2, {"ids": [], "y": [], "z": [], "sa": [], "st": [],
                                   "tasks": [bad]}) is None


def test_cells_go_stale_after_revisit_s_and_the_stalest_near_cell_wins():
    g = CoverageGrid((10.0, 10.0), 0.5)
    g.mark_disc(2.0, 5.0, 1.0, now=0.0)
    g.mark_disc(8.0, 5.0, 1.0, now=20.0)
    assert not g.is_due_point(2.0, 5.0, 10.0, revisit_s=15.0)
    assert g.is_due_point(2.0, 5.0, 16.0, revisit_s=15.0)
    assert not g.is_due_point(8.0, 5.0, 30.0, revisit_s=15.0)
    assert not g.is_due_point(2.0, 5.0, 1e9, revisit_s=0.0)      # sweep-once: never again
    # every cell swept; the west one long ago, the east one just now: the stale one is chosen
    g.covered[:] = True
    g.seen[:] = 30.0
    g.seen[:, :4] = 0.0
    todo = g.due(31.0, 15.0)
    age = np.minimum(31.0 - g.seen, 45.0)
    t = choose_target(g, (5.0, 5.0), [], todo=todo, age=age, stale_weight=0.2)
    assert t is not None and t[0] < 2.0


def test_recent_bits_merge_dates_cells_no_later_than_they_were_swept():
    a, b = CoverageGrid((8.0, 6.0)), CoverageGrid((8.0, 6.0))
    a.mark_disc(1.0, 1.0, 1.0, now=10.0)
    a.mark_disc(6.0, 4.0, 1.0, now=3.0)
    bits = a.recent_bits(10.5, window=2.0)          # only the cells swept at 10.0
    assert b.merge_bits(bits, at=10.5 - 2.0)
    assert b.seen.max() == 8.5 and (b.seen <= a.seen).all()
    assert not b.covered[int(4.0 / 0.5), int(6.0 / 0.5)]
    # idempotent and order-free
    c = CoverageGrid((8.0, 6.0))
    for _ in range(3):
        c.merge_bits(bits, at=8.5)
    assert np.array_equal(c.seen, b.seen)
