"""Typed side channels beside the typed wire, pure (no processes): the roster as one struct
for every reader, the resolved parameter groups in ``Mission.params`` and
``ArenaInfo.config`` (forgeries are counted rejections), the summary's declared sections,
one meaning per parameter name, and a protocol 2 recording read through
recorder/legacy.py by info, metrics and replay-agent's input loading."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import msgpack
import numpy as np
import pytest

from mesh import PROTOCOL_VERSION
from mesh import params as P
from mesh.codec import CodecError, Record, Rejections, decode, encode, integer, num, take
from mesh.messages import ArenaInfo, Mission, Summary
from mesh.roster import Roster
from mesh.runconfig import SECTIONS, RunConfig
from mesh.summary import SHELL_KEYS, check_summary
from world.config import PhysicsConfig, RadioConfig, Scenario
from world.config import RunConfig as WorldRun
from world.core import WorldCore
from world.node import resolved_config

ROOT = Path(__file__).resolve().parent.parent


def core_of(name: str, n: int = 12) -> WorldCore:
    return WorldCore(WorldRun(agents=n), Scenario.load(name), PhysicsConfig(), RadioConfig())


def forged(msg, edit) -> bytes:
    d = msgpack.unpackb(encode(msg), raw=False)
    edit(d)
    return msgpack.packb(d, use_bin_type=True)


# ------------------------------------------------------------------ the record helper
class _Rec(Record):
    a: num(0.0, 1.0)
    b: integer(0, 9) | None = None


def test_struct_checks_fields_and_round_trips():
    assert _Rec.check("r", {"a": 0.5}) == {"a": 0.5}
    assert _Rec.parse({"a": 1, "b": 3}) == _Rec(1.0, 3)
    assert _Rec(0.5).wire() == {"a": 0.5} and _Rec(0.5, 2).wire() == {"a": 0.5, "b": 2}
    assert _Rec.REQUIRED == {"a"} and _Rec.FIELDS == ("a", "b")
    for bad, reason in (({"a": 2.0}, "range"), ({"a": "x"}, "type"), ({}, "schema"),
                        ({"a": 0.5, "c": 1}, "schema"), ([1], "type"),
                        ({"a": math.nan}, "nonfinite"), ({"a": 0.5, "b": 1.5}, "type")):
        with pytest.raises(CodecError) as e:
            _Rec.check("r", bad)
        assert e.value.reason == reason, bad


# ------------------------------------------------------------------ Mission.params
def test_mission_carries_the_resolved_groups_of_its_mode_typed():
    core = core_of("mission")
    m = core.mission_for(3)
    assert set(m.params) == {g.GROUP for g in P.MODE_PARAMS["mission"]}
    for g in P.MODE_PARAMS["mission"]:
        assert set(m.params[g.GROUP]) == P.names(g)            # every field, resolved
    back = decode(encode(m))
    assert back.params == m.params and back.roster == {}
    from agent.behaviour import Behaviour
    b = Behaviour(3, None)
    sc = core.sc
    assert b.params(back, P.FlockParams).eta == sc.eta
    assert b.params(back, P.CoverParams).sensor_r == sc.params["sensor_r"]
    assert b.params(back, P.OrcaParams) == P.parse(P.OrcaParams, sc.params)
    assert b.params(back, P.DispatchParams) == P.DispatchParams()  # not of this mode
    with pytest.raises(P.NotResolved):                 # a flat map is a caller's bug
        Behaviour(0, None).params(Mission(id=0, mode="flock", arena=[1.0, 1.0], obstacles=[],
                                          goal=None, radius=0.2, vmax=1.0,
                                          params={"eta": 0.1}), P.FlockParams)


@pytest.mark.parametrize("edit,reason", [
    (lambda d: d["params"]["flock"].update(eta="0.3"), "type"),
    (lambda d: d["params"]["flock"].update(eta=99.0), "range"),
    (lambda d: d["params"]["flock"].update(eta=math.nan), "nonfinite"),
    (lambda d: d["params"]["flock"].update(F=1.5), "type"),
    (lambda d: d["params"]["flock"].update(consensus="mode"), "range"),
    (lambda d: d["params"]["flock"].update(avoid=True), "schema"),
    (lambda d: d["params"]["flock"].pop("noise"), "schema"),
    (lambda d: d["params"].update(bogus={}), "schema"),
    (lambda d: d["params"].update(mission="fast"), "type"),
    (lambda d: d["params"]["orca"].update(orca_filter=1), "type"),
    (lambda d: d.update(roster={"scout": {"agents": [0]}}), "schema"),
    (lambda d: d.update(roster=[1, 2]), "type"),
])
def test_a_forged_mission_is_a_counted_rejection(edit, reason):
    m = core_of("mission").mission_for(0)
    rej = Rejections("test")
    assert take(forged(m, edit), Mission, rej, "mission") is None
    assert rej.counts == {reason: 1}


# ------------------------------------------------------------------ ArenaInfo.config
def arena_of(core: WorldCore, cfg: dict) -> ArenaInfo:
    return ArenaInfo(t=1.0, size=list(core.sc.arena), obstacles=[], radio_range=6.0,
                     radius=0.25, config=cfg, starts=[list(p) for p in core.spawn])


def test_arena_config_is_typed_and_every_group_is_resolved():
    sc = Scenario.load("hetero")
    run = WorldRun(agents=12)
    cfg = resolved_config(run, sc, PhysicsConfig(), RadioConfig())
    core = WorldCore(run, sc, PhysicsConfig(), RadioConfig())
    back = decode(encode(arena_of(core, cfg)))
    rc = RunConfig.parse(back.config)
    assert set(rc.params) == set(P.GROUPS)
    assert rc.group(P.TaskParams).task_sense_r == sc.params["task_sense_r"] == 40.0
    assert rc.group(P.TaskParams).lift_share == 0.5
    assert rc.group(P.OrcaParams) == P.OrcaParams()               # what the scenario left
    assert rc.group(P.FlockParams).speed == sc.speed and rc.scenario.speed == sc.speed
    assert rc.run.agents == 12 and rc.physics.hz == PhysicsConfig().hz
    assert rc.protocol == PROTOCOL_VERSION
    assert rc.roster == Roster.parse(core.roster.describe())
    assert RunConfig.parse(rc.wire()) == rc
    bad = forged(arena_of(core, cfg), lambda d: d["config"]["params"]["tasks"].update(
        task_sense_r=-1.0))
    with pytest.raises(CodecError) as e:
        decode(bad)
    assert e.value.reason == "range"
    with pytest.raises(CodecError) as e:
        decode(forged(arena_of(core, cfg), lambda d: d["config"]["scenario"].pop("speed")))
    assert e.value.reason == "schema"


def test_config_sections_mirror_the_worlds_dataclasses():
    """The typed sections declare exactly the fields of world/config.py's dataclasses (the
    scenario's [params] and [[class]] tables travel resolved, as params and classes)."""
    from world.config import PhysicsConfig as Ph, RadioConfig as Ra
    world = {"run": WorldRun, "scenario": Scenario, "physics": Ph, "radio": Ra}
    for k, cls in SECTIONS.items():
        fields = {f.name for f in dataclasses.fields(world[k])} - {"params", "classes"}
        assert set(cls.FIELDS) == fields, k


