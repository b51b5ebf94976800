"""The dispatch mission as a PettingZoo ParallelEnv (learn/env.py): PettingZoo's own
conformance test, masked actions, the team reward, episodes scored as the world scores them,
dead agents leaving; and domain randomization's draws (learn/dr.py)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import need

need("pettingzoo")
need("numba")

from agent import macro  # noqa: E402
from learn.dr import HELD_OUT, TRAIN, Ranges, setting  # noqa: E402
from learn.env import parallel_env  # noqa: E402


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


def test_dead_agents_are_terminated_and_leave():
    env = parallel_env(n_agents=6, seed=4, horizon=20.0, dr=Ranges({"die_p": (1.0, 1.0)}))
    obs, _ = env.reset()                         # no seed: the env's own draws, deaths too
    assert len(obs) == 6
    left = False
    while env.agents:
        n = len(env.agents)
        _, _, term, trunc, _ = env.step({a: macro.HOLD for a in env.agents})
        if any(term.values()) and len(env.agents) < n and not all(trunc.values()):
            left = True
            assert all(a not in env.agents for a, t in term.items() if t)
    assert left
    assert env.state().shape == env.state_space.shape


def test_domain_randomization_draws_in_range_and_held_out_is_outside():
    from learn.twin import P, Twin, TwinSpec
    spec = TwinSpec.from_scenario("learn/scenarios/service.toml")
    rows = TRAIN.sample(np.random.default_rng(0), 2000, spec)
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
