"""The committed learned policy flown by 12 real agent processes (world + Zenoh + radio):
agents fly it, none of them has torch loaded, and it services tasks."""

import time
from pathlib import Path

import psutil
import pytest

from tests.conftest import (assert_no_orphans, cmdline, load_summary, requires,
                            wait_agent_children)

POLICY = Path(__file__).resolve().parent.parent / "learn" / "policies" / "service.npz"
FLOOR = 0.25        # task completion the committed policy must reach in one real run


def _maps(pid):
    """The files mapped into ``pid`` ("" once it has exited)."""
    try:
        return "\n".join(m.path for m in psutil.Process(pid).memory_maps())
    except psutil.Error:
        return ""


@pytest.mark.slow
@requires(POLICY.exists(), f"no committed policy at {POLICY}")
def test_twelve_agents_fly_the_committed_policy_without_torch(procs):
    world, summary_path, _, _ = procs.world("--agents", "12", "--scenario",
                                            "learn/scenarios/service.toml", "--seed", "9001",
                                            "--policy", str(POLICY), "--no-record")
    kids = wait_agent_children(world.pid, 12)
    assert len(kids) == 12
    assert all("--policy" in cmdline(p) for p in kids)
    time.sleep(8.0)                   # the agents have loaded the policy and are flying it
    loaded = [p for p in kids if "torch" in _maps(p) or "numba" in _maps(p)]
    assert not loaded, "agent processes with torch/numba mapped"
    assert procs.wait(world, 200) == 0, procs.log(world)
    s = load_summary(summary_path)
    al = s["allocation"]
    assert al["serviced"] / al["tasks"] >= FLOOR, al
    assert s["rejected_messages"] == 0
    assert_no_orphans(s["agent_pids"])
