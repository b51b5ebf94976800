"""The committed learned dispatcher flown by 12 real agent processes (world + Zenoh + radio):
agents fly it (mode dispatch, controller policy), none of them has torch loaded, and it
services tasks.

The run is the mission's first 75 s (``--duration 75``; the whole mission is 150 s): long
enough for every agent to fly the actor through ~30 arrivals, half the real time. A task
still inside its deadline at the end counts as not serviced, so J over 75 s sits below the
whole mission's. The completion floor is measured on the committed file, as the test runs it
(``python -m world --agents 12 --scenario learn/scenarios/dispatch.toml --policy
learn/policies/dispatch.npz --no-record --duration 75 --seed S``, 2026-12-25): J 0.633 /
0.600 / 0.656 / 0.774 / 0.679 on seeds 9001-9005. The floor, 0.43, is the lowest of those
less 0.17, the spread between those seeds (a run's J moves by a task or two from run to run
on one seed). Over the whole 150 s mission the same file scored 0.679 / 0.740 / 0.820 on
9001-9003 (floor 0.54 then)."""

import threading
import time
from pathlib import Path

import psutil
import pytest

from mesh.codec import CodecError, decode
from mesh.keys import Keys
from mesh.messages import Status
from mesh.transport import Credentials, client
from tests.conftest import (assert_no_orphans, cmdline, load_summary, requires,
                            wait_agent_children)

POLICY = Path(__file__).resolve().parent.parent / "learn" / "policies" / "dispatch.npz"
SCENARIO = "learn/scenarios/dispatch.toml"
J_FLOOR = 0.43      # measured J of the committed file, less a margin (the docstring above)
DURATION = "75"     # s of the mission flown (the docstring above)
DECISIONS = 10      # actor decisions every agent reports before its mapped files are read


def wait_policy_decisions(port: int, run: str, cred: Path, n_agents: int, decisions: int,
                          world, timeout: float) -> dict[int, int]:
    """Listen to the agents' Status reports (as the observer) until every one of the
    ``n_agents`` says its dispatch behaviour has made at least ``decisions`` decisions
    (``Status.ext["dispatch"]["decisions"]``): each has then loaded the exported actor and is
    flying it. Returns the counts seen."""
    keys = Keys(run)
    seen: dict[int, int] = {}
    lock, done = threading.Lock(), threading.Event()

    def on_status(sample):
        try:
            st = decode(sample.payload.to_bytes(), expect=Status)
        except CodecError:
            return
        d = (st.ext.get("dispatch") or {}).get("decisions", 0)
        with lock:
            seen[st.id] = max(d, seen.get(st.id, 0))
            if len(seen) >= n_agents and min(seen.values()) >= decisions:
                done.set()

    session = client(f"tcp/127.0.0.1:{port}",
                     credentials=Credentials.load(str(cred))).open(retry_s=30)
    try:
        sub = session.declare_subscriber(keys.status("*"), on_status)
        deadline = time.monotonic() + timeout
        while not done.wait(0.2):
            assert world.poll() is None, "the world ended before every agent flew the actor"
            with lock:
                assert time.monotonic() < deadline, f"dispatch decisions per agent: {seen}"
        sub.undeclare()
    finally:
        session.close()
    with lock:
        return dict(seen)


def _maps(pid):
    """The files mapped into ``pid`` ("" once it has exited)."""
    try:
        return "\n".join(m.path for m in psutil.Process(pid).memory_maps())
    except psutil.Error:
        return ""


@pytest.mark.slow
@requires(POLICY.exists(), f"no committed dispatcher at {POLICY}")
def test_twelve_agents_fly_the_committed_dispatcher_without_torch(procs):
    """Every agent reports decisions before its mapped files are read (a condition, not a
    sleep); then no agent maps torch or numba, and the run services tasks in time."""
    world, summary_path, port, run = procs.world("--agents", "12", "--scenario", SCENARIO,
                                                 "--seed", "9001", "--policy", str(POLICY),
                                                 "--no-record", "--duration", DURATION)
    kids = wait_agent_children(world.pid, 12)
    assert len(kids) == 12
    assert all("--policy" in cmdline(p) for p in kids)
    wait_policy_decisions(port, run, procs.cred(world, "observer"), 12, DECISIONS, world, 60.0)
    loaded = [p for p in kids if "torch" in _maps(p) or "numba" in _maps(p)]
    assert not loaded, "agent processes with torch/numba mapped"
    assert procs.wait(world, 300) == 0, procs.log(world)
    s = load_summary(summary_path)
    t = s["tasks"]
    assert t["completion"] >= J_FLOOR, t
    assert s["rejected_messages"] == 0
    assert_no_orphans(s["agent_pids"])
