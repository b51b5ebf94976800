"""The pure parts of fault tolerance: fault plans, the fuzz corpus, W-MSR / median, Byzantine
lies, radio fault requests and detection latencies. No Zenoh, no processes: fast and exact."""

from __future__ import annotations

import glob
import math

import numpy as np
import pytest

from agent.byzantine import Byzantine, collude_value
from agent.resilient import (aggregate, consensus_step, local_robustness,
                             median_heading, rejoin_heading, wmsr_heading, wmsr_trim)
from faults.__main__ import parse_fault
from faults.fuzz import CATEGORIES, breaks, corpus
from faults.plan import Plan, PlanError, parse, pick_victims, schedule
from mesh import params as P
from mesh.codec import CodecError, decode
from mesh.geometry import wrap
from mesh.messages import Cmd, Control, Heartbeat, Mission, Obs, RadioBatch, Status
from tests.conftest import ROOT
from world.control import detection, radio_effect


# ------------------------------------------------------------------------------ plans
def test_example_plans_parse_and_schedule_in_order():
    plans = [p for p in glob.glob(str(ROOT / "examples" / "chaos" / "*.toml"))]
    assert len(plans) >= 5
    for path in plans:
        plan = Plan.load(path)
        steps = schedule(plan)
        assert steps and [s.t for s in steps] == sorted(s.t for s in steps)


def test_plan_rejects_bad_faults_naming_the_field():
    bad = [{"fault": [{"kind": "explode", "at": 1.0}]},
           {"fault": [{"kind": "crash", "at": 1.0}]},                      # no victims
           {"fault": [{"kind": "crash", "at": -1.0, "count": 1}]},
           {"fault": [{"kind": "radio", "at": 1.0, "loss": 0.5}]},          # no duration
           {"fault": [{"kind": "radio", "at": 1.0, "duration": 1, "loss": 2.0}]},
           {"fault": [{"kind": "byzantine", "at": 1.0, "count": 1, "strategy": "evil"}]},
           {"fault": [{"kind": "fuzz", "at": 1.0, "targets": ["nowhere"]}]},
           {"fault": [{"kind": "crash", "at": 1.0, "count": 1, "colour": "red"}]},
           {"seed": "five"}, {"sed": 1}]
    for raw in bad:
        with pytest.raises(PlanError):
            parse(raw)


def test_schedule_spreads_victims_seeded_and_picks_distinct_live_agents():
    raw = {"seed": 5, "fault": [{"kind": "crash", "at": 10.0, "count": 4, "spread": 5.0}]}
    a, b = schedule(parse(raw)), schedule(parse(raw))
    assert [s.t for s in a] == [s.t for s in b] and len(a) == 4
    assert all(10.0 <= s.t <= 15.0 for s in a)
    assert schedule(parse({**raw, "seed": 6}))[0].t != a[0].t
    alive = list(range(12))
    v = pick_victims(5, 1, alive, {3, 4}, 3)
    assert v == pick_victims(5, 1, alive, {3, 4}, 3) and len(set(v)) == 3
    assert not set(v) & {3, 4}
    assert pick_victims(5, 1, [1, 2], {1, 2}, 3) == []


def test_inline_fault_flags():
    d = parse_fault("byzantine 4 agents=[3] strategy='fixed'")
    assert d == {"kind": "byzantine", "at": 4.0, "agents": [3], "strategy": "fixed"}
    assert parse(dict(fault=[d])).faults[0].agents == [3]


# ------------------------------------------------------------------------------ fuzz
RECEIVER = {"radio_rx": Heartbeat, "obs": Obs, "mission": Mission, "radio_tx": Heartbeat,
            "cmd": Cmd, "status": Status}


def accepted_by_receiver(target: str, i: int, n: int, data: bytes) -> bool:
    """The checks the real receiver applies (agent/node.py, world/node.py, world/broker/core.py)."""
    try:
        if target == "radio_rx":      # a broker batch for i, each packet a Heartbeat
            b = decode(data, expect=RadioBatch, max_id=n)
            if b.to != i or len(b.pk) != len(b.delay):
                return False
            pks = [decode(p, expect=Heartbeat, max_id=n) for p in b.pk]
            return all(m.id != i for m in pks)   # nobody else may speak as the receiver
        m = decode(data, expect=RECEIVER[target],
                   max_id=None if target in ("obs", "mission") else n)
    except CodecError:
        return False
    return m.id == i                  # the key's id must be the sender's