# ------------------------------------------------------------------ the roster
def test_the_roster_is_one_struct_for_every_consumer():
    from agent import cbba
    from agent.avoidance import class_bodies as orca_bodies
    from agent.behaviour import Behaviour
    from mesh.tasks import able_from
    from recorder.legacy import run_config
    from recorder.scene import class_bodies as scene_bodies
    sc = Scenario.load("hetero")
    run = WorldRun(agents=12)
    core = WorldCore(run, sc, PhysicsConfig(), RadioConfig())
    from_mission = Behaviour(5, None).roster(decode(encode(core.mission_for(5))))
    from_arena = run_config(decode(encode(arena_of(core, resolved_config(
        run, sc, PhysicsConfig(), RadioConfig())))).config).roster
    summary_classes = core.roster.describe()
    from_summary = Roster.parse(summary_classes)
    assert from_mission == from_arena == from_summary and len(from_summary.classes) == 2
    # the summary's classes keep the keys they had
    assert all(set(c) == {"agents", "colour", "speed", "max_speed", "radius", "radio_range",
                          "payload", "capabilities"} for c in summary_classes.values())
    assert summary_classes["scout"]["payload"] == 0.0 and summary_classes["scout"]["agents"] \
        == list(range(6))
    ro = from_summary
    team = cbba.team_classes(ro)
    bodies, scene = orca_bodies(ro), scene_bodies(ro)
    able = able_from(ro)
    lift, survey = (1.0, 1.0, 3.0, "lift", 3.0), (1.0, 1.0, 1.0)
    for i in range(12):
        c = ro.of(i)
        w = core.roster.of(i)
        assert (c.radius, c.max_speed, c.speed) == (w.radius, w.max_speed, w.speed)
        assert team[i].speed == c.max_speed and bodies[i] == (c.radius, c.max_speed)
        assert scene[i][1] == c.radius and scene[i][2] == w.name
        assert able(i, survey) and able(i, lift) == (w.name == "lifter")
    assert able_from(Roster()) is None and not orca_bodies(Roster())


