"""Allocation liars in the real process mesh: two agents respawned as ``grab`` liars
(examples/chaos/alloc_liars.toml) in a short mission of 12 agents. With the claim checks on,
the honest agents service every task; with the same plan and the same settle rule (the own
bundle) but no checks they do not (the attack is real, and the checks are what stop it). Real world, agent and faults processes, Zenoh over TCP, the secure bus."""

from __future__ import annotations

import pytest

from tests.conftest import ROOT, assert_no_orphans, load_summary

pytestmark = [pytest.mark.chaos, pytest.mark.slow]
PLAN = ROOT / "examples" / "chaos" / "alloc_liars.toml"
SCENARIO = ROOT / "examples" / "chaos" / "scenarios" / "mission_liars.toml"
HARDENED = "guard_progress = true\nguard_damping = true\nguard_plausible = true\n"


def liar_run(procs, tmp_path, hardened: bool, duration: float) -> dict:
    sc = tmp_path / f"mission_liars_{int(hardened)}.toml"
    extra = HARDENED if hardened else "settle_on_bundle = true\n"
    sc.write_text(SCENARIO.read_text().replace("[params]\n", "[params]\n" + extra, 1))
    p, summary, _, _ = procs.world("--agents", "12", "--scenario", str(sc), "--seed", "3",
                                   "--duration", str(duration), "--no-record",
                                   "--chaos", str(PLAN))
    assert procs.wait(p, timeout=duration + 90) == 0, procs.log(p)[-3000:]
    s = load_summary(summary)
    assert_no_orphans(s["agent_pids"])
    assert s["faults"]["adversaries"] == [
        {"agent": 3, "strategy": "grab", "sim_t": s["faults"]["adversaries"][0]["sim_t"],
         "bid": "max"},
        {"agent": 8, "strategy": "grab", "sim_t": s["faults"]["adversaries"][1]["sim_t"],
         "bid": "max"}], s["faults"]["adversaries"]
    assert 3 not in s["honest_agents"] and 8 not in s["honest_agents"]
    return s


def test_claim_checks_service_every_honest_task_under_grab_liars(procs, tmp_path):
    s = liar_run(procs, tmp_path, hardened=True, duration=45.0)   # ends once all serviced
    a = s["allocation"]
    assert a["hardening"] == {"progress": True, "damping": True, "plausible": True,
                              "settle_on_bundle": True}
    assert a["capability_violations"] == 0
    assert a["guard"]["caught"] >= 1, a.get("guard")
    assert a["honest_tasks"] == 12 and a["honest_serviced"] == 12, a
    assert s["ended_by"] == "every task serviced", s["ended_by"]


def test_without_hardening_the_grab_liars_starve_the_allocation(procs, tmp_path):
    s = liar_run(procs, tmp_path, hardened=False, duration=20.0)
    a = s["allocation"]
    assert a["hardening"] == {"progress": False, "damping": False, "plausible": False,
                              "settle_on_bundle": True}
    assert "guard" not in a
    assert a["honest_serviced"] < a["honest_tasks"] == 12, a
    assert s["mapping"]["robust"] is False
