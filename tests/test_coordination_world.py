"""World-side coordination references as pure functions: claim scoring from bus packets,
the Hungarian / greedy references, hop diameter, the truth service judge, map labels."""

import math

import numpy as np

from mesh.mapping import score_map, truth_labels
from world.spatial import Snapshot
from mesh.tasks import (BroadcastTally, TaskBoard, claims_from_packets, greedy_cost,
                        hop_diameter, optimal_cost, score_claims, unknowable_doubles)


def test_claims_from_packets_keeps_last_and_skips_garbage():
    pk = [(0, {"cbba": {"b": [1]}}), (1, {"cbba": {"b": [0]}}), (0, {"cbba": {"b": [2]}}),
          (2, {"cbba": "junk"}), (3, None), (1, {"cbba": {"b": ["x", 0, True]}})]
    assert claims_from_packets(pk) == {0: [2], 1: [0]}


def test_score_claims_counts_doubles_and_cost():
    tasks = [(1.0, 0.0, 1.0), (0.0, 2.0, 1.0), (5.0, 5.0, 1.0)]
    starts = {0: (0.0, 0.0), 1: (0.0, 0.0)}
    s = score_claims(tasks, starts, {0: [0], 1: [0, 7]}, capacity=2)
    assert s["claimed"] == 1 and s["double_assigned"] == 1
    assert math.isclose(s["cost"], 2.0)
    s = score_claims(tasks, starts, {0: [0], 1: [1]}, capacity=1)
    assert s["claimed"] == 2 and s["double_assigned"] == 0
    assert s["optimal_cost"] <= s["greedy_cost"]


def test_greedy_vs_hungarian():
    starts = [(0.0, 0.0), (2.0, 0.0)]
    tasks = [(1.9, 0.0), (3.9, 0.0)]           # greedy grabs 1.9 for agent 1, agent 0 pays 3.9
    assert math.isclose(optimal_cost(starts, tasks), 1.9 + 1.9)
    assert math.isclose(greedy_cost(starts, tasks), 0.1 + 3.9)


def test_hop_diameter():
    line = np.array([[0.0, 0], [1, 0], [2, 0], [3, 0]])
    assert hop_diameter(line, 1.1) == 3
    assert hop_diameter(line, 5.0) == 1
    assert hop_diameter(line, 0.5) is None


def test_board_senses_judges_and_counts_double_service():
    b = TaskBoard([(1.0, 1.0, 0.2), (5.0, 5.0, 0.2)], sense_r=2.0, tol=0.3)
    assert [t[0] for t in b.sensed((0.0, 0.0))] == [0]
    snap = Snapshot(0.0, [0, 1], np.array([[1.0, 1.0], [1.1, 1.0]]), np.zeros((2, 2)))
    for k in range(5):
        b.judge(snap, 0.05, 0.05 * k)
    assert 0 in b.serviced and b.double_serviced() == 1
    assert 1 not in b.serviced


