"""The learned policy's deployment side: export parity (numpy vs torch), and the agent
behaviour building the same observation as the twin from the same local view."""

import types

import numpy as np
import pytest

from tests.conftest import need

torch = need("torch")
need("numba")

from agent.neighbours import Neighbour, NeighbourTable  # noqa: E402
from agent.policy import Actor, PolicyMode  # noqa: E402
from agent.policy_obs import OBS_DIM, SELF_DIM  # noqa: E402
from learn.export import export_actor  # noqa: E402
from learn.mappo import ActorNet  # noqa: E402
from learn.twin import Twin, TwinSpec  # noqa: E402
from mesh.params import resolve_mode  # noqa: E402

SCENARIO = "learn/scenarios/service.toml"


def random_actor(seed=0):
    torch.manual_seed(seed)
    a = ActorNet()
    for p in a.parameters():
        p.data.normal_(0.0, 0.3)
    a.obs_mean.normal_(0.0, 0.2)
    a.obs_std.uniform_(0.5, 2.0)
    return a


def test_exported_actor_matches_torch(tmp_path):
    a = random_actor()
    path = tmp_path / "p.npz"
    header = export_actor(a, str(path), {"n_agents": 12, "radio_range": 6.0, "decide_every": 4})
    assert header["obs_dim"] == OBS_DIM
    np_actor = Actor.load(str(path))
    spec = TwinSpec.from_scenario(SCENARIO)
    tw = Twin(spec, 8, seed=1)
    tw.reset()
    for _ in range(30):
        tw.step(np.random.default_rng(0).uniform(-1, 1, (8, 12, 2)))
    obs = tw.observe().reshape(-1, OBS_DIM)             # real observations, not noise
    with torch.no_grad():
        t = a(torch.as_tensor(obs)).numpy()
    n = np_actor.mean(obs)
    assert np.abs(t - n).max() < 1e-5
    assert np.allclose(np_actor.act(obs), np.clip(n, -1, 1))


def test_actor_file_is_checked(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, header=np.frombuffer(b'{"format": "other"}', dtype=np.uint8))
    with pytest.raises(ValueError):
        Actor.load(str(p))


def test_agent_builds_the_twins_observation():
    """Agent 0's observation from a View (neighbour table, task sensor, gossip) equals the
    twin's for the same state: one observation builder, the same belief rules."""
    spec = TwinSpec.from_scenario(SCENARIO)
    tw = Twin(spec, 1, seed=3)
    tw.reset()
    rng = np.random.default_rng(1)
    for _ in range(40):
        tw.step(rng.uniform(-1, 1, (1, 12, 2)))
    v = tw.views()
    i = 0
    # the agent's beliefs = the twin's for agent 0 (known / done / visited)
    beh = PolicyMode(i, rng)
    beh.actor = types.SimpleNamespace(header={"n_agents": 12, "radio_range": spec.radio.range})
    open_ = v["task_open"][0, i]
    for j in range(tw.M):
        if (tw.known[0, i] >> j) & 1:
            beh.tasks[j] = (float(tw.task_xy[0, j, 0]), float(tw.task_xy[0, j, 1]), 2.0)
        if (tw.done[0, i] >> j) & 1:
            beh.done.add(j)
    beh.visited = int(tw.visited[0, i])
    table = NeighbourTable(i)
    now = 100.0
    for j in range(12):
        if v["nbr_valid"][0, i, j]:
            table.table[j] = Neighbour(j, 1, now - v["nbr_age"][0, i, j], now,
                                       *tw.nb_pos[0, i, j], *tw.nb_vel[0, i, j], 0.0, {})
    mission = types.SimpleNamespace(arena=list(spec.arena), vmax=spec.speed, params={})
    view = types.SimpleNamespace(x=v["xy"][0, i, 0], y=v["xy"][0, i, 1], vx=v["v"][0, i, 0],
                                 vy=v["v"][0, i, 1], scan=list(v["scan"][0, i]),
                                 scan_range=spec.phys.scan_range, neighbours=table,
                                 mission=mission, now=now)
    got = beh.observation(view)[0]
    want = tw.observe()[0, i]
    assert got.shape == (OBS_DIM,)
    assert np.abs(got - want).max() < 1e-5
    assert open_.sum() == sum(1 for j in beh.tasks if j not in beh.done)
    assert want[SELF_DIM:].any()                       # it heard someone


def test_policy_mode_flies_and_gossips(tmp_path):
    a = random_actor(2)
    path = tmp_path / "p.npz"
    export_actor(a, str(path), {"n_agents": 12, "radio_range": 6.0, "decide_every": 4})
    beh = PolicyMode(3, np.random.default_rng(0))
    mission = types.SimpleNamespace(arena=[20.0, 20.0], vmax=1.0,
                                    params=resolve_mode("policy", {
                                        "policy": str(path), "service_tol": 0.3,
                                        "task_service": 2.0}))
    table = NeighbourTable(3)
    table.table[5] = Neighbour(5, 1, 9.95, 10.0, 11.0, 10.0, 0.1, 0.0, 0.0,
                               {"pol": {"k": [[7, 12.0, 12.0, 2.0]], "d": [], "v": 1}})
    for k in range(6):
        view = types.SimpleNamespace(id=3, now=10.0 + 0.05 * k, x=10.0, y=10.0, vx=0.0, vy=0.0,
                                     scan=[4.0] * 8, scan_range=4.0, neighbours=table,
                                     mission=mission, sensed={"tasks": [[2, 10.5, 10.0, 2.0]]})
        d = beh.step(view)
        assert abs(d.vx) <= 1.0 and abs(d.vy) <= 1.0
    assert set(beh.tasks) == {2, 7}                    # own sensor + gossip
    assert d.ext["pol"]["k"][0][0] == 2 and d.ext["pol"]["v"] & 1
    assert beh.decisions == 2                          # ticks 0 and 4 of 6
    rep = beh.report()["policy"]
    assert rep["n_ms"] == 2 and rep["ms_p50"] > 0
