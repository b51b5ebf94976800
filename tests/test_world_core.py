"""The world's simulation core in-process, with no network: the tick order, membership,
stale commands, determinism, and a plugin (the collision judge) driven by it."""

from __future__ import annotations

import types

import numpy as np
import pytest
from scipy.spatial import cKDTree

from world.config import PhysicsConfig, RadioConfig, RunConfig, Scenario
from world.core import STALE_CMD_S, WorldCore, sensor_phases
from world.judge import Watch
from world.plugin import Plugin, RunInfo


def core_with(plugins, n=6, seed=1, scenario="flock"):
    sc, phys = Scenario.load(scenario), PhysicsConfig()
    cfg = RunConfig(agents=n, seed=seed, rate=20.0)
    core = WorldCore(cfg, sc, phys, RadioConfig(), plugins)
    info = RunInfo(cfg, sc, phys, RadioConfig(), None, core.spawn, core.goals, None,
                   core.arena.free_at)
    ctx = types.SimpleNamespace(info=info, request_stop=lambda reason: None)
    for p in plugins:
        p.start(ctx)
    return core


def run(core, steps, commands=lambda k: {}, alive=lambda k: None):
    """Drive the core as the shell does; returns the tick outputs."""
    outs = []
    members = set(range(core.n))
    for k in range(steps):
        now = k * core.dt
        if core.tick_due():
            a = alive(k)
            core.membership(members if a is None else a)
        for i, v in commands(k).items():
            core.command(i, *v, now)
        core.step(now)
        if core.tick_due():
            outs.append(core.tick(now))
    return outs


class Order(Plugin):
    """Records the order the core calls its hooks in."""

    def __init__(self):
        self.calls = []

    def on_step(self, step):
        self.calls.append("step")

    def sense(self, i, k, tick):
        self.calls.append("sense")
        return {"mission_t": tick.sim_t}

    def on_tick(self, tick):
        self.calls.append("tick")


def test_the_tick_runs_in_its_fixed_order():
    p = Order()
    core = core_with([p], n=3)
    outs = run(core, 10)
    # 5 physics steps a period (100 Hz / 20 Hz), then sensing for each agent, then metrics
    assert p.calls == (["step"] * 5 + ["sense"] * 3 + ["tick"]) * 2
    assert [o.truth.seq for o in outs] == [1, 2]
    assert all(o.ext["mission_t"] == outs[0].truth.sim_t for o in outs[0].obs)
    assert outs[0].truth.sim_t == pytest.approx(0.05)


def test_readings_only_for_live_agents_and_bodies_follow_membership():
    core = core_with([], n=4)
    outs = run(core, 20, alive=lambda k: {0, 1, 3} if k >= 5 else None)
    assert sorted(o.id for o in outs[0].obs) == [0, 1, 2, 3]
    assert sorted(o.id for o in outs[-1].obs) == [0, 1, 3]
    assert outs[-1].truth.ids == [0, 1, 3]              # the dead agent's drone left
    back = run(core, 10)                                  # it rejoins where it was
    assert back[-1].truth.ids == [0, 1, 2, 3]


def test_a_stale_command_holds_the_drone_still():
    core = core_with([], n=1, scenario="baseline")
    core.membership({0})
    core.command(0, 1.0, 0.0, 0.0)
    for k in range(20):
        core.step(0.0)                      # fresh: it accelerates
    assert core.arena.state()[2][0, 0] > 0.3
    for k in range(200):
        core.step(STALE_CMD_S + 1.0)        # the command is older than the bound now
    assert abs(core.arena.state()[2][0, 0]) < 1e-3


def test_same_seed_same_commands_same_truth():
    def drive(k):
        rng = np.random.default_rng(k)
        return {i: tuple(rng.uniform(-1, 1, 2)) for i in range(5)}
    a = run(core_with([], n=5, seed=3), 200, drive)
    b = run(core_with([], n=5, seed=3), 200, drive)
    assert [o.truth.x for o in a] == [o.truth.x for o in b]
    assert [o.obs[0].x for o in a] == [o.obs[0].x for o in b]      # sensor noise too


def test_the_judge_sees_every_instant_truth_shows_even_as_bodies_leave():
    """The judge's minimum separation is never above the closest pair any tick's truth
    showed, also when a drone leaves the arena right after a tick (its last instant is
    judged though no step starts from it)."""
    for seed in range(6):
        rng = np.random.default_rng(seed)
        w = Watch(Scenario.load("flock"), PhysicsConfig())
        core = core_with([w], n=6, seed=seed)
        members = set(range(6))
        closest = np.inf

        def alive(k):
            if rng.random() < 0.05:
                members.symmetric_difference_update({int(rng.integers(6))})
            return members

        def drive(k):
            return {i: tuple(rng.uniform(-1, 1, 2)) for i in members if rng.random() < 0.2}
        for out in run(core, 1400, drive, alive):
            pos = np.column_stack([out.truth.x, out.truth.y])
            if len(pos) > 1:
                closest = min(closest, cKDTree(pos).query(pos, k=2)[0][:, 1].min() - 0.5)
        assert w.judge.min_separation <= closest + 1e-9, seed


def test_sensor_phases_are_stable_per_seed_and_spread_over_the_period():
    """Spread: every phase of the 5 physics steps of a 20 Hz period holds n / 5 agents, the
    same ones for the same seed, others for another; sync: all at the tick."""
    a, b = sensor_phases(7, 23, 5, "spread"), sensor_phases(7, 23, 5, "spread")
    assert (a == b).all() and not (a == sensor_phases(8, 23, 5, "spread")).all()
    assert sorted(np.bincount(a, minlength=5).tolist()) == [4, 4, 5, 5, 5]
    assert (sensor_phases(7, 23, 5, "sync") == 0).all()
    assert (sensor_phases(7, 23, 1, "spread") == 0).all()
    with pytest.raises(ValueError):
        sensor_phases(7, 23, 5, "random")


def test_spread_phases_take_each_reading_once_a_period_at_its_own_step():
    """The shell asks for readings after every step: each live agent gets exactly one per
    control period, taken at the step of its phase (its sim time), from the state then."""
    sc, phys = Scenario.load("flock"), PhysicsConfig()
    cfg = RunConfig(agents=10, seed=3, rate=20.0, sensor_phases="spread")
    core = WorldCore(cfg, sc, phys, RadioConfig())
    core.membership(set(range(10)))
    got: dict[int, list[float]] = {}
    for k in range(29):                   # the first tick after step 5, then five periods
        core.command(0, 0.5, 0.0, k * core.dt)
        core.step(k * core.dt)
        out = core.tick(k * core.dt).obs if core.tick_due() else core.sense_due(k * core.dt)
        for o in out:
            got.setdefault(o.id, []).append(o.sim_t)
            assert round(o.sim_t / core.dt) % core.steps_per_tick == core.phase[o.id]
    assert sorted(got) == list(range(10))
    assert all(len(ts) == 5 and np.allclose(np.diff(ts), 0.05) for ts in got.values()), got
    assert len(set(core.phase.tolist())) == core.steps_per_tick


def test_home_sectors_are_at_most_one_per_agent():
    """A sector nobody owns is swept only when every owner's own is clean: the world hands
    out at most one sector per agent (dispatch.toml asks for 12)."""
    sc = Scenario.load("learn/scenarios/dispatch.toml")
    for n, want in ((5, 5), (12, 12), (20, 12)):
        core = WorldCore(RunConfig(agents=n, seed=1), sc, PhysicsConfig(),
                         RadioConfig(range=sc.radio_range))
        assert core.mission_for(0).params["cover"]["home_sectors"] == want, n
