"""The twin against the world (learn/twin.py vs world/physics.py, in process, no Zenoh)."""

import numpy as np
import pytest

from tests.conftest import need

need("numba")

from learn.twin import Twin, TwinSpec  # noqa: E402
from world.config import RadioConfig, Scenario  # noqa: E402
from world.physics import Arena  # noqa: E402

SCENARIO = "learn/scenarios/service.toml"


def run_both(starts, cmds, spec, sc):
    """The same command sequence (T, n, 2) in the twin and in world.physics.Arena."""
    ph = spec.phys
    tw = Twin(spec, 1, seed=0)
    tw.reset()
    tw.pos[0] = np.array(starts)
    tw.vel[0] = 0.0
    ar = Arena(sc, ph)
    for i, p in enumerate(starts):
        ar.add_agent(i, p)
    for k in range(len(cmds)):
        for i in range(len(starts)):
            ar.command(i, *cmds[k, i])
        for _ in range(spec.n_sub):
            ar.step(1.0 / ph.hz)
        tw.step(cmds[k][None])
    _, pw, _ = ar.state()
    return pw, tw.pos[0].copy(), ar, tw


def test_free_flight_matches_world_after_10s():
    sc = Scenario.load(SCENARIO)
    spec = TwinSpec.from_scenario(sc, n_agents=4)
    starts = [(2.0, 10.0), (10.0, 2.0), (18.0, 10.0), (10.0, 18.0)]
    T = int(round(10.0 / spec.period))
    cmds = np.random.default_rng(3).uniform(-1.6, 1.6, (T, 4, 2))   # beyond speed_max too
    pw, pt, _, _ = run_both(starts, cmds, spec, sc)
    assert np.hypot(*(pw - pt).T).max() < 1e-6


@pytest.mark.parametrize("case", ["wall", "obstacle", "head_on"])
def test_contacts_stay_within_5cm_after_10s(case):
    sc = Scenario.load(SCENARIO)
    spec = TwinSpec.from_scenario(sc, n_agents=2)
    T = int(round(10.0 / spec.period))
    cmds = np.zeros((T, 2, 2))
    if case == "wall":
        starts = [(1.0, 10.0), (10.0, 6.0)]
        cmds[:, 0] = [-1.0, 0.3]
        cmds[:, 1] = [0.0, -1.0]
    elif case == "obstacle":
        starts = [(1.0, 10.0), (10.0, 6.0)]
        cmds[:, 1] = [1.0, -0.4]
    else:
        starts = [(8.0, 10.0), (12.0, 10.0)]
        cmds[:60, 0] = [1.0, 0.0]
        cmds[:60, 1] = [-1.0, 0.0]
    pw, pt, ar, tw = run_both(starts, cmds, spec, sc)
    assert np.hypot(*(pw - pt).T).max() < 0.05
    # contacts counted as in the world (pymunk contact begins here)
    assert int(tw.ev_aa[0]) == ar.collisions["agent_agent"]
    assert int(tw.ev_ao[0]) == ar.collisions["agent_obstacle"]


def test_scan_matches_world_rays():
    sc = Scenario.load(SCENARIO)
    spec = TwinSpec.from_scenario(sc, n_agents=12)
    rng = np.random.default_rng(5)
    tw = Twin(spec, 1, seed=2)
    tw.reset()
    ar = Arena(sc, spec.phys)
    starts = ar.spawn_positions(12, rng, box=(0.5, 0.5, 19.5, 19.5))
    for i, p in enumerate(starts):
        ar.add_agent(i, p)
    tw.pos[0] = np.array(starts)
    tw.refresh()
    world = np.array([ar.scan(i) for i in range(12)])
    assert np.abs(world - tw.scan_out[0]).max() < 1e-6
    assert (world < spec.phys.scan_range).any()        # something was hit


