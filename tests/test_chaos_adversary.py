"""Allocation liars against the mesh's allocation: two agents respawned as ``grab`` liars
(examples/chaos/alloc_liars.toml) in a short mission of 12 agents. With the claim checks on,
the honest agents service every task; with the same plan and the same settle rule (the own
bundle) but no checks they do not (the attack is real, and the checks are what stop it).
Two ``squat`` liars, whose messages could all be honest ones, are released by the
watchdog's deadline with no honest agent banned.

An algorithm check, so in-process (inproc/: the world core, the broker core and every
agent's own core on a simulated clock; the faults runner's own firing logic respawns the
liars with their flags, as the faults process does). The process boundary under a plan
(kills, hangs, impostors, a fuzz flood) is tests/test_chaos.py's mixed plan."""

from __future__ import annotations

import pytest

from inproc.cli import run as inproc
from tests.conftest import ROOT
PLAN = ROOT / "examples" / "chaos" / "alloc_liars.toml"
SCENARIO = ROOT / "examples" / "chaos" / "scenarios" / "mission_liars.toml"
HARDENED = "guard_progress = true\nguard_damping = true\nguard_plausible = true\n"


def liar_run(tmp_path, hardened: bool, duration: float, plan=PLAN) -> dict:
    sc = tmp_path / f"mission_liars_{int(hardened)}.toml"
    extra = HARDENED if hardened else "settle_on_bundle = true\n"
    sc.write_text(SCENARIO.read_text().replace("[params]\n", "[params]\n" + extra, 1))
    return inproc(["--agents", "12", "--scenario", str(sc), "--seed", "3",
                   "--duration", str(duration), "--chaos", str(plan)])


def grab_run(tmp_path, hardened: bool, duration: float) -> dict:
    s = liar_run(tmp_path, hardened, duration)
    assert s["faults"]["adversaries"] == [
        {"agent": 3, "strategy": "grab", "sim_t": s["faults"]["adversaries"][0]["sim_t"],
         "bid": "max"},
        {"agent": 8, "strategy": "grab", "sim_t": s["faults"]["adversaries"][1]["sim_t"],
         "bid": "max"}], s["faults"]["adversaries"]
    assert 3 not in s["honest_agents"] and 8 not in s["honest_agents"]
    return s


@pytest.mark.timeout(150)
def test_claim_checks_service_every_honest_task_under_grab_liars(tmp_path):
    s = grab_run(tmp_path, hardened=True, duration=45.0)   # ends once all serviced
    a = s["allocation"]
    assert a["hardening"] == {"progress": True, "damping": True, "plausible": True,
                              "settle_on_bundle": True}
    assert a["capability_violations"] == 0
    assert a["guard"]["caught"] >= 1, a.get("guard")
    assert a["guard"]["over_capacity"] >= 1, a["guard"]    # it claims more than a bundle
    assert a["honest_tasks"] == 12 and a["honest_serviced"] == 12, a
    assert s["ended_by"] == "every task serviced", s["ended_by"]


@pytest.mark.timeout(150)
def test_without_hardening_the_grab_liars_starve_the_allocation(tmp_path):
    s = grab_run(tmp_path, hardened=False, duration=20.0)
    a = s["allocation"]
    assert a["hardening"] == {"progress": False, "damping": False, "plausible": False,
                              "settle_on_bundle": True}
    assert "guard" not in a
    assert a["honest_serviced"] < a["honest_tasks"] == 12, a
    assert s["mapping"]["robust"] is False


@pytest.mark.timeout(150)
def test_claim_checks_service_every_honest_task_under_squatters(tmp_path):
    """Two ``squat`` liars (examples/chaos/squat_liars.toml): claims no longer than an honest
    bundle, the best bid physics allows, no motion. Nothing in a message gives them away;
    the watchdog's deadline does, and nobody honest is banned on the way (seed 3: every task
    serviced at 26.7 s, 0 false bans, 0 double services; seeds 1 and 2 the same at 31.6 and
    34.9 s)."""
    s = liar_run(tmp_path, hardened=True, duration=45.0,
                 plan=ROOT / "examples" / "chaos" / "squat_liars.toml")
    assert [(x["agent"], x["strategy"], x["bid"]) for x in s["faults"]["adversaries"]] == [
        (3, "squat", "plausible"), (8, "squat", "plausible")]
    a = s["allocation"]
    assert a["guard"]["over_capacity"] == 0 and a["guard"]["implausible_bid"] == 0, a["guard"]
    assert a["guard"]["overdue"] >= 1, a["guard"]
    assert a["liar_bans"] >= 1 and a["false_bans"] == 0, a
    assert a["honest_tasks"] == 12 and a["honest_serviced"] == 12, a
    assert a["double_serviced"] == 0, a["doubles"]
    assert s["ended_by"] == "every task serviced", s["ended_by"]
