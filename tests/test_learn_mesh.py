"""The committed learned policy flown by 12 real agent processes (world + Zenoh + radio):
agents fly it, none of them has torch loaded, and it services tasks."""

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

POLICY = Path(__file__).resolve().parent.parent / "learn" / "policies" / "service.npz"
FLOOR = 7 / 12      # task completion the committed policy must reach in one real run
DECISIONS = 10      # actor decisions every agent reports before its mapped files are read


def wait_policy_decisions(port: int, run: str, cred: Path, n_agents: int, decisions: int,
                          world, timeout: float) -> dict[int, int]:
    """Listen to the agents' Status reports (as the observer) until every one of the
    ``n_agents`` says its policy behaviour has made at least ``decisions`` actor decisions:
    each has then loaded the exported actor and is flying it. Returns the counts seen."""
    keys = Keys(run)
    seen: dict[int, int] = {}
    lock, done = threading.Lock(), threading.Event()

    def on_status(sample):
        try:
            st = decode(sample.payload.to_bytes(), expect=Status)
        except CodecError:
            return
        d = (st.ext.get("policy") or {}).get("decisions", 0)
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
            assert world.poll() is None, "the world ended before every agent flew the policy"
            with lock:
                assert time.monotonic() < deadline, f"policy decisions per agent: {seen}"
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
@requires(POLICY.exists(), f"no committed policy at {POLICY}")
def test_twelve_agents_fly_the_committed_policy_without_torch(procs):
    """Every agent reports actor decisions before its mapped files are read (a condition,
    not a sleep); then no agent maps torch or numba, and the run services tasks.

    The completion floor, measured (seed 9001, the project's 2-CPU AMD EPYC VM, 23 GB, alone
    under the heavy-job lock): serviced 9, 9, 9 of 12 tasks on 3 runs with the rest of the
    machine near idle (<= 0.02 cores on two of them, 0.73 on one), and 8, 9, 9 of 12 on 3
    runs beside other sessions' unlocked work (load average 9-18); RTF 1.00 on all six.
    The floor is the worst case, 8 of 12, less one task: 7 of 12 (0.58), against the
    learned policy's milestone completion in the mesh of 0.78 (3 seeds, docs/MILESTONES.md),
    which this seed's 0.67-0.75 falls short of."""
    world, summary_path, port, run = procs.world("--agents", "12", "--scenario",
                                                 "learn/scenarios/service.toml", "--seed",
                                                 "9001", "--policy", str(POLICY), "--no-record")
    kids = wait_agent_children(world.pid, 12)
    assert len(kids) == 12
    assert all("--policy" in cmdline(p) for p in kids)
    wait_policy_decisions(port, run, procs.cred(world, "observer"), 12, DECISIONS, world, 60.0)
    loaded = [p for p in kids if "torch" in _maps(p) or "numba" in _maps(p)]
    assert not loaded, "agent processes with torch/numba mapped"
    assert procs.wait(world, 200) == 0, procs.log(world)
    s = load_summary(summary_path)
    al = s["allocation"]
    assert al["serviced"] / al["tasks"] >= FLOOR, al
    assert s["rejected_messages"] == 0
    assert_no_orphans(s["agent_pids"])
