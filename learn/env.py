"""The service task as environments: a batched interface for the trainer and a PettingZoo
``ParallelEnv`` (one env of the twin) for everything that speaks PettingZoo.

Reward (shared by the team, CTDE): ``TASK`` per task serviced (truth judge), plus the
potential-based shaping ``SHAPE * (gamma * phi' - phi)`` with phi = - mean over unserviced
tasks of the nearest agent's distance (the simple_spread term: policy-invariant), minus
``HIT`` per new contact event (agent-agent or agent-obstacle, as the judge counts them).
"""

from __future__ import annotations

import functools

import numpy as np

from agent.policy import action_to_velocity
from agent.policy_obs import OBS_DIM, SELF_DIM
from learn.twin import Twin, TwinSpec

TASK = 1.0
SHAPE = 1.0
HIT = 0.3


class BatchEnv:
    """E twin envs with rewards, alive masks and the critic's global state, as arrays.

    ``reset() -> obs (E, N, D)``; ``step(actions (E, N, 2) in [-1, 1]) -> obs, reward (E,),
    done (E,), info``. The critic input per agent is ``critic_input()``: the env's global
    state with the agent's own observation features (agent-specific global state)."""

    def __init__(self, spec: TwinSpec, n_envs: int, seed: int = 0, dr=None, params=None,
                 gamma: float = 0.99):
        self.spec = spec
        self.twin = Twin(spec, n_envs, seed=seed, dr=dr, params=params)
        self.E, self.N = n_envs, spec.n_agents
        self.gamma = gamma
        self.obs_dim = OBS_DIM
        self.state_dim = Twin.state_dim(spec) + SELF_DIM

    def reset(self) -> np.ndarray:
        self.twin.reset()
        self._phi = self.twin.potential()
        self._obs = self.twin.observe()
        return self._obs

    def step(self, actions: np.ndarray):
        tw = self.twin
        out = tw.step(action_to_velocity(actions, self.spec.speed))
        phi = tw.potential()
        # episodes that ended were reset: their shaping is against the end state's phi = 0
        phi_end = np.where(out["done"], 0.0, phi)
        r = (TASK * out["serviced"] + SHAPE * (self.gamma * phi_end - self._phi)
             - HIT * (out["hits_aa"] + out["hits_ao"]))
        self._phi = phi
        self._obs = tw.observe()
        return self._obs, r.astype(np.float32), out["done"], out

    def alive(self) -> np.ndarray:
        return self.twin.alive.copy()

    def critic_input(self) -> np.ndarray:
        """(E, N, state_dim): global state + own self features (MAPPO's agent-specific
        global state; dead agents: zero own features plus their id in the state)."""
        s = self.twin.state()
        return np.concatenate([np.broadcast_to(s[:, None], (self.E, self.N, s.shape[1])),
                               self._obs[..., :SELF_DIM]], axis=-1)


try:
    import gymnasium
    from pettingzoo import ParallelEnv
except ImportError:        # the extra is not installed: the trainer does not need these
    ParallelEnv = object
    gymnasium = None


class ServiceParallelEnv(ParallelEnv):
    """PettingZoo ``ParallelEnv`` over one twin env: agents ``agent_0..agent_{N-1}``,
    observations ``Box(OBS_DIM)``, actions ``Box(-1, 1, (2,))`` (velocity / speed). An agent
    that dies mid-episode (domain randomization ``die_p``) is terminated and leaves
    ``agents``; ``state()`` is the global state of the centralized critic."""

    metadata = {"name": "swarm_service_v0", "render_modes": []}

    def __init__(self, scenario: str = "learn/scenarios/service.toml", n_agents: int = 12,
                 horizon: float | None = None, dr=None, seed: int = 0):
        self.spec = TwinSpec.from_scenario(scenario, n_agents=n_agents, horizon=horizon)
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.agents = []
        self._dr = dr
        self._seed = seed
        self._env = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return gymnasium.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)

    @property
    def state_space(self):
        return gymnasium.spaces.Box(-np.inf, np.inf, (Twin.state_dim(self.spec),), np.float32)

    def reset(self, seed=None, options=None):
        if seed is not None or self._env is None:
            self._seed = self._seed if seed is None else seed
            self._env = BatchEnv(self.spec, 1, seed=self._seed, dr=self._dr)
            self._env.twin.auto_reset = False
        obs = self._env.reset()[0]
        self.agents = list(self.possible_agents)
        return ({a: obs[i] for i, a in enumerate(self.possible_agents)},
                {a: {} for a in self.possible_agents})

    def step(self, actions):
        env = self._env
        act = np.zeros((1, env.N, 2), dtype=np.float32)
        for a, u in actions.items():
            act[0, self.possible_agents.index(a)] = np.asarray(u, dtype=np.float32)
        obs, r, done, out = env.step(act)
        alive = env.twin.alive[0]
        trunc = bool(done[0] and not out["all_serviced"][0])
        term_all = bool(out["all_serviced"][0])
        obs_d, rew, term, trn, info = {}, {}, {}, {}, {}
        for a in self.agents:
            i = self.possible_agents.index(a)
            obs_d[a] = obs[0, i]
            rew[a] = float(r[0])
            term[a] = term_all or not alive[i]
            trn[a] = trunc
            info[a] = {}
        self.agents = [a for a in self.agents if not (term[a] or trn[a])]
        return obs_d, rew, term, trn, info

    def state(self):
        return self._env.twin.state()[0]

    def close(self):
        self._env = None
