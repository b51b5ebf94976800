"""The twin as environments: PettingZoo's parallel API test, the batched interface."""

import numpy as np
import pytest

from tests.conftest import need

need("pettingzoo")
need("numba")

from learn.dr import HELD_OUT, TRAIN, setting  # noqa: E402
from learn.env import BatchEnv, ServiceParallelEnv  # noqa: E402
from learn.twin import Twin, TwinSpec  # noqa: E402


def test_parallel_api():
    from pettingzoo.test import parallel_api_test
    env = ServiceParallelEnv(horizon=4.0)
    parallel_api_test(env, num_cycles=100)


def test_parallel_env_dead_agents_leave():
    from learn.dr import Ranges
    env = ServiceParallelEnv(horizon=6.0, dr=Ranges({"die_p": (1.0, 1.0)}))
    obs, _ = env.reset(seed=4)
    assert len(obs) == 12
    seen_die = False
    while env.agents:
        n = len(env.agents)
        _, _, term, trunc, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
        if any(term.values()) and len(env.agents) < n and not all(trunc.values()):
            seen_die = True
    assert seen_die
    assert env.state().shape == env.state_space.shape


def test_batch_env_shapes_rewards_and_masks():
    spec = TwinSpec.from_scenario("learn/scenarios/service.toml", horizon=3.0)
    env = BatchEnv(spec, 4, seed=0, dr=TRAIN)
    obs = env.reset()
    assert obs.shape == (4, 12, env.obs_dim)
    assert env.critic_input().shape == (4, 12, env.state_dim)
    dones = 0
    for _ in range(20):
        obs, r, d, _ = env.step(np.random.default_rng(0).uniform(-1, 1, (4, 12, 2)))
        assert r.shape == (4, 12) and np.isfinite(r).all()
        dones += d.sum()
    assert dones == 4                                   # 3 s = 15 decisions: one episode each
    assert len(env.twin.finished) == 4


def test_domain_randomization_draws_in_range_and_held_out_is_outside():
    spec = TwinSpec.from_scenario("learn/scenarios/service.toml")
    rows = TRAIN.sample(np.random.default_rng(0), 2000, spec)
    from learn.twin import P
    for k, (lo, hi) in TRAIN.ranges.items():
        base = setting(spec)[P[k]]
        v = rows[:, P[k]] / base if k in ("mass", "drag", "tau", "radio_range") else rows[:, P[k]]
        assert lo - 1e-9 <= v.min() and v.max() <= hi + 1e-9
    # every held-out pseudo-reality but the nominal one leaves the training box somewhere
    for name, kw in HELD_OUT.items():
        if name in ("nominal", "everything"):
            continue
        outside = [k for k, val in kw.items() if not TRAIN.ranges[k][0] <= val <= TRAIN.ranges[k][1]]
        assert outside, name
    tw = Twin(spec, 2, seed=1, params=setting(spec, **HELD_OUT["bad_radio"]))
    tw.reset()
    assert tw.prm[0, P["radio_range"]] == pytest.approx(0.7 * spec.radio.range)
