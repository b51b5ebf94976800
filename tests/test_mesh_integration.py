"""The process mesh, for real: a world process, agent processes, Zenoh over TCP: a kill
noticed by liveliness and the neighbours, malformed messages at the process boundary, an
agent outliving its world. The alignment and the single-agent baseline are the agents' own
algorithms: in-process (inproc/: the world core, the broker core and every agent's own
core on a simulated clock); the twelve agent processes of a real run, children of the
world, are checked in the README's mission (tests/test_coordination_real.py)."""

from __future__ import annotations

import os
import signal
import threading
import time

import msgpack
import pytest
import zenoh

from inproc.cli import run as inproc
from mesh.codec import CodecError, decode, encode
from mesh.keys import Keys
from mesh.messages import Heartbeat, Status
from mesh.transport import Credentials, client
from tests.conftest import assert_no_orphans, children, cmdline, free_port, load_summary


class Watcher:
    """A plain Zenoh client beside the swarm: liveliness and agents' status reports."""

    def __init__(self, port: int, run: str, cred=None):
        self.keys = Keys(run)
        creds = Credentials.load(str(cred)) if cred else None
        self.session = client(f"tcp/127.0.0.1:{port}", credentials=creds).open(retry_s=30)
        self.lock = threading.Lock()
        self.alive: dict[int, bool] = {}
        self.down_at: dict[int, float] = {}
        self.status: list[tuple[float, Status]] = []
        self._subs = [
            self.session.liveliness().declare_subscriber(self.keys.alive("*"), self._on_alive,
                                                         history=True),
            self.session.declare_subscriber(self.keys.status("*"), self._on_status)]

    def _on_alive(self, s):
        i = self.keys.agent_id_from(str(s.key_expr))
        with self.lock:
            self.alive[i] = s.kind == zenoh.SampleKind.PUT
            if s.kind != zenoh.SampleKind.PUT:
                self.down_at[i] = time.time()

    def _on_status(self, s):
        try:
            st = decode(s.payload.to_bytes(), expect=Status)
        except CodecError:
            return
        with self.lock:
            self.status.append((time.time(), st))

    def wait_alive(self, n: int, timeout: float) -> None:
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self.lock:
                if sum(self.alive.values()) >= n:
                    return
            time.sleep(0.05)
        raise AssertionError(f"only {sum(self.alive.values())}/{n} agents alive")

    def close(self):
        for s in self._subs:
            s.undeclare()
        self.session.close()


@pytest.fixture
def watcher_factory():
    made = []

    def make(port, run, cred=None):
        w = Watcher(port, run, cred)
        made.append(w)
        return w
    yield make
    for w in made:
        w.close()


@pytest.mark.timeout(120)
def test_twelve_agents_align_with_no_leader():
    s = inproc(["--agents", "12", "--duration", "25", "--seed", "1", "--scenario", "flock"])
    assert s["agents_alive_end"] == 12
    # milestone: eta 0.3 rad, range 6 m, 12 agents, from local radio rules only
    assert s["params"]["eta"] == 0.3
    assert s["order_parameter"]["steady_mean"] >= 0.95, s["order_parameter"]
    assert s["order_parameter"]["series"][0][1] < 0.9     # it did start disordered
    r = s["radio"]
    assert r["delivered"] > 0 and r["dropped_range"] > 0
    assert r["deliveries_per_round"] < r["all_to_all_per_round"]
    # deliveries per round ~ n * mean degree * (1 - loss)
    assert 0.6 * r["n_times_degree"] <= r["deliveries_per_round"] <= 1.05 * r["n_times_degree"]
    assert r["latency_ms"]["p50"] is not None
    assert s["rejected_messages"] == 0


def test_killed_agent_detected_and_dropped_by_neighbours(procs, watcher_factory):
    port = free_port()
    world, summary_path, port, run = procs.world("--agents", "6", "--duration", "10",
                                                 "--seed", "2", "--radio-range", "30",
                                                 "--scenario", "flock", "--no-record",
                                                 port=port)
    w = watcher_factory(port, run, procs.cred(world, "observer"))
    w.wait_alive(6, 60)
    time.sleep(4.0)
    kids = [p for p in children(world.pid) if "-m agent" in cmdline(p)]
    victim_pid = next(p for p in kids if "--id 3 " in cmdline(p) + " ")
    with w.lock:
        heard_before = any(3 in st.neighbours for _, st in w.status)
    assert heard_before, "agent 3 was never anyone's neighbour"
    t_kill = time.time()
    os.kill(victim_pid, signal.SIGKILL)
    assert procs.wait(world, 90) == 0, procs.log(world)
    with w.lock:
        latency = w.down_at[3] - t_kill
        after = [(t, st) for t, st in w.status if t > t_kill + 1.0 and st.id != 3]
        still = [st.id for t, st in after if 3 in st.neighbours]
    assert latency < 1.0, f"liveliness noticed the kill after {latency:.3f} s"
    assert after, "no status reports after the kill"
    assert not still, f"agents {still} still list the dead agent 1 s after the kill"
    s = load_summary(summary_path)
    assert s["agents_alive_end"] == 5
    downs = [e for e in s["liveliness_events"] if e["event"] == "down"]
    assert [e["agent"] for e in downs] == [3]
    assert_no_orphans(s["agent_pids"])