# ------------------------------------------------------------------ the summary
def shell() -> dict:
    return {"agents": 2, "scenario": "s", "seed": 0, "run": "r", "duration_s": 1.0,
            "wall_s": 1.0, "real_time_factor": 1.0, "startup_s": 0.1, "ended_by": "x",
            "agent_pids": [10, 11], "order_parameter": {"final": 0.9, "steady_mean": None,
                                                        "series": [[0.05, 0.5]]},
            "agents_alive_end": 2, "status_seq": {"0": 1}, "liveliness_events": [
                {"agent": 0, "event": "up", "t": 1.0}], "world_tick_ms": {"p50": 0.5,
                                                                          "p99": None},
            "params": {"eta": 0.3, "speed": 0.5, "density_per_m2": 0.01, "rate_hz": 20.0},
            "rejected": {"world": {}, "agents": {"malformed": 1}, "broker": {}, "malformed": 1,
                         "spoofed_at_router": 0, "spoofed": 0, "unauthorized": 0,
                         "overflow": 0, "total": 1}, "rejected_messages": 1}


def test_summary_sections_are_declared_and_checked():
    s = shell()
    assert set(s) == set(SHELL_KEYS)
    assert check_summary(s) == s
    tasks = {"arrived": 4, "arriving": 4, "serviced_in_time": 3, "expired": 1,
             "open_at_end": 0, "completion": 0.75, "wait_p50_s": 2.0, "wait_p90_s": None,
             "wait_mean_s": 2.0}
    assert check_summary({**s, "tasks": tasks})["tasks"] == tasks
    assert decode(encode(Summary(t=1.0, data={**s, "tasks": tasks}))).data["tasks"] == tasks
    for bad, reason in (({**s, "bogus": {}}, "schema"),
                        ({k: v for k, v in s.items() if k != "seed"}, "schema"),
                        ({**s, "agents": "2"}, "type"),
                        ({**s, "tasks": {**tasks, "completion": 1.5}}, "range"),
                        ({**s, "tasks": {**tasks, "late": 1}}, "schema"),
                        ({**s, "order_parameter": {**s["order_parameter"],
                                                   "final": math.inf}}, "nonfinite")):
        with pytest.raises(CodecError) as e:
            check_summary(bad)
        assert e.value.reason == reason


# ------------------------------------------------------------------ one meaning per name
def test_one_meaning_per_parameter_name():
    """A name declared in several groups is one quantity: same type, unit and range (one
    scenario key sets it everywhere). ``capacity`` is the CBBA bundle length only."""
    seen: dict[str, tuple] = {}
    for g in P.GROUPS.values():
        for f in dataclasses.fields(g):
            md = f.metadata
            what = (P._type(f), md["unit"], md["lo"], md["hi"], md["choices"])
            assert seen.setdefault(f.name, what) == what, (g.__name__, f.name)
    owners = [g.__name__ for g in P.GROUPS.values() if "capacity" in P.names(g)]
    assert owners == ["AllocateParams"]
    assert P.optimum_capacity(P.TaskParams(), P.AllocateParams(capacity=3)) == 3
    assert P.optimum_capacity(P.TaskParams(optimum_capacity=2), P.AllocateParams()) == 2


