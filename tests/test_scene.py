"""The run's story and its Foxglove scene, pure: a small mission fed message by message
(the dicts the recorder decodes off the bus) through ``recorder.mission.MissionState`` and
``recorder.scene.SceneBuilder``: the arena once, agents every 0.1 s, tasks claimed then
serviced in the servicer's colour, coverage growing, a fault ringed, the layout file."""

from __future__ import annotations

import json

import pytest

from recorder.mission import MissionState
from recorder.scene import (ARENA_TOPIC, COVERAGE_TOPIC, FAULTS_TOPIC, TASKS_TOPIC, TOPIC,
                            SceneBuilder, agent_hex, agent_rgb)
from tests.conftest import ROOT, need


def _config() -> dict:
    """The config a world of this little mission publishes (the world's own resolution)."""
    from world.config import PhysicsConfig, RadioConfig, RunConfig, Scenario
    from world.node import resolved_config
    sc = Scenario(name="m", arena=(6.0, 4.0), mode="mission",
                  params={"flock_s": 1.0, "service_tol": 0.3, "task_sense_r": 2.0,
                          "sensor_r": 0.5, "cell": 0.5})
    return resolved_config(RunConfig(agents=2, rate=20.0, run="r"), sc, PhysicsConfig(),
                           RadioConfig(range=3.0))


ARENA = {"t": 100.0, "size": [6.0, 4.0], "obstacles": [[[4, 0], [5, 0], [5, 1], [4, 1]]],
         "radio_range": 3.0, "radius": 0.25, "tasks": [[2.0, 2.0, 1.0], [5.0, 3.0, 1.0]],
         "starts": [[1.0, 1.0], [1.5, 1.0]], "goals": [], "config": _config()}


def _truth(k: int, x0: float) -> dict:
    """Tick k at 20 Hz: agent 0 flies to task 0 at (2, 2) and stays; agent 1 stands."""
    t = k / 20.0
    x = min(2.0, x0 + t)
    return {"seq": k + 1, "t": 100.0 + t, "sim_t": t, "ids": [0, 1], "x": [x, 1.5],
            "y": [2.0, 1.0], "vx": [1.0, 0.0], "vy": [0.0, 0.0], "hits_aa": 0, "hits_ao": 0}


def _run(feed):
    out = []
    out += feed("/world/arena", ARENA)
    for k in range(80):                             # 4 s
        if k == 10:
            out += feed("/radio/tx", {"id": 0, "seq": 1, "t": 100.5, "ext": {"cbba": {
                "ids": [0], "z": [0], "y": [1.0], "b": [0], "tasks": []}}})
            out += feed("/agent/status", {"id": 0, "seq": 1, "ext": {"phase": "flock"}})
        if k == 30:
            out += feed("/agent/status", {"id": 0, "seq": 2, "ext": {"phase": "service"}})
        if k == 50:
            out += feed("/faults/event", {"seq": 1, "t": 102.5, "kind": "crash", "agents": [1],
                                          "args": {}, "phase": "start"})
        out += feed("/world/truth", _truth(k, 0.5))
    return out


def test_mission_state_judges_claims_service_coverage_phases():
    st = MissionState()
    _run(lambda topic, f: st.feed(topic, f) or [])
    tasks = st.task_states()
    assert [(k["id"], k["by"], k["claimants"]) for k in tasks] == [(0, 0, [0]), (1, None, [])]
    assert 1.5 <= tasks[0]["at"] <= 3.0             # reached at 1.5 s, stayed the 1 s
    assert st.claim_log == [(st.claim_log[0][0], 0, 0)] and st.path_log[0][2] == (0,)
    assert [p for _, a, p in st.phase_log if a == 0] == ["flock", "service"]
    assert 0.0 < st.covered_fraction() < 0.5
    assert st.covered_runs() and all(x1 > x0 and y1 > y0 for x0, y0, x1, y1 in st.covered_runs())
    assert st.faults[0][1]["kind"] == "crash" and st.flock_s == 1.0
    assert st.phase_now() == "service"


def test_scene_builder_topics_and_rates():
    sb = SceneBuilder()
    got = _run(lambda topic, f: sb.feed(topic, int(f.get("t", 0) * 1e9), f))
    by = {}
    for tp, upd in got:
        by.setdefault(tp, []).append(upd)
    assert len(by[ARENA_TOPIC]) == 1                           # static: once
    assert {e["id"] for e in by[ARENA_TOPIC][0]["entities"]} == {"arena"}
    assert 38 <= len(by[TOPIC]) <= 41                          # every 0.1 s of 4 s
    assert all({e["id"] for e in u["entities"]} == {"agents"} for u in by[TOPIC])
    assert 3 <= len(by[TASKS_TOPIC]) <= 5 and len(by[COVERAGE_TOPIC]) >= 3   # about 1 Hz
    first, last = by[TASKS_TOPIC][0]["entities"][0], by[TASKS_TOPIC][-1]["entities"][0]
    assert first["texts"][0]["text"] == "t0"                         # open at the start
    labels = [u["entities"][0]["texts"][0]["text"] for u in by[TASKS_TOPIC]]
    assert "t0 -> 0" in labels                                       # claimed, then
    r, g, b = agent_rgb(0)
    c = last["cylinders"][0]["color"]
    assert (c["r"], c["g"], c["b"], c["a"]) == (r, g, b, 1.0)        # serviced by agent 0
    assert last["texts"][0]["text"].startswith("t0 done by 0")
    assert last["texts"][1]["text"] == "t1"                          # never claimed
    tri = by[COVERAGE_TOPIC][-1]["entities"][0]["triangles"][0]["points"]
    assert tri and len(tri) % 3 == 0
    f = by[FAULTS_TOPIC][0]["entities"][0]
    assert f["lifetime"]["sec"] == 5 and f["texts"][0]["text"] == "crash 1"
    texts = by[TOPIC][-1]["entities"][0]["texts"]
    assert texts[0]["text"] == "0 service" and texts[1]["text"] == "1"
    assert sb.latest[ARENA_TOPIC] is by[ARENA_TOPIC][0]
    json.dumps(got)                                            # JSON all the way down


def test_agent_colours_are_fixed_per_id():
    assert agent_hex(0) != agent_hex(1) and agent_hex(3) == agent_hex(3 + 16)
    assert all(0.0 <= x <= 1.0 for x in agent_rgb(7))


def test_shipped_foxglove_layout_is_what_the_sdk_builds():
    """docs/foxglove-layout.json names the topics the recorder and the live view publish:
    it is regenerated by ``python -m recorder layout`` and must not drift from it."""
    need("foxglove")
    from recorder.layout import build
    from recorder.scene import TOPICS
    shipped = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    assert shipped == build()
    text = json.dumps(shipped)
    for tp in (*TOPICS, "/world/telemetry.order", "/world/telemetry.ext.radio_lag_ms.p99"):
        assert f'"{tp}"' in text
