"""The live view, for real: ``python -m world --live PORT`` on a short mission starts
``python -m recorder live``; a WebSocket client speaking Foxglove's protocol (the
``websockets`` package) connects mid-run, subscribes to the scene channels and receives the
arena (latched: it subscribed after it was sent), the agents in their colours, the tasks and
the coverage; the world then ends cleanly and the port closes."""

from __future__ import annotations

import json
import socket
import struct
import time

import pytest

from tests.conftest import free_port, load_summary, need

MISSION = """name = "mission_live"
arena = [12.0, 12.0]
spawn = [4.0, 4.0, 8.0, 8.0]
mode = "mission"
speed = 1.0
radio_range = 6.0
eta = 0.3
duration = 60.0
[params]
flock_s = 2.0
flock_speed = 0.5
tasks_per_agent = 1
tasks_anywhere = true
task_sense_r = 2.0
task_service = 1.0
service_after = 5.0
stop_when_serviced = true
stop_at_coverage = 0.95
[[obstacle]]
polygon = [[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]
"""
SCENE = ("/scene", "/scene/arena", "/scene/tasks", "/scene/coverage")
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveClient:
    """The client side of Foxglove's WebSocket protocol, as much as a viewer needs: read
    the advertised channels, subscribe, decode message data frames (opcode 1: subscription
    id u32, log time u64, payload)."""

    def __init__(self, url: str, timeout: float = 10.0):
        from websockets.sync.client import connect
        self.ws = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout,
                          max_size=None)
        self.channels: dict[int, dict] = {}
        self.subs: dict[int, str] = {}
        self.ops: list[str] = []

    def _text(self, msg: str) -> None:
        d = json.loads(msg)
        self.ops.append(d.get("op"))
        if d.get("op") == "advertise":
            for ch in d["channels"]:
                self.channels[ch["id"]] = ch

    def wait_channels(self, topics, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not set(topics) <= {c["topic"] for c in self.channels.values()}:
            left = deadline - time.monotonic()
            assert left > 0, f"advertised only {sorted(c['topic'] for c in self.channels.values())}"
            msg = self.ws.recv(timeout=left)
            if isinstance(msg, str):
                self._text(msg)

    def subscribe(self, topics) -> None:
        subs = []
        for cid, ch in self.channels.items():
            if ch["topic"] in topics:
                sid = len(self.subs) + 1
                self.subs[sid] = ch["topic"]
                subs.append({"id": sid, "channelId": cid})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, timeout: float):
        """(topic, log time ns, decoded JSON) until ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                msg = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if isinstance(msg, str):
                self._text(msg)
            elif msg[0] == 1:
                sid, t_ns = struct.unpack_from("<IQ", msg, 1)
                yield self.subs[sid], t_ns, json.loads(msg[13:])

    def close(self) -> None:
        self.ws.close()


def _wait_for(procs, p, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in procs.log(p):
        assert p.poll() is None, procs.log(p)[-3000:]
        assert time.monotonic() < deadline, procs.log(p)[-3000:]
        time.sleep(0.1)


def _port_open(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_live_view_serves_the_scene_over_websocket(procs, tmp_path):
    need("foxglove")
    need("websockets")
    sc = tmp_path / "mission_live.toml"
    sc.write_text(MISSION)
    port = free_port()
    world, summary, _, _ = procs.world("--agents", "3", "--scenario", str(sc), "--duration",
                                       "12", "--no-record", "--live", str(port))
    _wait_for(procs, world, f"ws://127.0.0.1:{port}", 60.0)
    time.sleep(2.0)                          # the arena has gone out before we subscribe
    c = FoxgloveClient(f"ws://127.0.0.1:{port}")
    try:
        c.wait_channels([*SCENE, "/world/telemetry"], 10.0)
        c.subscribe([*SCENE, "/world/telemetry"])
        got: dict[str, list] = {}
        for topic, t_ns, d in c.messages(25.0):
            got.setdefault(topic, []).append(d)
            if all(len(got.get(t, [])) >= n for t, n in (("/scene", 20), ("/scene/arena", 1),
                                                         ("/scene/tasks", 2),
                                                         ("/scene/coverage", 2),
                                                         ("/world/telemetry", 2))):
                break
    finally:
        c.close()
    assert {t: len(v) for t, v in got.items()}.keys() >= {*SCENE, "/world/telemetry"}, got.keys()
    arena = got["/scene/arena"][0]["entities"][0]
    assert arena["id"] == "arena" and len(arena["lines"]) == 2        # walls + 1 obstacle
    agents = got["/scene"][-1]["entities"][0]
    assert agents["id"] == "agents" and len(agents["spheres"]) == 3
    assert len({json.dumps(s["color"]) for s in agents["spheres"]}) == 3
    assert all(e["id"] == "agents" for u in got["/scene"] for e in u["entities"])
    tasks = got["/scene/tasks"][-1]["entities"][0]
    assert len(tasks["cylinders"]) == 3 and all(t["text"].startswith("t") for t in tasks["texts"])
    assert got["/scene/coverage"][-1]["entities"][0]["triangles"]
    assert "order" in got["/world/telemetry"][-1]
    assert procs.wait(world, 60.0) == 0, procs.log(world)[-3000:]
    s = load_summary(summary)
    assert s["agents"] == 3 and "coverage" in s and "allocation" in s
    deadline = time.monotonic() + 10
    while _port_open(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _port_open(port), "the live process outlived the world"