def test_renamed_keys_are_errors_that_name_the_known_ones(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('name = "s"\nmode = "dispatch"\n[params]\ncapacity = 2\n')
    with pytest.raises(SystemExit) as e:
        Scenario.load(str(p))
    assert "unknown parameter 'capacity'" in str(e.value) and "optimum_capacity" in str(e.value)
    p.write_text('name = "s"\nmode = "allocate"\n[[class]]\nname = "a"\ncount = 1\n'
                 'sensor_r = 2.0\n')
    with pytest.raises(SystemExit) as e:
        Scenario.load(str(p))
    assert "['sensor_r']" in str(e.value) and "task_sense_r" in str(e.value)
    for name in ("allocation", "mission", "hetero", "mission_hardened"):
        assert Scenario.load(name).params["capacity"] == 1


# ------------------------------------------------------------------ protocol 2 recordings
def old_class_wire(c) -> dict:
    """A class as protocol 2's Mission carried it (world/classes.py ResolvedClass.wire)."""
    d = {f: getattr(c, f) for f in ("name", "radius", "mass", "max_speed", "accel", "speed",
                                    "radio_range", "colour")}
    d["sensor_r"] = c.task_sense_r
    d["payload"] = -1.0 if math.isinf(c.payload) else c.payload
    d["capabilities"] = None if c.capabilities is None else list(c.capabilities)
    return d


def old_config(core: WorldCore, run: WorldRun) -> dict:
    """``ArenaInfo.config`` as protocol 2 wrote it (world/node.py resolved_config then)."""
    out = {"run": dataclasses.asdict(run), "scenario": dataclasses.asdict(core.sc),
           "physics": dataclasses.asdict(core.phys), "radio": dataclasses.asdict(core.radio),
           "protocol": 2}
    if core.roster.declared:
        out["classes"] = core.roster.describe()
    return json.loads(json.dumps(out, default=str))


def old_mission(core: WorldCore, i: int) -> dict:
    """Agent i's Mission fields as protocol 2 sent them (world/core.py mission_for then)."""
    sc, m = core.sc, core.mission_for(i)
    extra = {}
    if core.roster.declared:
        ro = core.roster
        extra = {"speed": ro.of(i).speed, "class": old_class_wire(ro.of(i)),
                 "classes": {"table": [old_class_wire(c) for c in ro.classes],
                             "of": list(ro.class_of)}}
    return {"k": "mission", "id": i, "mode": sc.mode, "arena": m.arena, "obstacles": m.obstacles,
            "goal": m.goal, "radius": m.radius, "vmax": m.vmax,
            "params": {"eta": sc.eta, "speed": sc.speed, **sc.params, **extra}}


@pytest.mark.parametrize("name", ["hetero", "mission", "crossing"])
def test_a_protocol_2_config_and_mission_read_as_the_world_resolves_them(name):
    from recorder import legacy
    run = WorldRun(agents=12)
    core = WorldCore(run, Scenario.load(name), PhysicsConfig(), RadioConfig())
    new = RunConfig.parse(resolved_config(run, core.sc, core.phys, core.radio))
    old = legacy.run_config(old_config(core, run))
    assert old.params == new.params and old.roster == new.roster
    assert old.run == new.run and old.scenario == new.scenario and old.physics == new.physics
    for i in (0, 11):
        got = decode(encode(Mission(**{k: v for k, v in legacy.mission(old_mission(core, i))
                                       .items() if k != "k"})))
        want = core.mission_for(i)
        assert got.params == want.params and got.roster == want.roster, i


def write_old_recording(path: Path) -> dict:
    """A tiny recording as a protocol 2 recorder wrote it: two agents fly onto two tasks,
    with the arena, missions, decisions, truth and the summary (the channels and JSON of
    recorder/record.py)."""
    from mcap.writer import Writer
    sc = Scenario(name="old", arena=(8.0, 8.0), spawn=(1.0, 1.0, 7.0, 7.0), mode="mission",
                  speed=1.0, eta=0.2,
                  params={"task_sense_r": 2.5, "sensor_r": 0.7, "flock_s": 0.5,
                          "tasks": 2})
    run = WorldRun(agents=2, seed=5, rate=20.0, run="old")
    core = WorldCore(run, sc, PhysicsConfig(), RadioConfig())
    tasks = [[2.0, 2.0, 1.0], [6.0, 6.0, 1.0]]
    arena = {"k": "arena", "t": 100.0, "size": [8.0, 8.0], "obstacles": [], "radio_range": 6.0,
             "radius": 0.25, "config": old_config(core, run), "starts": [[1.0, 2.0], [7.0, 6.0]],
             "goals": [], "tasks": tasks, "task_kinds": []}
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="swarm-mesh recorder (protocol 2)")
        w.add_metadata("recorder", {"run": "old", "protocol": "2"})
        cfg = arena["config"]
        w.add_metadata("config", {"json": json.dumps(cfg), **{k: json.dumps(cfg[k]) for k in (
            "run", "scenario", "physics", "radio", "protocol")}})
        sid = w.register_schema("swarm", "jsonschema", b"{}")
        ch = {t: w.register_channel(t, "json", sid) for t in (
            "/world/arena", "/world/truth", "/agent/mission", "/agent/cmd", "/world/summary")}

        def put(topic, t, d):
            w.add_message(ch[topic], log_time=int(t * 1e9), data=json.dumps(d).encode(),
                          publish_time=int(t * 1e9))
        put("/world/arena", 100.0, arena)
        for i in range(2):
            put("/agent/mission", 100.01, old_mission(core, i))
        for k in range(60):                     # 3 s: each flies onto its task and stays
            t = k / 20.0
            x0 = min(2.0, 1.0 + t)
            x1 = max(6.0, 7.0 - t)
            put("/world/truth", 100.05 + t, {"k": "truth", "seq": k + 1, "t": 100.05 + t,
                                             "sim_t": round(t + 0.05, 3), "ids": [0, 1],
                                             "x": [x0, x1], "y": [2.0, 6.0], "vx": [1.0, -1.0],
                                             "vy": [0.0, 0.0], "hits_aa": 0, "hits_ao": 0})
            for i in range(2):
                put("/agent/cmd", 100.06 + t, {"k": "cmd", "id": i, "seq": k + 1,
                                               "t": 100.06 + t, "vx": 0.0, "vy": 0.0,
                                               "obs_seq": k + 1, "rx_n": 0})
        put("/world/summary", 103.2, {"k": "summary", "t": 103.2, "data": {
            "agents": 2, "duration_s": 3.0, "coverage": {"fraction": 0.0},
            "allocation": {"serviced": 2}}})
        w.finish()
    return {"core": core, "tasks": tasks}


