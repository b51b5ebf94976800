"""Agent classes without processes: [[class]] tables, the roster, per-sender radio range
(asymmetric links), tasks that need a capability (sensor, truth judge, violations, per-class
summary) and what an agent learns of its class from its Mission."""

import math

import numpy as np
import pytest

from agent.cbba import AgentClass, CbbaParams, CbbaState, Task, build_bundle, class_of, \
    team_classes
from mesh.codec import CodecError
from mesh.roster import Roster as TeamRoster
from mesh.tasks import TaskBoard, by_class, can_service, honest_service, place_tasks
from world.classes import AgentClassSpec, Roster, parse_classes, roster_for, split_counts
from world.config import PhysicsConfig, RadioConfig, Scenario
from world.radio import RadioModel
from world.spatial import Snapshot


def snap_of(points):
    pos = np.array(points, dtype=float)
    return Snapshot(0.0, list(range(len(points))), pos, np.zeros_like(pos))


def test_no_class_tables_is_one_default_class_and_changes_nothing():
    sc = Scenario.load("mission")
    assert sc.classes == []
    r = roster_for(sc, PhysicsConfig(), 12)
    assert not r.declared and r.radio_ranges() == []
    c = r.of(5)
    phys = PhysicsConfig()
    assert (c.radius, c.mass, c.max_speed, c.accel) == (phys.radius, phys.mass,
                                                        phys.speed_max, phys.accel_max)
    assert c.speed == sc.speed and c.radio_range == sc.radio_range
    assert c.capabilities is None and math.isinf(c.payload)


def test_hetero_scenarios_load_with_their_classes():
    mixed, uniform = Scenario.load("hetero"), Scenario.load("hetero_uniform")
    assert [c.name for c in mixed.classes] == ["scout", "lifter"]
    r = roster_for(mixed, PhysicsConfig(), 12)
    assert r.counts == [6, 6] and r.of(0).name == "scout" and r.of(11).name == "lifter"
    assert r.radio_ranges() == [10.0] * 6 + [6.0] * 6
    u = roster_for(uniform, PhysicsConfig(), 12)
    # the baseline flies the mean of each attribute
    for attr in ("speed", "radius", "mass", "max_speed", "accel", "radio_range"):
        mean = (getattr(r.of(0), attr) + getattr(r.of(11), attr)) / 2
        assert getattr(u.of(0), attr) == pytest.approx(mean), attr
    # the same mission: arena, spawn region, tasks
    assert (mixed.arena, mixed.spawn, mixed.params) == (uniform.arena, uniform.spawn,
                                                        uniform.params)


@pytest.mark.parametrize("counts,n,want", [([6, 6], 12, [6, 6]), ([6, 6], 7, [4, 3]),
                                           ([1, 2], 30, [10, 20]), ([3, 1], 1, [1, 0]),
                                           ([2, 2, 2], 10, [4, 3, 3])])
def test_counts_scale_to_the_swarm_size(counts, n, want):
    got = split_counts(counts, n)
    assert got == want and sum(got) == n


@pytest.mark.parametrize("table,needle", [
    ([{"name": "a", "count": 1, "speeed": 1.0}], "unknown [[class]] keys"),
    ([{"name": "", "count": 1}], "name"),
    ([{"name": "a", "count": 1}, {"name": "a", "count": 1}], "twice"),
    ([{"name": "a", "count": -1}], "count"),
    ([{"name": "a", "count": 1, "radius": 0}], "radius"),
    ([{"name": "a", "count": 1, "speed": float("nan")}], "speed"),
    ([{"name": "a", "count": 1, "capabilities": "lift"}], "capabilities"),
    ([{"name": "a", "count": 1, "colour": "red"}], "colour"),
    ([{"name": "a", "count": 0}], "all 0"),
])
def test_bad_class_tables_are_refused_by_name(table, needle):
    with pytest.raises(SystemExit, match=None) as e:
        parse_classes(table, "x.toml")
    assert needle in str(e.value)


