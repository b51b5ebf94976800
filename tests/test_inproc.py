"""The whole swarm in one process (inproc/): the world core with its plugins, the radio
broker's core and every agent's own core, in lockstep on a simulated clock. The mission
services every task without a collision, the summary has the keys a real run's has, a seed
gives one summary, and fault plans (liars, crashes, hangs, respawns, partitions) apply."""

from __future__ import annotations

import pytest

from inproc.bus import InprocBus, matches
from inproc.cli import run as inproc, swarm_from_argv
from mesh.codec import Rejections
from mesh.keys import Keys
from mesh.messages import Control
from world.broker.core import HOLD_S
from tests.conftest import ROOT, load_summary

PLANS = ROOT / "examples" / "chaos"
OPEN = str(PLANS / "scenarios" / "open.toml")
# figures measured on the wall clock (CPU time of this process), not by the simulation
WALL_CLOCK = {"wall_s", "real_time_factor", "world_tick_ms", "decision_ms", "planning_s"}


def keys_of(d, prefix="") -> set[str]:
    """Every key path of a summary; below id-keyed maps only the map itself."""
    out = set()
    if isinstance(d, dict):
        for k, v in d.items():
            out.add(prefix + k)
            if k not in ("status_seq", "upto", "routed_upto", "per_agent", "by_class",
                         "agents"):
                out |= keys_of(v, f"{prefix}{k}.")
    return out


def without_wall_clock(d):
    if isinstance(d, dict):
        return {k: without_wall_clock(v) for k, v in d.items() if k not in WALL_CLOCK}
    if isinstance(d, list):
        return [without_wall_clock(v) for v in d]
    return d


def test_bus_key_expressions_match_as_zenoh_does():
    assert matches("swarm/r/radio/tx/*", "swarm/r/radio/tx/3")
    assert not matches("swarm/r/radio/tx/*", "swarm/r/radio/tx/3/x")
    assert matches("swarm/r/**", "swarm/r/agent/1/cmd") and matches("swarm/r/**", "swarm/r")
    assert not matches("swarm/r/agent/*/cmd", "swarm/q/agent/1/cmd")
    keys, got = Keys("r"), []
    bus = InprocBus(keys, 4, Rejections("t"))
    bus.subscribe(keys.control("*"), Control, lambda m, k: got.append((m.op, k)))
    ring = bus.tap(keys.radio_tx("*"), 2)
    bus.publish(keys.control("radio"), Control(seq=1, t=1.0, op="radio", agents=[], args={},
                                               origin="t"))
    bus.publish_raw(keys.control("radio"), b"\x00junk")
    for i in range(3):
        bus.publish_raw(keys.radio_tx(i), bytes([i]))
    assert got == []                                     # delivered when pumped only
    bus.pump()
    assert got == [("radio", keys.control("radio"))] and bus.rejections.total == 1
    assert ring.drain() == [(keys.radio_tx(1), b"\x01"), (keys.radio_tx(2), b"\x02")]


@pytest.mark.timeout(240)
def test_mission_services_every_task_without_a_collision():
    """The README's mission (12 agents, seed 1), every stage, in-process: the bounds of
    the real run's test (tests/test_coordination_real.py). Faster than real time even at
    SCHED_IDLE beside a real 12-agent mission (RTF 2.6 measured so; 3.7 alone), so it runs
    with the pure tests (tests/conftest.py)."""
    s = inproc(["--agents", 12, "--seed", 1])
    assert s["scenario"] == "mission" and s["ended_by"] == "every task serviced"
    assert s["duration_s"] < 120.0
    assert s["consensus"]["order_parameter"] >= 0.95
    a = s["allocation"]
    assert a["claimed"] == a["tasks"] == 12 and a["double_assigned"] == 0, a
    assert a["serviced"] == 12, a
    assert s["coverage"]["fraction"] >= 0.95
    assert s["mapping"]["error"] <= 0.05
    c = s["collisions"]
    assert c["judge_agent_agent"] == 0 and c["agent_agent"] == 0, c
    assert c["judge_agent_obstacle"] <= 5, c
    assert s["avoidance"]["decision_ms"]["decisions"] > 0
    assert s["agents_alive_end"] == 12 and s["agent_pids"] == []
    r = s["radio"]
    assert r["delivered"] > 0 and r["late"]["total"] == 0 and r["broker"]["final_account"]
    assert s["rejected"]["total"] == 0
    # what crossed the radio tap is what the broker routed
    assert r["routed_upto"] == s["radio_tap"]["upto"]
    assert s["real_time_factor"] > 1.0           # faster than real time, on any CPU here


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_same_summary_keys_as_a_real_run(procs):
    """One short real mission (world, broker and agent processes, Zenoh) and the same
    in-process: every key path of the real summary is in the in-process one and back."""
    args = ["--agents", "5", "--seed", "2", "--duration", "6"]
    p, path, _, _ = procs.world(*args, "--no-record", "--insecure")
    assert procs.wait(p, 120) == 0, procs.log(p)[-3000:]
    real = load_summary(path)
    mine = inproc(args)
    assert keys_of(real) == keys_of(mine), (keys_of(real) ^ keys_of(mine))
    assert real["allocation"]["tasks"] == mine["allocation"]["tasks"]
    assert real["allocation"]["task_xy"] == mine["allocation"]["task_xy"]   # same seed, tasks


