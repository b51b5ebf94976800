"""The mission survives: crashes mid-service (real processes: the crash is a SIGKILL, and
nobody tells the survivors; they notice by silence), the hardened mission without liars
bans nobody honest, and the 24-agent heterogeneous team leaves no task undone (no
deadlock at the depot). The last two are about the algorithms, not the process boundary:
they run the agents' real code in-process (``python -m inproc``, deterministic per seed)."""

from __future__ import annotations

import pytest

from inproc.cli import run as inproc
from tests.conftest import ROOT, assert_no_orphans, load_summary

CRASH = ROOT / "examples" / "chaos" / "mission_crash.toml"


@pytest.mark.slow
@pytest.mark.chaos
@pytest.mark.timeout(300)
def test_a_mission_with_three_crashes_mid_service_services_every_task(procs):
    """12 agents, 3 of them SIGKILLed at random times between 48 and 58 s (the service
    phase): the survivors declare the silent claimants gone and re-auction their tasks."""
    p, summary, _, _ = procs.world("--agents", "12", "--seed", "1", "--no-record",
                                   "--chaos", str(CRASH))
    assert procs.wait(p, timeout=240) == 0, procs.log(p)[-3000:]
    s = load_summary(summary)
    assert_no_orphans(s["agent_pids"])
    assert len(s["faults"]["crashed"]) == 3 and s["agents_alive_end"] == 9, s["faults"]
    a = s["allocation"]
    assert a["survivor_tasks"] == a["tasks"] == 12 and a["survivor_serviced"] == 12, a
    assert s["ended_by"] == "every task serviced", s["ended_by"]
    assert a["reauctioned"] == a["orphaned"], a            # every orphan claimed again
    assert all(x <= 30.0 + 10.0 for x in a["reauction_latency_s"]["values"]), a
    # no task serviced twice that the later servicer could have known was done (measured in
    # nine runs on seed 1: two tasks serviced twice, one in each of two runs. Agent 11
    # serviced task 8 at 54.6 s and was SIGKILLed at 55.3 s, before an agent marks a task
    # done (service + 0.3 s on it). Agent 6 hovered over task 0 at 31 s by chance and never
    # knew; agent 2 serviced it at 57 s. Then, partitioned from 2 for 38 s, 6 let 2's claim
    # lapse (lease 30 s) and serviced it again.)
    # The survivors' last broadcast claims are not checked: when the run ends on the last
    # service, 0-7 tasks stood in two living agents' claims on seed 1. The same partition
    # does it (two locks on one task, or a claim not yet told of the other's lock): a known
    # open defect, docs/MILESTONES.md "Crashes in the mission".
    assert a["double_serviced"] == a["doubles_untold"] + a["doubles_presumed_gone"], \
        (a["doubles"], a)
    assert s["stuck"]["count"] == 0, s["stuck"]


@pytest.mark.timeout(400)
@pytest.mark.parametrize("seed", [2, 5])
def test_the_hardened_mission_without_liars_bans_nobody(seed):
    """mission_hardened, every check on, no liar: nobody honest banned (judged from truth),
    every task serviced once. Seeds 2 and 5 are the two of 1-5 where the damping's old
    threshold (penalty 6) banned honest agents (6 and 3 false bans): CBBA's own churn over
    one contended task reached a penalty of 6.36 on seed 2 with no ban at all (the most over
    seeds 1-5), so the threshold is 10."""
    s = inproc(["--agents", 12, "--scenario", "mission_hardened", "--seed", seed])
    a = s["allocation"]
    assert a["hardening"]["progress"] and a["hardening"]["plausible"]
    assert a["serviced"] == a["tasks"] == 12 and a["double_serviced"] == 0, a
    assert a["false_bans"] == 0 and a["liar_bans"] == 0, a.get("guard")
    assert s["ended_by"] == "every task serviced"


@pytest.mark.timeout(400)
def test_hetero_at_24_leaves_no_task_undone():
    """12 scouts and 12 lifters, 12 lifts at the depot: finished lifters park out of the
    way, so no approach is walled off by parked drones."""
    s = inproc(["--agents", 24, "--scenario", "hetero", "--seed", 1])
    a = s["allocation"]
    assert a["serviced"] == a["tasks"] == 24 and a["capability_violations"] == 0, a
    assert s["stuck"]["count"] == 0 and s["ended_by"] == "every task serviced"
    assert s["collisions"]["judge_agent_agent"] == 0