def test_malformed_messages_are_counted_and_nobody_crashes(procs, watcher_factory):
    port = free_port()
    world, summary_path, port, run = procs.world("--agents", "4", "--duration", "7",
                                                 "--seed", "3", "--scenario", "flock",
                                                 "--no-record", port=port)
    # the faults role may write onto agents' and the world's inputs (mesh/security.py)
    w = watcher_factory(port, run, procs.cred(world, "faults"))
    w.wait_alive(4, 60)
    k = Keys(run)
    good = msgpack.unpackb(encode(Heartbeat(id=1, seq=1, t=time.time(), x=0, y=0, vx=0, vy=0,
                                            heading=0)))
    bad_payloads = [b"\xc1garbage", b"", msgpack.packb([1, 2]),
                    msgpack.packb({**good, "x": float("nan")}),
                    msgpack.packb({**good, "id": 9999}), msgpack.packb({**good, "v": 7}),
                    msgpack.packb({**good, "heading": "north"}), b"\x00" * 300_000]
    spoofed = encode(Heartbeat(id=2, seq=1, t=time.time(), x=0, y=0, vx=0, vy=0, heading=0))
    world_inputs = [k.radio_tx(1), k.cmd(1), k.status(0)]
    agent_inputs = [k.radio_rx(2), k.obs(2), k.mission(2)]
    pubs = {key: w.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            for key in world_inputs + agent_inputs}
    sent_world = sent_agents = 0
    for rep in range(20):
        for key, pub in pubs.items():
            for b in bad_payloads:
                pub.put(b)
                if key in world_inputs:
                    sent_world += 1
                else:
                    sent_agents += 1
        pubs[k.radio_tx(1)].put(spoofed)       # says id 2 on agent 1's key
        sent_world += 1
        time.sleep(0.05)
    assert procs.wait(world, 90) == 0, procs.log(world)
    s = load_summary(summary_path)
    assert s["agents_alive_end"] == 4
    # the world's inputs: cmd and status (world), radio_tx (the radio broker process)
    world_rej = sum(s["rejected"]["world"].values()) + sum(s["rejected"]["broker"].values())
    agent_rej = sum(s["rejected"]["agents"].values())
    assert world_rej == sent_world, s["rejected"]
    assert agent_rej == sent_agents, s["rejected"]
    assert s["rejected"]["broker"].get("spoofed") == 20
    assert s["order_parameter"]["steady_mean"] is not None
    assert_no_orphans(s["agent_pids"])


def test_agent_waits_for_world_survives_its_restart_and_exits_on_sigterm(procs):
    port = free_port()
    run = "restart" + str(port)
    agent = procs.start(["-m", "agent", "--id", "0", "--connect", f"tcp/127.0.0.1:{port}",
                         "--run", run], name="agent")
    time.sleep(1.5)
    assert agent.poll() is None            # no router yet: it waits, it does not die
    results = []
    for attempt in range(2):
        world, summary_path, _, _ = procs.world("--agents", "1", "--duration", "4", "--no-spawn",
                                                "--insecure", "--no-record",
                                                "--scenario", "flock", port=port, run=run)
        assert procs.wait(world, 90) == 0, procs.log(world)
        s = load_summary(summary_path)
        results.append(s)
        assert agent.poll() is None, procs.log(agent)
    for s in results:
        assert s["agents_alive_end"] == 1
        assert s["radio"]["sent"] > 50      # it really flew in both runs
    agent.send_signal(signal.SIGTERM)
    assert procs.wait(agent, 10) == 0


@pytest.mark.timeout(120)
def test_single_agent_baseline_reaches_goal_near_shortest_path():
    g = inproc(["--agents", "1", "--scenario", "baseline", "--duration", "60"])["goal"]
    assert g["reached"], g
    assert g["shortest_length"] > 20            # the map makes it go around obstacles
    assert g["path_length"] <= 1.05 * g["shortest_length"], g