def test_same_seed_same_summary():
    """A run is a function of its flags: twice the same, but for what the wall clock
    measures; another seed differs. With loss, delay and jitter, so the broker holds
    deliveries between physics steps."""
    args = ["--agents", 8, "--seed", 3, "--duration", 6, "--radio-loss", 0.1,
            "--radio-delay-ms", 20, "--radio-jitter-ms", 15]
    a, b = inproc(args), inproc(args)
    assert without_wall_clock(a) == without_wall_clock(b)
    assert a["radio"]["dropped_loss"] > 0 and a["radio"]["latency_ms"]["p50"] >= 20.0
    # within delay + jitter, the broker's hold and its whole-ms due times
    assert a["radio"]["latency_ms"]["max"] <= 20.0 + 15.0 + HOLD_S * 1000.0 + 1.0
    c = inproc([*args[:3], 4, *args[4:]])
    assert without_wall_clock(c)["order_parameter"] != without_wall_clock(a)["order_parameter"]


@pytest.mark.timeout(120)
def test_allocation_liars_from_a_plan():
    """examples/chaos/alloc_liars.toml: agents 3 and 8 come back as `grab` liars; unhardened
    the honest agents leave every task they claim to them (docs/ARCHITECTURE.md: 0.00)."""
    s = inproc(["--agents", 12, "--scenario", PLANS / "scenarios" / "mission_liars.toml",
                "--chaos", PLANS / "alloc_liars.toml", "--duration", 20])
    f = s["faults"]
    assert [(e["kind"], e["agents"]) for e in f["events"]] == [("byzantine", [3, 8])]
    assert f["adversaries"] == [{"agent": 3, "strategy": "grab", "sim_t": 0.55, "bid": "max"},
                                {"agent": 8, "strategy": "grab", "sim_t": 0.55, "bid": "max"}]
    assert s["byzantine"]["agents"] == {"3": "grab", "8": "grab"}
    assert s["honest_agents"] == [i for i in range(12) if i not in (3, 8)]
    ups = [e for e in s["liveliness_events"] if e["agent"] in (3, 8)]
    assert [e["event"] for e in ups] == ["up", "up", "down", "down", "up", "up"]
    a = s["allocation"]
    assert a["honest_tasks"] == a["tasks"] == 12 and a["honest_serviced"] == 0, a


@pytest.mark.timeout(120)
def test_heading_liars_from_a_plan_against_wmsr():
    """examples/chaos/byzantine.toml (a fixed and a colluding liar from 3 s): both are
    respawned as liars and report the heading they push; W-MSR (F = 2) keeps the honest
    flock aligned."""
    flags = ["--agents", 12, "--scenario", OPEN, "--duration", 15, "--chaos",
             PLANS / "byzantine.toml"]
    wmsr = inproc([*flags, "--agent-arg=--consensus", "--agent-arg=wmsr", "--agent-arg=--F",
                   "--agent-arg=2"])
    bz = wmsr["byzantine"]
    # executed at the tick after the plan's 3.0 s, as a request over the bus would be
    assert bz["agents"] == {"3": "fixed", "9": "collude"} and bz["onset_s"] == pytest.approx(3.05)
    assert set(bz["liars_reported_final"]) == {"3", "9"}
    assert wmsr["honest_order_parameter"]["final"] >= 0.95
    assert wmsr["robustness"]["consensus"] == "wmsr"


@pytest.mark.timeout(120)
def test_crash_hang_restart_partition_from_a_plan():
    """examples/chaos/mixed.toml less what needs processes (impostor, fuzz: skipped, said
    once): the partition cuts every link across it, two crashes and a hang are noticed by
    liveliness and the neighbours, the restarted agent is heard again, the killed bodies
    leave the arena."""
    flags = ["--agents", 12, "--scenario", OPEN, "--duration", 16,
             "--chaos", PLANS / "mixed.toml", "--agent-arg=--consensus", "--agent-arg=wmsr",
             "--agent-arg=--F", "--agent-arg=1", "--agent-arg=--noise",
             "--agent-arg=actuation"]
    swarm = swarm_from_argv(list(map(str, flags)))
    s = swarm.run()
    f = s["faults"]
    kinds = [(e["kind"], e["phase"]) for e in f["events"]]
    for k in ("radio", "crash", "hang", "restart"):
        assert (k, "start") in kinds, kinds
    assert ("hang", "end") in kinds and ("impostor", "start") not in kinds
    assert s["radio"]["dropped_fault"] > 0
    links = f["partition_cross_links"]
    assert [c for t, c in links if 3.0 <= t <= 3.8] and \
        all(c == 0 for t, c in links if 3.0 <= t <= 3.8), links
    assert max(c for t, c in links if t >= 6.0) > 0, links
    det = f["detected"]
    by = {k: [d for d in det if d["kind"] == k] for k in ("crash", "hang", "restart")}
    assert len(by["crash"]) == 2 and len(by["hang"]) == 1 and len(by["restart"]) == 1, det
    for d in by["crash"] + by["hang"]:
        assert d["latency_s"] is not None and d["latency_s"] <= 1.5, d
        assert d["neighbour_latency_s"] is not None and d["neighbour_latency_s"] <= 1.5, d
    r = by["restart"][0]
    assert r["rejoin_s"] is not None and r["rejoin_s"] < 3.0 and r["heard_by_at_end"] >= 1, r
    assert s["agents_alive_end"] == 10 and r["agent"] in s["honest_agents"]
    killed = {d["agent"] for d in by["crash"]}
    assert not killed & set(s["honest_agents"])
    assert sorted(swarm.core.arena.bodies) == [i for i in range(12) if i not in killed]
    hop = s["honest_order_parameter"]
    assert hop["final"] >= 0.95 and hop["steady_mean"] >= 0.95
