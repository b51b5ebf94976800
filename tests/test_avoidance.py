"""Collision avoidance: 8 ORCA agents, a lossy delayed radio, and the fcl judge counting.
One small antipodal swap, in-process (inproc/: the world core with the judge, the broker
core and every agent's own ORCA core on a simulated clock). Avoidance under real scheduling
(agent processes, Zenoh) is the README's mission (tests/test_coordination_real.py) and the
crowd beside CPU hogs (tests/test_scale.py)."""

from __future__ import annotations

import pytest

from inproc.cli import run as inproc

SCENARIO = """
# the antipodal swap, shrunk for a test: 8 agents on a 4 m circle in a 12 x 12 m arena
name = "antipodal-test"
arena = [12.0, 12.0]
mode = "orca"
speed = 1.0
radio_range = 6.0
eta = 0.0
duration = 45.0
layout = "antipodal"

[params]
circle_radius = 4.0
"""


@pytest.mark.timeout(120)
def test_eight_agents_swap_sides_with_no_collision(tmp_path):
    sc = tmp_path / "antipodal_test.toml"
    sc.write_text(SCENARIO)
    s = inproc(["--agents", "8", "--scenario", str(sc), "--seed", "1",
                "--radio-loss", "0.1", "--radio-delay-ms", "50"])
    a, c = s["avoidance"], s["collisions"]
    assert a["mode"] == "orca"
    assert a["completed"], a
    assert a["arrived"] == 8
    # nobody touched: the independent judge (fcl, continuous) and pymunk agree
    assert a["collisions"] == 0 and a["collision_rate"] == 0.0
    assert c["judge_agent_agent"] == 0 and c["judge_agent_obstacle"] == 0
    assert c["agent_agent"] == 0
    assert a["min_separation"] > 0.0
    assert a["agent_steps"] > 8 * 100 * 5          # it judged every body at 100 Hz
    # the straight line is 8 m at 1 m/s; ORCA needs detours, but not a jam
    assert 8.0 <= a["completion_time_s"] < 8.0 * 2.5
    # the agents measured their own decisions and reported them over the bus
    dm = a["decision_ms"]
    assert dm["decisions"] > 8 * 20 * 5 and dm["reports"] > 0 and dm["p50_ms"] > 0
    assert dm["max_neighbours"] >= 1