def test_radio_loss_and_range_follow_the_config():
    sc = Scenario.load(SCENARIO)
    radio = RadioConfig(range=6.0, base_loss=0.1, edge_loss=0.4)
    spec = TwinSpec.from_scenario(sc, n_agents=2, radio=radio)
    E = 4000
    tw = Twin(spec, E, seed=3)
    tw.reset()
    d = np.where(np.arange(E) % 2 == 0, 3.0, 6.5)        # in range / beyond it
    tw.pos[:, 0] = [5.0, 10.0]
    tw.pos[:, 1] = np.stack([5.0 + d, np.full(E, 10.0)], axis=1)
    tw.refresh()
    tw.step(np.zeros((E, 2, 2)))
    tw.pos[:, 1] = np.stack([5.0 + d, np.full(E, 10.0)], axis=1)   # undo any drift
    heard = tw.nb_tick[:, 1, 0] >= 0
    near = heard[d == 3.0].mean()
    assert near == pytest.approx(1 - radio.loss_at(3.0), abs=0.03)
    assert not heard[d == 6.5].any()


def test_delay_in_ticks_and_message_age():
    sc = Scenario.load(SCENARIO)
    radio = RadioConfig(range=6.0, base_loss=0.0, edge_loss=0.0, delay_ms=120.0)
    spec = TwinSpec.from_scenario(sc, n_agents=2, radio=radio)
    tw = Twin(spec, 1, seed=4)
    tw.reset()
    tw.pos[0] = [(5.0, 10.0), (7.0, 10.0)]
    tw.refresh()
    ticks = 0
    while tw.nb_tick[0, 1, 0] < 0:
        tw.step(np.zeros((1, 2, 2)))
        ticks += 1
    assert ticks == 1 + int(0.120 / spec.period)          # 120 ms = 2 ticks, +1 for the next tick
    age, held = tw.neighbour_ages()
    assert held[0, 1, 0] and not held[0, 0, 0]
    age = age[0, 1, 0]
    assert spec.period * 2 <= age <= spec.period * 3


def _observe_reference(tw, k):
    """The bench's observation in numpy array ops: the compiled kernel's reference."""
    E, N = tw.E, tw.N
    age, held = tw.neighbour_ages()
    rel = tw.nb_pos - tw.fix[:, :, None, :]
    d2 = np.where(held, (rel * rel).sum(-1), np.inf)
    idx = np.argsort(d2, axis=-1, kind="stable")[..., :k]
    ok = np.take_along_axis(held, idx, axis=2)[..., None]
    nbr = np.concatenate([np.take_along_axis(rel, idx[..., None], axis=2),
                          np.take_along_axis(tw.nb_vel, idx[..., None], axis=2),
                          np.take_along_axis(age, idx, axis=2)[..., None]], axis=-1)
    obs = np.concatenate([tw.fix, tw.fix_v, tw.scan_out,
                          np.where(ok, nbr, 0.0).reshape(E, N, -1)], axis=-1).astype(np.float32)
    obs[~tw.alive] = 0.0
    return obs


def test_bench_observation_kernel_equals_its_array_form():
    """`python -m learn bench` builds its observation in a compiled kernel; on a twin whose
    neighbour tables are partly filled (short radio range, losses, two dead agents) it is the
    array form's, bit for bit: nearest heard first, ties to the lower id, empty slots 0."""
    from learn.bench import observe
    sc = Scenario.load(SCENARIO)
    spec = TwinSpec.from_scenario(sc, n_agents=8, radio=RadioConfig(range=4.0, base_loss=0.3))
    tw = Twin(spec, 6, seed=3)
    tw.reset()
    rng = np.random.default_rng(0)
    for t in range(40):
        tw.step(rng.uniform(-1, 1, (6, 8, 2)))
        if t == 20:
            tw.alive[1, 2] = tw.alive[4, 0] = False
    held = (tw.nb_tick >= 0).sum(-1)
    assert held.min() < 5 < held.max()            # some tables fewer than k, some more
    for k in (3, 5, 7):
        np.testing.assert_array_equal(observe(tw, k), _observe_reference(tw, k))
