"""The service task as environments: a batched interface for the trainer and a PettingZoo
``ParallelEnv`` (one env of the twin) for everything that speaks PettingZoo.

Reward per agent (a team part and an individual part, the critic sees the global state):
``TEAM`` per task the team serviced this tick (truth judge) + ``OWN`` per task this agent
serviced + the potential-based shaping ``SHAPE * (gamma * psi' - psi)`` with psi = -(distance
to the nearest task it believes open, capped at 5 m) / 5 m (policy-invariant: discovering a
task raises psi, servicing one drops it to the next) + ``CELL`` per coverage cell it entered
that it knew unvisited, - ``HIT`` per contact event it was in (agent-agent or agent-obstacle,
counted as the judge counts them).
"""

from __future__ import annotations

import functools

import numpy as np

from agent.policy import action_to_velocity
from agent.policy_obs import OBS_DIM, SELF_DIM
from learn.twin import Twin, TwinSpec

DECIDE_EVERY = 4      # control ticks per decision (agent/policy.py holds the command between)
TEAM = 0.5
OWN = 1.0
SHAPE = 0.5
CELL = 0.05
HIT = 0.5


class BatchEnv:
    """E twin envs with rewards, alive masks and the critic's global state, as arrays.

    ``reset() -> obs (E, N, D)``; ``step(actions (E, N, 2) in [-1, 1]) -> obs, reward (E, N),
    done (E,), info``. The critic input per agent is ``critic_input()``: the env's global
    state with the agent's own observation features (agent-specific global state)."""

    def __init__(self, spec: TwinSpec, n_envs: int, seed: int = 0, dr=None, params=None,
                 gamma: float = 0.99, repeat: int = DECIDE_EVERY):
        self.spec = spec
        self.repeat = repeat
        self.twin = Twin(spec, n_envs, seed=seed, dr=dr, params=params)
        self.E, self.N = n_envs, spec.n_agents
        self.gamma = gamma
        self.obs_dim = OBS_DIM
        self.state_dim = Twin.state_dim(spec) + SELF_DIM

    def reset(self, stagger: bool = False) -> np.ndarray:
        self.twin.reset()
        if stagger:
            self.twin.stagger()
        self._psi = self.twin.own_potential()
        self._obs = self.twin.observe()
        return self._obs

    def step(self, actions: np.ndarray):
        """One decision: the command held for ``repeat`` control ticks (the agent does the
        same). Rewards are summed over the ticks; an env whose episode ends on one of them
        is done (and reset), the rest of its ticks are not counted."""
        tw = self.twin
        cmd = action_to_velocity(actions, self.spec.speed)
        r = np.zeros((self.E, self.N))
        done = np.zeros(self.E, dtype=bool)
        hits = {"hits_aa": np.zeros(self.E, np.int64), "hits_ao": np.zeros(self.E, np.int64),
                "all_serviced": np.zeros(self.E, bool)}
        g = self.gamma ** (1.0 / self.repeat)          # per-tick discount inside a decision
        for j in range(self.repeat):
            live = ~done[:, None] & tw.alive
            out = tw.step(cmd)
            psi = tw.own_potential()
            d = out["done"][:, None]
            # episodes that end are reset: their shaping ends on the terminal psi = 0
            psi_end = np.where(d, 0.0, psi)
            rj = (TEAM * out["serviced"][:, None] + OWN * out["serviced_by"]
                  + SHAPE * (g * psi_end - self._psi)
                  + CELL * (out["new_cell"] & ~d) - HIT * out["hits_agent"])
            r += np.where(live, rj, 0.0) * g ** j
            for k in ("hits_aa", "hits_ao"):
                hits[k] += np.where(done, 0, out[k])
            hits["all_serviced"] |= out["all_serviced"] & ~done
            done |= out["done"]
            self._psi = psi
        self._obs = tw.observe()
        return self._obs, r.astype(np.float32), done, hits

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
        # one step = one decision (DECIDE_EVERY control ticks)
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
            rew[a] = float(r[0, i])
            term[a] = term_all or not alive[i]
            trn[a] = trunc
            info[a] = {}
        self.agents = [a for a in self.agents if not (term[a] or trn[a])]
        return obs_d, rew, term, trn, info

    def state(self):
        return self._env.twin.state()[0]

    def close(self):
        self._env = None
