"""The learned dispatcher decides alike in the twin and in an agent process (pure): from the
same beliefs, the twin's batched inputs and the agent behaviour's own (agent/dispatch.py)
are the same observation, mask and targets, and the actor and the teacher make the same
choice. The twin's beliefs come from flying a few seconds of the dispatch mission."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from tests.conftest import need

need("numba")

from agent import macro  # noqa: E402
from agent.behaviour import View  # noqa: E402
from agent.coverage import CoverageGrid  # noqa: E402
from agent.dispatch import DispatchMode, MacroActor  # noqa: E402
from agent.neighbours import Neighbour, NeighbourTable  # noqa: E402

SCENARIO = "learn/scenarios/dispatch.toml"


@pytest.fixture(scope="module")
def flown():
    from learn.dispatch_twin import DispatchTwin
    tw = DispatchTwin(SCENARIO, n_envs=2, seed=3)
    tw.reset()
    for _ in range(60):                       # 30 s of the teacher: tasks known, cells swept
        inp = tw.decide_inputs()
        tw.step(inp, macro.teacher(inp).reshape(tw.E, tw.N))
    return tw


def mission(i: int, mode: str = "dispatch", agents: int = 12):
    from world.config import PhysicsConfig, RadioConfig, RunConfig, Scenario
    from world.core import WorldCore
    sc = Scenario.load(SCENARIO)
    sc.mode = mode
    core = WorldCore(RunConfig(agents=agents, seed=1), sc, PhysicsConfig(),
                     RadioConfig(range=sc.radio_range))
    return core.mission_for(i)


def agent_view(tw, e: int, i: int):
    """Agent i of env e as a DispatchMode with the twin's beliefs, and its View."""
    now = float(tw.now()[e])
    a = DispatchMode(i, np.random.default_rng(0))
    m = mission(i)
    a.grid = CoverageGrid(tuple(m.arena), a.params(m, macro_cover()).cell)
    a.grid.seen[:] = tw.seen[e, i]
    for j in np.nonzero(tw.known[e, i])[0]:
        a.known[int(j)] = (float(tw.task_xy[e, j, 0]), float(tw.task_xy[e, j, 1]),
                           float(tw.service[e, j]), float(tw.expire[e, j]))
    a.done = {int(j) for j in np.nonzero(tw.done[e, i])[0]}
    nt = NeighbourTable(i)
    for j in range(tw.N):
        if j != i and tw.nb_tick[e, i, j] >= 0 and tw.alive[e, i]:
            tg = tw.nb_tgt[e, i, j]
            nt.table[j] = Neighbour(j, 1, float(tw.nb_sent[e, i, j]), now,
                                    float(tw.nb_pos[e, i, j, 0]), float(tw.nb_pos[e, i, j, 1]),
                                    0.0, 0.0, 0.0, {"dsp": {"tgt": [float(tg[0]), float(tg[1]),
                                                                    -1]}})
    v = View(i, now, float(tw.fix[e, i, 0]), float(tw.fix[e, i, 1]), float(tw.fix_v[e, i, 0]),
             float(tw.fix_v[e, i, 1]), [4.0] * 8, 4.0, nt, m, np.random.default_rng(0),
             sensed={"mission_t": now})
    return a, v, now


def macro_cover():
    from mesh.params import CoverParams
    return CoverParams


def test_same_beliefs_same_observation_and_same_choice(flown):
    tw = flown
    inp = tw.decide_inputs()
    rng = np.random.default_rng(5)
    arrays = {"l0.w": rng.normal(0, 0.3, (macro.OBS_DIM, 32)), "l0.b": np.zeros(32),
              "l1.w": rng.normal(0, 0.3, (32, 32)), "l1.b": np.zeros(32),
              "l2.w": rng.normal(0, 0.3, (32, macro.N_ACTIONS)), "l2.b": np.zeros(macro.N_ACTIONS)}
    actor = MacroActor(arrays, {"obs_dim": macro.OBS_DIM, "n_actions": macro.N_ACTIONS})
    checked = 0
    for e in range(tw.E):
        for i in range(tw.N):
            if not tw.alive[e, i]:
                continue
            b = e * tw.N + i
            a, v, now = agent_view(tw, e, i)
            mine = a.inputs(v, now)
            assert np.allclose(mine.obs[0], inp.obs[b], atol=1e-5), (e, i)
            assert (mine.mask[0] == inp.mask[b]).all(), (e, i)
            ok = mine.mask[0]
            assert np.allclose(mine.target[0][ok], inp.target[b][ok], atol=1e-9), (e, i)
            assert (mine.task_id[0][ok] == inp.task_id[b][ok]).all(), (e, i)
            assert macro.teacher(mine)[0] == macro.teacher(inp)[b]
            assert actor.choose(mine.obs, mine.mask)[0] == actor.choose(inp.obs[b:b + 1],
                                                                        inp.mask[b:b + 1])[0]
            checked += 1
    assert checked >= 20
    # the comparison is not empty: agents know tasks, have heard teammates, swept cells
    assert tw.known.any() and (tw.nb_tick >= 0).any() and np.isfinite(tw.seen).any()