def test_a_double_service_is_untold_only_if_no_packet_had_told_the_second_servicer():
    """Agent 0 services task 0 at 0.2 s, agent 1 dwells its service time there from 1.0 s
    to 1.2 s. A packet showing 0's lock delivered to 1 at 0.5 s (0's own, or a relay of its
    locked bid): the second service is the swarm's fault. Said but heard by nobody, heard only
    after 1 began its dwell, or heard only of a lock by someone who never serviced it (a
    liar's): nobody could have told it."""
    def board():
        b = TaskBoard([(1.0, 1.0, 0.2)], sense_r=2.0, tol=0.3)
        a0 = Snapshot(0.0, [0], np.array([[1.0, 1.0]]), np.zeros((1, 2)))
        a1 = Snapshot(0.0, [1], np.array([[1.0, 1.0]]), np.zeros((1, 2)))
        for k in range(5):
            b.judge(a0, 0.05, 0.05 * k)
        for k in range(5):
            b.judge(a1, 0.05, 1.0 + 0.05 * k)
        return b
    b = board()
    assert b.serviced[0][0] == 0 and b.double_serviced() == 1
    assert b.done_at[(0, 0)] < 0.5 < 1.0 < b.done_at[(0, 1)]

    def told(at, gone=(), via=0, winner=0):
        t = BroadcastTally()
        t.take(1, 0, {"cbba": {"ids": [0], "y": [0.0], "z": [1], "b": [], "done": []}}, 10, 0.1)
        if via == 0:          # the servicer's own packet: its done list and its locked bid
            t.take(0, 4, {"cbba": {"ids": [0], "y": [1e6], "z": [0], "b": [0],
                                   "done": [0, "x"]}}, 10, 0.3)
        else:                 # a relay: agent 2 holds the lock of ``winner``
            t.take(2, 4, {"cbba": {"ids": [0], "y": [1e6], "z": [winner], "b": [],
                                   "done": []}}, 10, 0.3)
        t.delivered([via, 1], [3, 0], [1, 0], 0.2)      # an older packet of it: no lock yet
        if at is not None:
            t.delivered([via, via], [4, 4], [3, 1], at)
        t.take(1, 1, {"cbba": {"ids": [0], "y": [0.0], "z": [1], "b": [0], "done": [],
                               "ga": list(gone), "gt": [0.3] * len(gone)}}, 10, 0.9)
        return t
    assert unknowable_doubles(b, told(0.5)) == (0, 0)            # heard of: a defect
    assert told(0.5).heard_lock == {(3, 0, 0): 0.5, (1, 0, 0): 0.5}
    assert unknowable_doubles(b, told(0.5, via=2)) == (0, 0)     # a relay told it
    assert unknowable_doubles(b, told(0.5, via=2, winner=2)) == (1, 0)   # not a servicer's
    assert unknowable_doubles(b, told(None)) == (1, 0)            # said, heard by nobody
    assert unknowable_doubles(b, told(1.1)) == (1, 0)             # heard after it began
    assert unknowable_doubles(b, told(0.5, gone=[0])) == (0, 1)   # it thought 0 dead
    assert told(0.5, gone=[0]).gone_at(1, 0.5) == frozenset()
    single = TaskBoard([(1.0, 1.0, 0.2)], sense_r=2.0, tol=0.3)
    assert unknowable_doubles(single, told(None)) == (0, 0)


def test_map_labels_and_perfect_map_scores_zero_error():
    lab = truth_labels((4.0, 4.0), [[[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]], 0.5)
    assert lab[2, 2] == 1 and lab[6, 6] == 0 and (lab == -1).any()
    fused = np.where(lab == 1, 40, -40).astype(np.int8)
    rep = {"nx": 8, "ny": 8, "q": 0.05, "fused": fused.tobytes(),
           "self": np.packbits(np.ones(64, dtype=bool)).tobytes()}
    s = score_map(rep, lab)
    assert s["error"] == 0.0 and s["observed_fraction"] == 1.0
    wrong = {**rep, "fused": (-fused).tobytes()}
    assert score_map(wrong, lab)["error"] == 1.0
    assert score_map({**rep, "fused": b"\x00"}, lab) is None


def test_honest_service_leaves_out_what_only_liars_did():
    from mesh.tasks import honest_service
    b = TaskBoard([(1.0, 1.0, 0.2), (5.0, 5.0, 0.2), (9.0, 9.0, 0.2)], sense_r=2.0, tol=0.3)
    snap = Snapshot(0.0, [0, 1, 2], np.array([[1.0, 1.0], [5.0, 5.0], [5.1, 5.0]]),
                    np.zeros((3, 2)))
    for k in range(5):
        b.judge(snap, 0.05, 0.05 * k)
    assert honest_service(b, ()) == {"honest_tasks": 3, "honest_serviced": 2,
                                     "capability_violations": 0}
    assert honest_service(b, {0})["honest_serviced"] == 1       # task 0: only the liar
    assert honest_service(b, {1})["honest_serviced"] == 2       # task 1: agent 2 too


def test_mapping_error_honest_leaves_out_the_liars_own_maps():
    from mesh.mapping import mapping_summary
    lab = truth_labels((4.0, 4.0), [[[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]], 0.5)
    fused = np.where(lab == 1, 40, -40).astype(np.int8)
    good = {"nx": 8, "ny": 8, "q": 0.05, "fused": fused.tobytes(),
            "self": np.packbits(np.ones(64, dtype=bool)).tobytes()}
    bad = {**good, "fused": (-fused).tobytes()}
    s = mapping_summary({0: good, 1: bad}, lab, 0, 0, 2, 1.0, adversaries={1})
    assert s["error"] == 1.0 and s["error_honest"] == 0.0 and s["error_honest_mean"] == 0.0
    assert mapping_summary({0: good, 1: bad}, lab, 0, 0, 2, 1.0)["error_honest"] == 1.0
