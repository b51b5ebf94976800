"""Rollout workers: processes beside the learner, each with its own twin envs.

The seed's "trained across parallel simulators": p workers, each stepping ``n_envs / p``
twin envs, sample actions with the numpy actor (``agent.policy.Actor``: the same inference
code the agent processes fly, never torch) from the weights the learner sends each
iteration, and send back the rollout. Phi = p * f frames/s while sampling; the learner's
update is serial. ``workers = 0`` samples in the learner's own process.

This module imports neither numba nor torch at the top, so a spawned worker sets its thread
count before the twin's kernels load.
"""

from __future__ import annotations

import multiprocessing as mp
import os

import numpy as np


class Sampler:
    """One set of twin envs and the loop that fills a rollout."""

    def __init__(self, cfg: dict, n_envs: int, seed: int):
        from learn.dr import TRAIN
        from learn.env import BatchEnv
        from learn.twin import TwinSpec
        self.spec = TwinSpec.from_scenario(cfg["scenario"], n_agents=cfg["n_agents"],
                                           horizon=cfg["horizon"])
        self.env = BatchEnv(self.spec, n_envs, seed=seed, dr=TRAIN if cfg["dr"] else None,
                            gamma=cfg["gamma"])
        self.rng = np.random.default_rng(seed + 7919)
        self.n_steps = cfg["n_steps"]
        self.obs = self.env.reset(stagger=True)

    def collect(self, arrays: dict, teacher: float = 0.0) -> dict:
        """One rollout with the actor in ``arrays`` (Gaussian around its mean); with
        ``teacher`` > 0 the greedy rule of ``learn.teacher`` acts instead (noise std
        ``teacher``) and ``actions`` holds its noise-free choice (imitation targets)."""
        from agent.policy import Actor
        from agent.policy_obs import OBS_DIM
        from learn.teacher import teacher_action
        actor = Actor(arrays, {"obs_dim": OBS_DIM})
        std = np.exp(arrays["log_std"])
        env, T = self.env, self.n_steps
        E, N = env.E, env.N
        out = {"obs": np.zeros((T, E, N, OBS_DIM), np.float32),
               "actions": np.zeros((T, E, N, 2), np.float32),
               "logp": np.zeros((T, E, N), np.float32),
               "rewards": np.zeros((T, E, N), np.float32),
               "dones": np.zeros((T, E), np.bool_),
               "alive": np.zeros((T, E, N), np.bool_),
               "critic": np.zeros((T + 1, E, N, env.state_dim), np.float32)}
        n_fin = len(env.twin.finished)
        for t in range(T):
            o = self.obs
            eps = self.rng.standard_normal((E, N, 2))
            if teacher > 0:
                mu = teacher_action(o, self.spec.arena, self.spec.radio.range)
                a, logp = mu + teacher * eps, np.zeros((E, N))
                out["actions"][t] = mu
            else:
                mu = actor.mean(o.reshape(-1, OBS_DIM)).reshape(E, N, 2)
                a = mu + std * eps
                logp = (-0.5 * eps ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)
                out["actions"][t] = a
            out["obs"][t] = o
            out["logp"][t] = logp
            out["alive"][t] = env.twin.alive
            out["critic"][t] = env.critic_input()
            self.obs, r, done, _ = env.step(a)
            out["rewards"][t] = r
            out["dones"][t] = done
        out["critic"][T] = env.critic_input()
        out["episodes"] = [{k: v for k, v in e.items() if k != "params"}
                           for e in env.twin.finished[n_fin:] if not e["partial"]]
        del env.twin.finished[:-1000]
        return out


def _worker(conn, cfg: dict, n_envs: int, seed: int, threads: int) -> None:
    # one thread per worker: numba's parallel launch costs ~1 ms per kernel at the batch
    # sizes training uses (measured: 8x slower rollouts with 2 threads than with 1), and
    # BLAS threads beside it oversubscribe the cores
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        os.nice(int(cfg.get("nice", 0)))
    except OSError:
        pass
    s = Sampler(cfg, n_envs, seed)
    conn.send(("ready", s.env.state_dim))
    while True:
        msg = conn.recv()
        if msg is None:
            break
        conn.send(s.collect(*msg))
    conn.close()


class Samplers:
    """``workers`` sampler processes (or one in-process sampler for 0) behind one
    ``collect(weights)`` that returns their rollouts concatenated along the env axis."""

    def __init__(self, args):
        from learn.twin import TwinSpec
        cfg = {"scenario": args.scenario, "n_agents": args.n_agents, "horizon": args.horizon,
               "dr": args.dr, "gamma": args.gamma, "n_steps": args.n_steps}
        self.spec = TwinSpec.from_scenario(args.scenario, n_agents=args.n_agents,
                                           horizon=args.horizon)
        p = args.workers
        self.local = None
        self.conns = []
        self.procs = []
        if p <= 0:
            import numba
            numba.set_num_threads(1)
            self.local = Sampler(cfg, args.n_envs, args.seed)
            self.state_dim = self.local.env.state_dim
            return
        if args.n_envs % p:
            raise SystemExit(f"--n-envs {args.n_envs} must split evenly over {p} workers")
        ctx = mp.get_context("spawn")
        threads = 1
        for w in range(p):
            a, b = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(b, cfg, args.n_envs // p,
                                                     args.seed * 1000 + w, threads), daemon=True)
            proc.start()
            self.conns.append(a)
            self.procs.append(proc)
        dims = [c.recv()[1] for c in self.conns]
        self.state_dim = dims[0]

    def collect(self, arrays: dict, teacher: float = 0.0) -> dict:
        if self.local is not None:
            return self.local.collect(arrays, teacher)
        for c in self.conns:
            c.send((arrays, teacher))
        parts = [c.recv() for c in self.conns]
        out = {}
        for k in parts[0]:
            if k == "episodes":
                out[k] = [e for p in parts for e in p[k]]
            else:
                out[k] = np.concatenate([p[k] for p in parts], axis=1)
        return out

    def close(self) -> None:
        for c in self.conns:
            try:
                c.send(None)
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
