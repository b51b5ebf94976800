"""The dispatch mission as a PettingZoo ``ParallelEnv``: ``learn.env.parallel_env(**kwargs)``.

One env of the dispatch twin (``learn/dispatch_twin.py``); one step = one decision period.
Agents ``agent_0 .. agent_{N-1}``; each observes ``{"observation": Box(OBS_DIM),
"action_mask": MultiBinary(N_ACTIONS)}`` (PettingZoo's convention for masked actions: a
candidate slot with no task behind it is invalid) and acts in ``Discrete(N_ACTIONS)``: one
of ``K_TASKS`` known tasks, ``K_CELLS`` patrol blocks, or hold (``agent/macro.py``). The
reward is the team's: tasks serviced before their deadline in the period. An agent that dies
(domain randomization's ``die_p``) is terminated and leaves ``agents``; the episode is
truncated at the horizon. An agent that is servicing a task keeps its choice (its action is
ignored; ``infos[a]["acting"]`` says so). ``state()`` is the centralized critic's global
state (every agent's view; the first agent's row).
"""

from __future__ import annotations

import functools

import numpy as np

from agent import macro

try:
    import gymnasium
    from pettingzoo import ParallelEnv
except ImportError:        # the extra is not installed: the trainer does not need these
    ParallelEnv = object
    gymnasium = None


class DispatchParallelEnv(ParallelEnv):
    metadata = {"name": "swarm_dispatch_v0", "render_modes": []}

    def __init__(self, scenario: str = "learn/scenarios/dispatch.toml", n_agents: int = 12,
                 dr=None, seed: int = 0, horizon: float | None = None):
        self.scenario, self.n, self.dr, self.horizon = scenario, n_agents, dr, horizon
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self._seed = seed
        self._tw = None
        self._inp = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return gymnasium.spaces.Dict({
            "observation": gymnasium.spaces.Box(-np.inf, np.inf, (macro.OBS_DIM,), np.float32),
            "action_mask": gymnasium.spaces.MultiBinary(macro.N_ACTIONS)})

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return gymnasium.spaces.Discrete(macro.N_ACTIONS)

    @property
    def state_space(self):
        return gymnasium.spaces.Box(-np.inf, np.inf, (self._twin().state_dim,), np.float32)

    def _twin(self):
        if self._tw is None:
            from learn.dispatch_twin import DispatchTwin
            self._tw = DispatchTwin(self.scenario, 1, self.n, seed=self._seed, dr=self.dr,
                                    horizon=self.horizon)
        return self._tw

    def _obs(self) -> dict:
        self._inp = self._twin().decide_inputs()
        return {a: {"observation": self._inp.obs[i], "action_mask":
                    self._inp.mask[i].astype(np.int8)}
                for i, a in enumerate(self.possible_agents) if a in self.agents}

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seed = int(seed)
            self._tw = None
        tw = self._twin()
        tw.reset()
        if seed is not None:
            tw.set_seed(0, int(seed))           # the world run of this seed
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {"acting": True} for a in self.agents}

    def step(self, actions):
        tw = self._twin()
        acting = tw.acting()[0]
        a = np.full(self.n, macro.HOLD, dtype=np.int64)
        for name, u in actions.items():
            a[self.possible_agents.index(name)] = int(u)
        res = tw.step(self._inp, a[None])
        ended = bool(res["done"][0])
        alive = tw.alive[0] if not ended else np.ones(self.n, dtype=bool)
        rew = float(res["reward"][0])
        term = {n: not alive[i] for i, n in enumerate(self.possible_agents) if n in self.agents}
        trunc = {n: ended for n in term}
        infos = {n: {"acting": bool(acting[i]),
                     **({"episode": res["episodes"][0]} if ended and res["episodes"] else {})}
                 for i, n in enumerate(self.possible_agents) if n in term}
        rewards = {n: rew for n in term}
        obs = self._obs()                 # every agent that acted this step gets its last one
        self.agents = [n for n in self.agents if not (term[n] or trunc[n])]
        return obs, rewards, term, trunc, infos

    def state(self):
        tw = self._twin()
        return tw.state(self._inp.obs.reshape(1, self.n, -1))[0, 0]

    def close(self):
        self._tw = None


def parallel_env(**kwargs) -> DispatchParallelEnv:
    """PettingZoo's factory convention: ``parallel_env(scenario=..., n_agents=..., dr=...,
    seed=...)``."""
    return DispatchParallelEnv(**kwargs)
