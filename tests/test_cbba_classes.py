"""Capability-aware CBBA as pure functions: an agent bids only on what its class can do, its
bids are flight times at its own speed, and a mixed team over a lossy range-limited radio
still agrees on one capable winner per task."""

import math

import pytest

from agent.cbba import (AgentClass, CbbaParams, CbbaState, Task, build_bundle, can_do,
                        decode_msg, encode_msg, make_msg, params_for, receive)
from agent.harness import AllocConfig, run_allocation

SCOUT = AgentClass("scout", speed=2.0, capabilities=frozenset({"survey"}), payload=0.0)
LIFTER = AgentClass("lifter", speed=0.5, capabilities=frozenset({"survey", "lift"}), payload=5.0)


def test_a_single_generalist_class_is_todays_cbba():
    assert params_for(AgentClass()) == CbbaParams()
    plain = Task(0, 1.0, 2.0, 0.5)
    assert plain.wire() == [0, 1.0, 2.0, 0.5]          # the wire form is unchanged
    assert can_do(None, math.inf, Task(1, 0, 0, 0, "lift", 9.0))


def test_bids_only_on_tasks_its_class_can_do():
    tasks = [Task(0, 1, 0, 0, "lift", 3.0), Task(1, 2, 0, 0, "survey"),
             Task(2, 1.5, 0, 0, "lift", 8.0), Task(3, 3, 0, 0)]
    for cls, allowed in ((SCOUT, {1, 3}), (LIFTER, {0, 1, 3})):    # 2 is over the payload
        st = CbbaState(0, params_for(cls, capacity=4))
        st.learn(tasks)
        build_bundle(st, (0.0, 0.0))
        assert set(st.bundle) == allowed, cls.name
        assert all(can_do(cls.capabilities, cls.payload, st.tasks[j]) for j in st.bundle)


def test_a_bid_is_the_discounted_flight_time_at_its_own_speed():
    t = Task(0, 6.0, 8.0, 0.0, "survey")                  # 10 m away
    bids = {}
    for cls in (SCOUT, LIFTER):
        st = CbbaState(0, params_for(cls))
        st.learn([t])
        build_bundle(st, (0.0, 0.0))
        bids[cls.name] = st.y[0]
        assert st.y[0] == pytest.approx(100.0 * 0.95 ** (10.0 / cls.speed))
    assert bids["scout"] > bids["lifter"]                 # same distance, less time


def test_fast_scout_takes_the_far_survey_and_the_lifter_the_heavy_task():
    tasks = [Task(0, 10.0, 0.0, 1.0, "survey"), Task(1, 1.0, 0.0, 1.0, "lift", 4.0)]
    scout, lifter = CbbaState(0, params_for(SCOUT)), CbbaState(1, params_for(LIFTER))
    for st in (scout, lifter):
        st.learn(tasks)
    for r in range(1, 6):                                 # both start at the origin
        for st in (scout, lifter):
            build_bundle(st, (0.0, 0.0))
        a, b = make_msg(scout), make_msg(lifter)
        receive(scout, b, float(r))
        receive(lifter, a, float(r))
    assert scout.bundle == [0] and lifter.bundle == [1]
    assert scout.winners() == lifter.winners() == {0: 0, 1: 1}


def test_wire_form_carries_capability_and_weight_and_rejects_bad_ones():
    st = CbbaState(0, params_for(LIFTER))
    st.learn([Task(0, 1, 2, 0.5, "lift", 2.5), Task(1, 3, 4, 0.5)])
    build_bundle(st, (0, 0))
    d = encode_msg(make_msg(st), st.path)
    assert sorted(map(len, d["tasks"])) == [4, 6]
    m = decode_msg(0, d)
    other = CbbaState(1, params_for(SCOUT))
    other.learn(m.tasks)
    assert other.tasks[0].cap == "lift" and other.tasks[0].weight == 2.5
    assert other.tasks[1].cap == "" and m.path == st.path
    lift = next(t for t in d["tasks"] if len(t) == 6)
    for bad in ([*lift[:4], 7, 2.5], [*lift[:4], "x" * 33, 2.5], [*lift[:4], "lift", -1.0],
                [*lift[:4], "lift", math.inf], [*lift[:4], "lift"]):
        assert decode_msg(0, {**d, "tasks": [bad]}) is None
    assert decode_msg(0, {**d, "b": ["x"]}) is None


def mixed_team(n):
    return [SCOUT if i % 2 else LIFTER for i in range(n)]


KINDS = (("survey", 0.0, 1.0), ("lift", 3.0, 1.0))


@pytest.mark.parametrize("loss", [0.0, 0.2, 0.4])
def test_mixed_team_converges_under_loss_with_one_capable_winner_per_task(loss):
    """Consensus only (nobody moves): 12 agents on a range-limited lattice, a task list that
    spreads by gossip, seeded packet loss. Every agent ends with the same winner list, every
    task has exactly one winner, and that winner's class can do it."""
    n = 12
    for seed in range(3):
        r = run_allocation(AllocConfig(n=n, seed=seed, team=mixed_team(n), task_kinds=KINDS,
                                       capacity=2, loss=loss, fly=False, duration=12.0))
        tasks = r.final["tasks"]
        owners = r.final["bundles"]
        claimed = sorted(j for b in owners.values() for j in b)
        assert claimed == sorted(t.id for t in tasks), (seed, claimed)      # once each
        assert r.double_assigned == 0 and r.agreement == 1.0
        team = mixed_team(n)
        assert all(can_do(team[i].capabilities, team[i].payload, tasks[j])
                   for i, b in owners.items() for j in b)
        assert r.last_change_s < 10.0, r.last_change_s


def test_mixed_team_services_everything_with_no_violation_or_double_service():
    n = 12
    for seed in range(3):
        r = run_allocation(AllocConfig(n=n, seed=seed, team=mixed_team(n), task_kinds=KINDS,
                                       capacity=2, loss=0.2))
        assert r.honest_serviced == r.honest_tasks == n
        assert r.capability_violations == 0 and r.double_serviced == 0
        assert r.double_assigned == 0
        assert r.by_class["lifter"]["serviced"] >= n // 2          # every lift task
        assert sum(c["serviced"] for c in r.by_class.values()) == n


def test_settle_on_bundle_ignores_changes_to_other_agents_entries():
    from agent.cbba import CbbaMsg, step
    for flag, expect in ((False, True), (True, False)):
        st = CbbaState(0, CbbaParams(settle_on_bundle=flag))
        st.learn([Task(0, 1.0, 0.0), Task(1, 9.0, 0.0)])
        step(st, (0.0, 0.0), [], 1.0)
        assert st.bundle == [0]
        news = CbbaMsg(2, {1: 90.0}, {1: 2}, {2: 1.5})      # agent 2 takes task 1
        assert step(st, (0.0, 0.0), [news], 2.0) is expect
        assert st.z[1] == 2 and st.bundle == [0]
