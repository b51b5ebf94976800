"""Stages 2 and 4 with the agents' own code: small fast scenarios in-process (inproc/: the
world core, the broker core and every agent's core in lockstep, the bytes a real run puts
on the bus), and the README's mission for real (world + agent processes + Zenoh over TCP).

Allocation is checked from what crossed the bus (the world's radio tap and, in the real
mission, independently the MCAP recording's ``/radio/tx`` channel) and from truth (who
physically serviced what), never from the agents' own reports. Mapping is scored by the
world against the obstacle polygons, for every agent."""

import math

import pytest

from conftest import assert_no_orphans, load_summary, wait_agent_children
from inproc.cli import run as inproc
from mesh.tasks import claims_from_packets, score_claims


def recorded_claims(path, upto=None):
    """The last CBBA path each agent broadcast, from the recording's ``/radio/tx``; with
    ``upto`` ({agent: seq}, the summary's ``radio_tap.upto``) only the broadcasts the
    world's tap counted."""
    from mcap.reader import make_reader
    from recorder.wire import from_json
    packets = []
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(log_time_order=True):
            if ch.topic.startswith("/radio/tx"):
                d = from_json(msg.data)
                if upto is not None and d["seq"] > upto.get(str(d["id"]), -1):
                    continue
                packets.append((d["id"], d.get("ext")))
    return claims_from_packets(packets), len(packets)


@pytest.mark.timeout(150)
def test_allocation_20pct_loss_all_claimed_no_double():
    s = inproc(["--agents", "6", "--scenario", "allocation", "--radio-loss", "0.2",
                "--duration", "30"])
    a = s["allocation"]
    assert a["tasks"] == 6
    assert a["claimed"] == 6 and a["double_assigned"] == 0, a
    assert a["winner_lists_agree"], a
    assert a["serviced"] == 6 and a["double_serviced"] == 0, a        # truth
    assert a["serviced_by_claimant"] == 6, a
    assert a["cost"] >= a["optimal_cost"] - 1e-6
    assert s["radio"]["dropped_loss"] > 0                              # the loss was real


@pytest.mark.timeout(150)
def test_mapping_fused_error_within_tolerance_for_every_agent():
    s = inproc(["--agents", "6", "--scenario", "mapping", "--duration", "20"])
    m = s["mapping"]
    assert m["agents_scored"] == 6, m
    for i, a in m["per_agent"].items():
        assert a["error"] is not None and a["error"] <= 0.05, (i, a)
        assert a["observed_fraction"] >= 0.5, (i, a)
        assert a["from_others_fraction"] >= 0.1, (i, a)   # fused: cells it never saw itself
        if a["error_not_self"] is not None:
            assert a["error_not_self"] <= 0.05, (i, a)
    assert 0 < m["bytes_per_agent_s"] < 5000, m


@pytest.mark.timeout(150)
def test_coverage_beats_random_search(tmp_path):
    """Stage 3 on a small arena: 4 agents from one corner reach 95 % (truth) in less than
    random search's 3.0 T0, deciding from what they saw and heard only."""
    sc = tmp_path / "cov_small.toml"
    sc.write_text('name = "cov_small"\narena = [10.0, 10.0]\nspawn = [0.5, 0.5, 3.0, 3.0]\n'
                  'mode = "cover"\nspeed = 1.0\nradio_range = 6.0\neta = 0.0\n'
                  'duration = 45.0\n[params]\nsensor_r = 1.0\ncell = 0.5\n'
                  'stop_at_coverage = 0.95\n')
    s = inproc(["--agents", "4", "--scenario", str(sc)])
    c = s["coverage"]
    assert math.isclose(c["floor_s"], 100.0 / (4 * 1.0 * 2 * 1.0), rel_tol=1e-6)
    assert c["time_to_95_s"] is not None and c["fraction"] >= 0.95, c
    assert c["time_to_95_over_floor"] < 3.0, c


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_main_job_mission_every_stage_and_no_drone_collides(procs, tmp_path):
    """The README's main command (`python -m world --agents 12`: the `mission`, secure bus,
    recorder on): consensus, coverage, fusion and CBBA in one run, ORCA under the sweep.
    Bounds from runs on the 2-CPU box: order 0.994-1.000, 0 agent-agent and 0-2 judged
    agent-obstacle contacts per run with ORCA (52 in a run without it). The recording
    backs the claims: the last path each agent broadcast, read from its ``/radio/tx``
    channel, scores as the summary's tap did. Twelve distinct agent processes, children of
    the world, fly it, and nobody's message is rejected on the secure bus."""
    mcap = tmp_path / "mission.mcap"
    p, summary, _, _ = procs.world("--agents", "12", "--record", str(mcap))
    kids = wait_agent_children(p.pid, 12)          # while it runs
    assert len(set(kids)) == 12, kids
    assert procs.wait(p, 240) == 0, procs.log(p)[-3000:]
    s = load_summary(summary)
    assert sorted(s["agent_pids"]) == sorted(kids) and p.pid not in s["agent_pids"]
    assert s["rejected_messages"] == 0, s["rejected"]
    assert s["scenario"] == "mission"
    assert s["duration_s"] < 120.0, "the mission did not finish (all serviced, 95 % covered)"
    assert s["consensus"]["order_parameter"] >= 0.95
    a = s["allocation"]
    assert a["claimed"] == a["tasks"] == 12 and a["double_assigned"] == 0, a
    assert a["serviced"] == 12, a
    assert s["coverage"]["fraction"] >= 0.95
    assert s["mapping"]["error"] <= 0.05
    c = s["collisions"]
    assert c["judge_agent_agent"] == 0, c
    assert c["judge_agent_obstacle"] <= 5, c
    assert s["avoidance"]["decision_ms"]["decisions"] > 0      # ORCA really flew the sweep
    assert s["agents_alive_end"] == 12
    assert mcap.exists() and mcap.stat().st_size > 0
    # independent check from the recording: the broadcasts the tap counted, re-read
    claims, n = recorded_claims(mcap, s["radio_tap"]["upto"])
    assert n > 1000 and sorted(claims) == list(range(12)), sorted(claims)
    tasks = [(x, y, 1.0) for x, y in a["task_xy"]]
    rec = score_claims(tasks, {i: tuple(q) for i, q in enumerate(a["starts"])}, claims,
                       a["capacity"])
    assert rec["claimed"] == a["claimed"] and rec["double_assigned"] == 0, (rec, claims)
    assert math.isclose(rec["cost"], a["cost"], abs_tol=0.05)     # summary rounds positions
    assert_no_orphans(s["agent_pids"])