def test_every_fuzz_payload_is_rejected_by_its_receiver():
    n, rng = 12, np.random.default_rng(3)
    for target in RECEIVER:
        for i in (0, 5, 11):
            for cat in CATEGORIES:
                for _ in range(20):
                    data = breaks(target, i, n, cat, rng)
                    assert not accepted_by_receiver(target, i, n, data), (target, cat)
    pool = corpus(list(RECEIVER), n, rng)
    cats = {c for items in pool.values() for c, _ in items}
    assert cats == set(CATEGORIES) - {"oversize"}


# ------------------------------------------------------------------------------ W-MSR
def test_wmsr_trims_f_extremes_each_side_as_angles():
    own = 3.0                           # near the wrap-around: trimming must use differences
    heard = [wrap(own + d) for d in (-0.3, -0.2, 0.1, 0.15, 2.5, -2.5)]
    kept, dropped = wmsr_trim(own, heard, 1)
    assert dropped == 2 and sorted(round(wrap(h - own), 3) for h in kept) == [-0.3, -0.2, 0.1, 0.15]
    kept, dropped = wmsr_trim(own, heard, 2)
    assert dropped == 4 and sorted(round(wrap(h - own), 3) for h in kept) == [-0.2, 0.1]
    assert wmsr_trim(own, heard, 0) == (heard, 0)
    assert abs(wrap(wmsr_heading(own, heard, 2) - own)) < 0.2
    assert abs(wrap(median_heading(own, heard) - own)) < 0.2
    assert abs(wrap(aggregate(own, heard, "mean") - own)) < 0.2
    with pytest.raises(ValueError):
        aggregate(own, heard, "vote")


def test_consensus_params_are_typed_and_bad_ones_refused():
    assert P.parse(P.FlockParams, {"consensus": "wmsr", "F": 2}) == P.FlockParams(
        consensus="wmsr", F=2)
    for bad in ({"consensus": "x"}, {"F": "2"}, {"F": True}, {"F": -1}, {"F": 1e9},
                {"F": 1.5}, {"noise": "loud"}):
        with pytest.raises(P.ParamError):
            P.parse(P.FlockParams, bad)
    r = local_robustness(4, 2)
    assert not r.ok and r.f_max == 1 and local_robustness(5, 2).ok


def graph_run(method: str, F: int, noise: str, eta: float, liars: dict, ticks: int = 300):
    """Synchronous rounds on a fixed seeded disc graph of 12 agents; returns the honest
    circular mean heading (they start aligned at 0)."""
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 8, (12, 2))
    d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    adj = (d < 6) & (d > 0)
    h = rng.normal(0, 0.02, 12)
    params = P.FlockParams(consensus=method, F=F, noise=noise, eta=eta)
    for _ in range(ticks):
        new = h.copy()
        for i in range(12):
            if i not in liars:
                heard = [liars.get(j, h[j]) for j in np.nonzero(adj[i])[0]]
                new[i] = consensus_step(h[i], heard, params, rng)[0]
        h = new
    honest = [h[i] for i in range(12) if i not in liars]
    return math.atan2(np.mean(np.sin(honest)), np.mean(np.cos(honest)))


def test_wmsr_holds_against_f_stubborn_liars_where_the_mean_follows_them():
    liars = {3: 2.0, 9: 2.0}
    assert abs(graph_run("mean", 0, "actuation", 0.3, liars) - 2.0) < 0.1    # dragged
    assert abs(graph_run("wmsr", 2, "actuation", 0.3, liars)) < 0.1         # holds
    assert abs(graph_run("wmsr", 1, "actuation", 0.3, liars)) > 1.0         # F too small
    # noise on the shared state widens the honest hull each round and the one-sided trim
    # ratchets it toward the liars: the measured reason for --noise actuation
    assert abs(graph_run("wmsr", 2, "state", 0.3, liars)) > 0.5


def test_rejoin_starts_from_the_median_of_what_it_hears():
    assert rejoin_heading([]) is None
    assert abs(rejoin_heading([0.1, 0.12, 0.11, 3.0])) < 0.2
    assert abs(abs(rejoin_heading([3.1, -3.1])) - math.pi) < 0.1


