"""Every scenario starts with any swarm size its arena holds: `--agents N --scenario S
--duration 3`, every agent alive at the end. 30 agents for every scenario (more than most
were drawn for, so their layouts grow); 1 and 7 only where the layout has code of its own
for a swarm that small (rings, crossing columns, dense packing): a random spawn region and
the lattice at small n are what the other real-process tests fly.

In-process (inproc/: the world core with its plugins, the broker core and every agent's
own core, the same code a real run runs, ~1 s a case); three cases also for real (world,
broker and agent processes, Zenoh over TCP: 5-25 s each), so the process path at odd n
and at 30 processes stays covered."""

from __future__ import annotations

import pytest

from inproc.cli import run as inproc
from tests.conftest import assert_no_orphans, load_summary
from world.config import SCENARIO_DIR

# hetero_uniform is hetero's mission with one class (the same code path as hetero)
SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml") if p.stem != "hetero_uniform")
SMALL = ("antipodal", "crossing", "dense")
CASES = [(s, 30) for s in SCENARIOS] + [(s, n) for s in SMALL for n in (1, 7)]
REAL = [("antipodal", 1), ("dense", 7), ("mission", 30)]


def check(s: dict, scenario: str, n: int) -> None:
    assert s["agents"] == n and s["scenario"] == scenario
    assert s["agents_alive_end"] == n, s["liveliness_events"][-5:]
    assert s["duration_s"] >= 3.0 - 1e-6


@pytest.mark.timeout(120)
@pytest.mark.parametrize("scenario,n", CASES, ids=[f"{s}-{n}" for s, n in CASES])
def test_scenario_starts_with_n_agents(scenario, n):
    s = inproc(["--agents", n, "--scenario", scenario, "--seed", 1, "--duration", 3])
    check(s, scenario, n)
    # every agent was heard, decided and reported: its core ran the whole time
    assert len(s["status_seq"]) == n and min(s["status_seq"].values()) >= 2, s["status_seq"]


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.parametrize("scenario,n", [
    # 30 interpreters starting take both cores: the other worker waits (tests/conftest.py)
    pytest.param(s, n, id=f"{s}-{n}-real", marks=[pytest.mark.quiet] if n >= 24 else [])
    for s, n in REAL])
def test_scenario_starts_with_n_agent_processes(procs, scenario, n):
    p, summary, _, _ = procs.world("--agents", str(n), "--scenario", scenario, "--seed", "1",
                                   "--duration", "3", "--no-record")
    assert procs.wait(p, 200) == 0, procs.log(p)[-3000:]
    s = load_summary(summary)
    check(s, scenario, n)
    assert_no_orphans(s["agent_pids"])