def test_an_old_recording_is_read_by_info_metrics_and_replay(tmp_path):
    from mesh.coverage import TruthCoverage
    from recorder.info import info
    from recorder.metrics import metrics_from_log
    from recorder.replay import load_inputs
    path = tmp_path / "old.mcap"
    made = write_old_recording(path)
    rep = info(str(path), scan=True)
    assert rep["scenario"] == "old" and rep["seed"] == 5 and rep["agents"] == 2
    res = metrics_from_log(str(path))
    assert not any("does not parse" in n for n in res["notes"]), res["notes"]
    m = res["metrics"]
    # re-judged with the recorded task_sense_r and the declared service_tol default
    assert m["allocation"]["serviced"] == 2 and m["allocation"]["double_serviced"] == 0
    # swept with the recorded sensor_r (0.7 m), not the declared 1.0 m
    cov = TruthCoverage([8.0, 8.0], [], 0.7, P.CoverageParams().cell)
    for k in range(60):
        t = k / 20.0
        cov.tick(np.array([[min(2.0, 1.0 + t), 2.0], [max(6.0, 7.0 - t), 6.0]]),
                 round(t + 0.05, 3))
    assert m["coverage"]["fraction"] == round(cov.fraction(), 4)
    assert "consensus" in m                     # a mission: flock_s from the recording (0.5)
    inp = load_inputs(str(path), 1)
    assert inp["config"].run.seed == 5 and inp["config"].run.rate == 20.0
    mission = decode(inp["missions"][0][1], expect=Mission)        # today's wire
    assert mission.id == 1 and set(mission.params) == {g.GROUP for g in
                                                       P.MODE_PARAMS["mission"]}
    assert mission.params["cover"]["sensor_r"] == 0.7
    assert mission.params == made["core"].mission_for(1).params


# ------------------------------------------------------------------ no default by hand
# learn/twin.py's TwinSpec is being rewritten onto the world's typed groups by another change
NOT_YET: set[str] = set()


def test_recorder_and_learn_supply_no_parameter_default_by_hand():
    names = set()
    for g in P.GROUPS.values():
        names |= P.names(g)
    for cls in SECTIONS.values():
        names |= set(cls.FIELDS)
    pat = re.compile(r"""\.get\(\s*["'](%s)["']\s*,""" % "|".join(sorted(names)))
    found = []
    for p in sorted([*ROOT.glob("recorder/*.py"), *ROOT.glob("learn/*.py")]):
        rel = p.relative_to(ROOT).as_posix()
        if rel in NOT_YET:
            continue
        for k, line in enumerate(p.read_text().splitlines(), 1):
            if pat.search(line):
                found.append(f"{rel}:{k}: {line.strip()}")
    assert not found, "\n".join(found)