def test_a_bad_class_table_in_a_scenario_file_is_one_error(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('name = "s"\n[[class]]\nname = "a"\ncount = 2\nmass = "heavy"\n')
    with pytest.raises(SystemExit) as e:
        Scenario.load(str(p))
    assert "mass" in str(e.value)


def test_per_sender_range_makes_links_asymmetric():
    # a scout (10 m) and a lifter (6 m) 8 m apart: the scout is heard, the lifter is not
    cfg = RadioConfig(range=8.0, base_loss=0.0, edge_loss=0.0, ranges=[10.0, 6.0])
    m = RadioModel(cfg, seed=1)
    snap = snap_of([(0.0, 0.0), (8.0, 0.0)])
    d = m.route(np.array([0, 1] * 100), np.repeat(np.arange(100), 2), snap, 0.0)
    senders = np.array([0, 1] * 100)[d.packet]
    assert set(senders.tolist()) == {0} and set(d.receiver.tolist()) == {1}
    assert m.counters.dropped_range == 100 and m.counters.delivered == 100


def test_without_per_sender_ranges_the_radio_is_unchanged():
    snap = snap_of([(0.0, 0.0), (5.0, 0.0), (7.0, 0.0)])
    a = RadioModel(RadioConfig(range=6.0), seed=3)
    b = RadioModel(RadioConfig(range=6.0, ranges=[6.0, 6.0, 6.0]), seed=3)
    s, q = np.array([0, 1, 2] * 50), np.repeat(np.arange(50), 3)
    da, db = a.route(s, q, snap, 0.0), b.route(s, q, snap, 0.0)
    assert np.array_equal(da.packet, db.packet) and np.array_equal(da.receiver, db.receiver)
    assert a.counters.as_dict() == b.counters.as_dict()


def lift_board(able=None):
    tasks = [(1.0, 0.0, 1.0), (0.0, 1.0, 1.0, "lift", 3.0)]
    return TaskBoard(tasks, sense_r=5.0, tol=0.3, able=able)


def test_the_task_sensor_says_what_a_task_needs():
    b = lift_board()
    assert b.sensed((0.0, 0.0)) == [[0, 1.0, 0.0, 1.0], [1, 0.0, 1.0, 1.0, "lift", 3.0]]
    assert b.sensed((0.0, 0.0), r=1.0) == [[0, 1.0, 0.0, 1.0], [1, 0.0, 1.0, 1.0, "lift", 3.0]]
    assert b.sensed((0.0, 0.0), r=0.5) == []
    # what CBBA learns from it keeps the requirement
    st = CbbaState(0)
    st.learn(b.sensed((0.0, 0.0)))
    assert (st.tasks[1].cap, st.tasks[1].weight) == ("lift", 3.0)


def test_servicing_without_the_capability_is_a_violation_not_a_service():
    caps = {0: (("survey",), 0.0), 1: (("lift", "survey"), 5.0)}
    able = lambda a, t: can_service(*caps[a], t)      # noqa: E731
    b = lift_board(able)
    # agent 0 (a scout) sits on the lift task, agent 1 (a lifter) on the survey task
    for _ in range(30):
        b.judge(snap_of([(0.0, 1.0), (1.0, 0.0)]), 0.05, 0.0)
    assert 1 not in b.serviced and b.violations == {(1, 0)}
    assert b.serviced[0][0] == 1
    h = honest_service(b, {}, range(2))
    assert h == {"honest_tasks": 2, "honest_serviced": 1, "capability_violations": 1}
    # a lift task nobody honest can do is not an honest task
    assert honest_service(b, {1: "grab"}, range(2))["honest_tasks"] == 1
    rows = by_class(b, {0: [1], 1: [0]}, [0, 1], ["scout", "lifter"])
    assert rows["scout"] == {"agents": 1, "claimed": 1, "serviced": 0, "claimed_unable": 1}
    assert rows["lifter"] == {"agents": 1, "claimed": 1, "serviced": 1, "claimed_unable": 0}


def test_lift_tasks_keep_their_kind_and_the_plain_placement_is_unchanged():
    spawn = [(5.0, 5.0), (6.0, 6.0)]
    free = lambda x, y, c: True      # noqa: E731
    a = place_tasks(spawn, 4, 3.0, 1.0, free, np.random.default_rng(0), (12, 12))
    b = place_tasks(spawn, 4, 3.0, 1.0, free, np.random.default_rng(0), (12, 12))
    assert a == b and all(len(t) == 3 for t in a)
    lift = place_tasks(spawn, 3, 2.0, 3.0, free, np.random.default_rng(1), (12, 12), taken=a,
                       kind=("lift", 3.0))
    assert all(t[3:] == ("lift", 3.0) for t in lift)
    assert all(math.dist(t[:2], u[:2]) >= 1.0 for t in lift for u in a)


def test_an_agent_learns_its_class_and_the_roster_from_its_mission():
    sc = Scenario.load("hetero")
    r = roster_for(sc, PhysicsConfig(), 12)
    ro = TeamRoster.parse(r.describe())
    (n0, scout), (n11, lifter) = ro.by_agent()[0], ro.by_agent()[11]
    assert class_of(scout, n0) == AgentClass("scout", 1.8, frozenset({"survey"}), 0.0)
    lifter = class_of(lifter, n11)
    assert lifter.payload == 5.0 and lifter.capabilities == frozenset({"lift", "survey"})
    roster = team_classes(ro)
    assert len(roster) == 12 and roster[0].speed == 2.2 and roster[11].speed == 0.9
    # a forged roster is a rejection with a reason, never a crash
    good = r.describe()
    for bad, reason in (({"scout": {**good["scout"], "speed": -1.0}}, "range"),
                        ({"scout": {**good["scout"], "capabilities": [1]}}, "type"),
                        ({"scout": {**good["scout"], "max_speed": 0.5}}, "range"),
                        ({"scout": good["scout"], "lifter": {**good["lifter"],
                                                             "agents": [0]}}, "range"),
                        ({"3x": good["scout"]}, "range"), ({"scout": {"agents": [0]}}, "schema"),
                        ("x", "type")):
        with pytest.raises(CodecError) as e:
            TeamRoster.parse(bad)
        assert e.value.reason == reason, bad
    assert not TeamRoster.parse({}) and not TeamRoster.parse(None)


def test_a_scout_never_bids_on_a_lift_task_and_bids_with_its_own_speed():
    tasks = [Task(0, 10.0, 0.0, 1.0), Task(1, 1.0, 0.0, 3.0, "lift", 3.0)]
    scout = CbbaState(0, CbbaParams(speed=1.8, capabilities=frozenset({"survey"}), payload=0.0))
    slow = CbbaState(1, CbbaParams(speed=0.6, capabilities=None, payload=5.0))
    for st in (scout, slow):
        st.learn(tasks)
    build_bundle(scout, (0.0, 0.0))
    build_bundle(slow, (0.0, 0.0))
    assert scout.bundle == [0]
    assert scout.y[0] > 100 * 0.95 ** (10.0 / 0.6)    # time, not distance: faster bids higher
    assert slow.bundle == [1]


def test_a_roster_of_specs_resolves_defaults_from_physics_and_scenario():
    sc = Scenario.load("allocation")
    phys = PhysicsConfig()
    r = Roster([AgentClassSpec(name="a", count=1, speed=9.0),
                AgentClassSpec(name="b", count=1, radio_range=3.0)], 2, phys, sc, 2.5)
    assert r.of(0).speed == phys.speed_max            # cruise never above its motor's limit
    assert r.of(1).radio_range == 3.0 and r.of(0).radio_range == sc.radio_range
    assert r.of(0).task_sense_r == 2.5
    assert r.of(0).colour != r.of(1).colour


def swap_with_orca(roster, lifter_parked=False):
    """A scout (r 0.2) and a lifter (r 0.35) swap sides head-on through ``OrcaMode``, each
    seeing the other as a heard neighbour, with perfect kinematics (or the lifter parked on
    the scout's path, as on a task it services); the closest gap between the true disc
    edges."""
    from agent.avoidance import OrcaMode
    from agent.behaviour import View
    from agent.neighbours import Neighbour
    from mesh.messages import Mission
    from mesh.params import resolve_mode
    params = resolve_mode("orca", {"orca_bias": 0.0, "orca_guard": 0.0})
    radii = (0.2, 0.35)
    goals = ((4.0, 0.05), (-4.0, -0.05))
    missions = [Mission(id=i, mode="orca", arena=[20.0, 20.0], obstacles=[], goal=list(goals[i]),
                        radius=radii[i], vmax=1.0, params=params, roster=roster or {})
                for i in range(2)]
    modes = [OrcaMode(i) for i in range(2)]
    pos = [np.array([-4.0, 0.05]), np.array([0.0, -0.05] if lifter_parked else [4.0, -0.05])]
    vel = [np.zeros(2), np.zeros(2)]
    gap, dt = math.inf, 0.05
    for k in range(240):
        t = k * dt
        for i in range(2):
            j = 1 - i
            n = Neighbour(j, k, t, t, float(pos[j][0]), float(pos[j][1]), float(vel[j][0]),
                          float(vel[j][1]), 0.0, {})
            v = View(i, t, float(pos[i][0]), float(pos[i][1]), float(vel[i][0]),
                     float(vel[i][1]), [4.0] * 8, 4.0, {j: n}, missions[i],
                     np.random.default_rng(i))
            if i == 1 and lifter_parked:
                continue
            d = modes[i].step(v)
            vel[i] = np.array([d.vx, d.vy])
        for i in range(2):
            pos[i] = pos[i] + vel[i] * dt
        gap = min(gap, float(np.hypot(*(pos[0] - pos[1]))) - sum(radii))
    return gap


def test_orca_keeps_each_neighbour_at_its_own_class_size():
    body = {"colour": "#1f77b4", "speed": 1.0, "max_speed": 1.0, "radio_range": 6.0,
            "payload": None, "capabilities": None}
    roster = {"scout": {**body, "agents": [0], "radius": 0.2},
              "lifter": {**body, "agents": [1], "radius": 0.35}}
    assert swap_with_orca(roster) > 0.0
    assert swap_with_orca(roster, lifter_parked=True) > 0.0
    # without the roster each takes the other for its own size: the scout under-estimates a
    # parked lifter by 0.15 m, and only its speed margins keep it off (0.04 m measured)
    assert swap_with_orca(None, lifter_parked=True) < swap_with_orca(roster, True) - 0.1
