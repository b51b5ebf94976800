"""The dispatch mission as a PettingZoo ParallelEnv (learn/dispatch_env.py): PettingZoo's own
conformance test, masked actions, the team reward, episodes scored as the world scores them."""

from __future__ import annotations

import numpy as np

from tests.conftest import need

need("pettingzoo")
need("numba")

from agent import macro  # noqa: E402
from learn.dispatch_env import parallel_env  # noqa: E402


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test
    env = parallel_env(n_agents=4, seed=2, horizon=12.0)
    parallel_api_test(env, num_cycles=30)


def test_masked_actions_team_reward_and_the_episode_score():
    env = parallel_env(n_agents=12, seed=7, horizon=30.0)
    obs, infos = env.reset(seed=11)
    assert set(obs) == set(env.possible_agents)
    rng = np.random.default_rng(0)
    total, steps = 0.0, 0
    while env.agents:
        acts = {}
        for a, o in obs.items():
            valid = np.flatnonzero(o["action_mask"])
            assert o["action_mask"][macro.HOLD] == 1 and len(valid) >= 1
            acts[a] = int(rng.choice(valid))
        obs, rew, term, trunc, infos = env.step(acts)
        vals = set(rew.values())
        assert len(vals) == 1                      # one team reward
        total += vals.pop()
        steps += 1
    assert steps == 60                             # 30 s of 0.5 s decisions
    ep = next(i["episode"] for i in infos.values() if "episode" in i)
    assert ep["seed"] == 11 and ep["serviced_in_time"] == total
    assert ep["arrived"] >= ep["serviced_in_time"]
    assert env.state().shape == env.state_space.shape