# ------------------------------------------------------------------------------ liars
def test_byzantine_strategies_lie_as_documented():
    heard = [0.5, 0.52, 0.48]
    fixed = Byzantine("fixed", seed=1, agent_id=3)
    assert fixed.step(0.0, 0.0, [], 1, 1).heading == 0.0          # nothing heard yet: waits
    a = fixed.step(0.1, 0.0, heard, 1, 1).heading
    assert abs(wrap(a - 2.5)) < 0.05 and fixed.step(5.0, 0.0, [], 1, 1).heading == a
    rnd = Byzantine("random", seed=1, agent_id=3)
    assert len({round(rnd.step(t, 0.0, heard, 1, 1).heading, 6) for t in range(10)}) == 10
    drift = Byzantine("drift", seed=1, agent_id=3, rate=0.3)
    h0 = drift.step(0.0, 0.0, heard, 1, 1).heading
    assert abs(wrap(drift.step(2.0, 0.0, heard, 1, 1).heading - h0) - 0.6) < 1e-9
    c1 = Byzantine("collude", seed=4, agent_id=1).step(0.0, 0.0, heard, 0, 0).heading
    c2 = Byzantine("collude", seed=4, agent_id=7).step(0.0, 1.0, [], 0, 0).heading
    assert c1 == c2 == pytest.approx(collude_value(4))
    pos = Byzantine("position", seed=1, agent_id=3, offset_m=8.0).step(0.0, 0.3, heard, 10, 10)
    assert pos.heading == 0.3 and math.hypot(pos.x - 10, pos.y - 10) == pytest.approx(8.0)
    with pytest.raises(ValueError):
        Byzantine("evil")


# ------------------------------------------------------------------------------ world side
def test_radio_fault_requests_are_checked():
    ok = Control(seq=1, t=0.0, op="radio", agents=[1, 2], origin="faults",
                 args={"start": 1.0, "end": 3.0, "partition": True, "region": [5, 5, 0, 0]})
    e = radio_effect(ok, now=0.5)
    assert e.agents == frozenset({1, 2}) and e.region == (0, 0, 5, 5) and e.partition
    for args in ({"loss": 1.5}, {"delay_ms": float("nan")}, {"range": -1}, {"region": [1, 2]},
                 {"partition": "yes"}, {"loss": True}):
        with pytest.raises(CodecError):
            radio_effect(Control(seq=1, t=0.0, op="radio", agents=[], args=args,
                                 origin="x"), now=0.0)


def test_detection_latency_from_liveliness_and_neighbour_drops():
    ex = [{"agent": 4, "op": "stop", "t": 10.0}, {"agent": 1, "op": "kill", "t": 10.5},
          {"agent": 4, "op": "cont", "t": 13.0}, {"agent": 2, "op": "respawn", "t": 20.0}]
    live = [{"agent": 1, "event": "down", "t": 10.505}, {"agent": 4, "event": "down", "t": 11.0},
            {"agent": 2, "event": "down", "t": 20.01}, {"agent": 2, "event": "up", "t": 20.3}]
    drops = {(2, 1): [11.1], (4, 1): [13.5], (3, 4): [10.7], (3, 2): [20.6]}
    d = {x["agent"]: x for x in detection(ex, live, drops)}
    assert d[4]["kind"] == "hang" and d[4]["latency_s"] == 1.0 and d[4]["neighbour_latency_s"] == 0.7
    # the hung agent 4 noticed agent 1's crash only after it resumed: not a detection time
    assert d[1]["kind"] == "crash" and d[1]["neighbour_latency_s"] == 0.6
    assert d[2]["kind"] == "restart" and d[2]["rejoin_s"] == 0.3


def test_radio_effects_region_range_and_delay():
    from world.config import RadioConfig
    from world.radio import RadioModel
    from world.spatial import Snapshot
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [8.0, 0.0]])
    snap = Snapshot(0.0, [0, 1, 2], pos, np.zeros_like(pos))
    m = RadioModel(RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0), seed=1)
    region = Control(seq=1, t=0.0, op="radio", agents=[], origin="faults",
                     args={"start": 1.0, "end": 2.0, "region": [-1, -1, 4, 1], "range": 0.5})
    m.effects.append(radio_effect(region, now=0.0))        # senders in the region reach 5 m
    assert {j for j, _ in m.route_one(0, 1, snap, 1.5)} == {1}
    assert {j for j, _ in m.route_one(0, 2, snap, 2.5)} == {1, 2}
    delay = Control(seq=2, t=0.0, op="radio", agents=[2], origin="faults",
                    args={"start": 3.0, "end": 4.0, "delay_ms": 200.0})
    m.effects.append(radio_effect(delay, now=0.0))
    got = dict(m.route_one(0, 3, snap, 3.5))
    assert got[1] == 0.0 and got[2] == pytest.approx(0.2)