def _random_actor(header: dict) -> MacroActor:
    rng = np.random.default_rng(5)
    arrays = {"l0.w": rng.normal(0, 0.3, (macro.OBS_DIM, 8)), "l0.b": np.zeros(8),
              "l1.w": rng.normal(0, 0.3, (8, macro.N_ACTIONS)), "l1.b": np.zeros(macro.N_ACTIONS)}
    return MacroActor(arrays, {"obs_dim": macro.OBS_DIM, "n_actions": macro.N_ACTIONS} | header)


@pytest.mark.parametrize("agents", [12, 6, 3])
def test_an_actor_flies_the_home_sectors_the_mission_hands_out(agents):
    """The twin cuts the arena into min(home_sectors, n) sectors; an agent with a learned
    actor trained on 12 does the same at n < 12 (else sectors nobody owns go unswept), and
    one trained without sectors (no ``sectors`` in its header) keeps flying without."""
    from types import SimpleNamespace
    m = mission(0, agents=agents)
    v = SimpleNamespace(mission=m)
    a = DispatchMode(0, np.random.default_rng(0))
    a.grid = CoverageGrid(tuple(m.arena), a.params(m, macro_cover()).cell)
    assert a.spec(v).sectors == min(12, agents)              # the teacher: the mission's
    a.actor = _random_actor({"sectors": 12})
    assert a.spec(v).sectors == min(12, agents)
    a.actor = _random_actor({})
    assert a.spec(v).sectors == 0
    # a mission that hands out no sectors (the static service task) leaves the actor its own
    bare = SimpleNamespace(mission=msgspec.structs.replace(
        m, params=m.params | {"cover": m.params["cover"] | {"home_sectors": 0}}))
    a.actor = _random_actor({"sectors": 12})
    assert a.spec(bare).sectors == 12
    a.actor = None
    assert a.spec(bare).sectors == 0


class _TeacherAsActor:
    """An "actor" that chooses what the teacher would (from the same obs and mask)."""

    def choose(self, obs, mask):
        return macro.teacher(macro.DecideInputs(obs, mask, None, None, homed=True))


def test_the_evaluation_counts_an_actors_departures_from_its_teacher():
    """``learn eval``'s twin rows say how often a learned actor chose otherwise than its
    teacher would have in its place: an actor that is the teacher departs on no decision and
    scores the teacher's J on the same seed."""
    from learn.evaluate import summarize, twin_rows
    r = twin_rows(SCENARIO, [9001], {"same": _TeacherAsActor()}, 12)
    s = {k: summarize(v) for k, v in r.items()}
    assert s["same"]["differ_from_teacher_mean"] == 0.0
    assert s["teacher"]["differ_from_teacher_mean"] is None
    assert s["same"]["per_seed"] == s["teacher"]["per_seed"]
    # an untrained actor departs on most of its decisions
    rand = summarize(twin_rows(SCENARIO, [9001], {"rand": _random_actor({})}, 12,
                               teacher=False)["rand"])
    assert rand["differ_from_teacher_mean"] > 0.3


def test_the_dispatchers_memory_dates_its_sweeps_when_the_mission_has_no_revisits():
    """Its patrol blocks are scored by how long ago they were swept. A mission with
    ``revisit_s = 0`` (the static service task) had left every cell undated, every block
    read as never swept, and each drone patrolled the block it was in (coverage 0.22 in
    60 s). The scripted sweep keeps its undated memory there."""
    from agent.missions import MapBuild
    m = mission(0)
    m = msgspec.structs.replace(m, params=m.params | {"cover": m.params["cover"]
                                                      | {"revisit_s": 0.0}})
    for cls, dated in ((DispatchMode, True), (MapBuild, False)):
        a = cls(0, np.random.default_rng(0))
        v = View(0, 12.5, 5.0, 5.0, 0.0, 0.0, [4.0] * 8, 4.0, NeighbourTable(0), m,
                 np.random.default_rng(0), sensed={"mission_t": 12.5})
        a.cover_mark(v)
        r, c = int(5.0 / a.grid.cell), int(5.0 / a.grid.cell)
        assert a.grid.covered[r, c]
        assert (a.grid.seen[r, c] == 12.5) if dated else np.isneginf(a.grid.seen[r, c])


def test_the_twin_gives_an_actor_the_scales_the_agent_gives_it():
    """On a mission other than its own (the static service task: 60 s, no sectors) an
    actor flies with its header's scales in the agent process; the twin's rows for it
    must use the same, or the twin scores another observation than the mesh flies."""
    from learn.dispatch_twin import DispatchTwin
    h = {"horizon_s": 150.0, "deadline_scale_s": 10.0, "revisit_s": 10.0, "mate_range_m": 6.0,
         "sectors": 12}
    svc = "learn/scenarios/service.toml"
    bare = DispatchTwin(svc, n_envs=1, seed=0)
    flown = DispatchTwin(svc, n_envs=1, seed=0, header=h)
    assert bare.macro.sectors == 0 and bare.macro.horizon == 60.0
    assert flown.macro == bare.macro.flown_by(h)
    assert (flown.macro.sectors, flown.macro.horizon) == (12, 150.0)
    flown.reset()
    assert flown.decide_inputs().homed
