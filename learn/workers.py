"""Rollout workers: the dispatch twin's envs beside the learner, as local processes or as Ray
actors; the same sampler code either way.

The seed's "trained across parallel simulators": p workers, each stepping ``n_envs / p`` twin
envs, choose actions with the numpy actor (``agent.dispatch.MacroActor``: the same inference
code the agent processes fly, never torch) from the weights the learner sends each
iteration, and send back the rollout. Phi = p * f decisions/s while sampling; the learner's
update is serial. ``workers = 0`` samples in the learner's own process.

``--backend ray [--ray-address ADDR]`` runs the samplers as Ray actors (``ray`` is an extra:
``pip install 'ray'``), on a local Ray or on a cluster, with the weights broadcast once per
iteration through the object store; only this module imports ray. On this project's 2-core
machine a second worker adds contention, not throughput: the backend is there for users with
more machines.

This module imports neither numba nor torch at the top, so a spawned worker sets its thread
count before the twin's kernels load.
"""

from __future__ import annotations

import multiprocessing as mp
import os

import numpy as np

MODES = ("policy", "dagger", "greedy")


def _softmax_sample(logits: np.ndarray, mask: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """Sample from the masked categorical (invalid actions never), with log-probabilities."""
    z = np.where(mask, logits, -1e9)
    z = z - z.max(-1, keepdims=True)
    p = np.exp(z) * mask
    p /= p.sum(-1, keepdims=True)
    u = rng.random(p.shape[:-1] + (1,))
    a = (p.cumsum(-1) < u).sum(-1)
    a = np.minimum(a, p.shape[-1] - 1)
    a = np.where(np.take_along_axis(mask, a[..., None], -1)[..., 0], a,
                 np.argmax(np.where(mask, p, -1.0), -1))
    logp = np.log(np.take_along_axis(p, a[..., None], -1)[..., 0] + 1e-12)
    return a, logp


class Sampler:
    """One set of dispatch twin envs and the loop that fills a rollout of ``n_steps``
    decisions."""

    def __init__(self, cfg: dict, n_envs: int, seed: int):
        from learn.dispatch_twin import DispatchTwin
        from learn.dr import TRAIN
        dr = TRAIN if cfg["dr"] else None
        mix, share = split_mix(cfg.get("mix", ""))
        n_mix = int(round(n_envs * share)) if mix else 0
        self.tws = [DispatchTwin(cfg["scenario"], n_envs - n_mix, cfg["n_agents"], seed=seed,
                                 dr=dr)]
        if n_mix:
            # the second mission's envs see the first one's scales: the actor exported
            # carries those, and the agent flies it with them on every mission
            self.tws.append(DispatchTwin(mix, n_mix, cfg["n_agents"], seed=seed + 1, dr=dr,
                                         header=scales_header(cfg["scenario"],
                                                              cfg["n_agents"])))
        for tw in self.tws:
            tw.reset()
            tw.stagger()
        self.tw = self.tws[0]
        self.rng = np.random.default_rng(seed + 7919)
        self.n_steps = cfg["n_steps"]
        self.state_dim = self.tw.state_dim

    def collect(self, arrays: dict, mode: str = "policy", beta: float = 0.0) -> dict:
        """One rollout. ``mode``: ``policy`` samples the actor in ``arrays``; ``dagger``
        executes the teacher's choice with probability ``beta`` per agent and decision, the
        actor's otherwise; ``greedy`` the actor's argmax (evaluation). ``teacher`` always
        holds the teacher's choice (the imitation labels). With a second mission its envs
        follow the first one's on the env axis."""
        parts = [self._collect(tw, arrays, mode, beta) for tw in self.tws]
        return parts[0] if len(parts) == 1 else _concat(parts)

    def _collect(self, tw, arrays: dict, mode: str, beta: float) -> dict:
        from agent import macro
        from agent.dispatch import MacroActor
        actor = MacroActor(arrays, {"obs_dim": macro.OBS_DIM, "n_actions": macro.N_ACTIONS})
        T, E, N, D, A = self.n_steps, tw.E, tw.N, macro.OBS_DIM, macro.N_ACTIONS
        out = {"obs": np.zeros((T, E, N, D), np.float32),
               "mask": np.zeros((T, E, N, A), np.bool_),
               "action": np.zeros((T, E, N), np.int64),
               "teacher": np.zeros((T, E, N), np.int64),
               "logp": np.zeros((T, E, N), np.float32),
               "reward": np.zeros((T, E, N), np.float32),
               "done": np.zeros((T, E), np.bool_),
               "alive": np.zeros((T + 1, E, N), np.bool_),
               "acting": np.zeros((T, E, N), np.bool_),
               "state": np.zeros((T + 1, E, N, tw.state_dim), np.float32)}
        eps = []
        inp = tw.decide_inputs()
        for t in range(T):
            obs = inp.obs.reshape(E, N, D)
            mask = inp.mask.reshape(E, N, A)
            teach = macro.teacher(inp).reshape(E, N)
            logits = actor.logits(inp.obs).reshape(E, N, A)
            if mode == "greedy":
                a = np.argmax(np.where(mask, logits, -1e9), -1)
                logp = np.zeros((E, N))
            else:
                a, logp = _softmax_sample(logits, mask, self.rng)
                if mode == "dagger":
                    use = self.rng.random((E, N)) < beta
                    a = np.where(use, teach, a)
            out["obs"][t], out["mask"][t], out["action"][t] = obs, mask, a
            out["teacher"][t], out["logp"][t] = teach, logp
            out["alive"][t] = tw.alive
            out["acting"][t] = tw.acting()
            out["state"][t] = tw.state(obs)
            res = tw.step(inp, a)
            # each agent's own services in time, plus its share of the team's: the team's
            # total is what J counts; the own part says whose choice it was
            out["reward"][t] = res["own"] + res["reward"][:, None] / N
            out["done"][t] = res["done"]
            eps += res["episodes"]
            inp = tw.decide_inputs()
        out["alive"][T] = tw.alive
        out["state"][T] = tw.state(inp.obs.reshape(E, N, D))
        out["episodes"] = eps
        return out


def _worker(conn, cfg: dict, n_envs: int, seed: int) -> None:
    # one thread per worker: numba's parallel launch costs more than it gains at these batch
    # sizes, and BLAS threads beside it oversubscribe the cores
    os.environ["NUMBA_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    s = Sampler(cfg, n_envs, seed)
    conn.send(("ready", s.state_dim))
    while True:
        msg = conn.recv()
        if msg is None:
            break
        conn.send(s.collect(*msg))
    conn.close()


def _concat(parts: list[dict]) -> dict:
    out = {}
    for k in parts[0]:
        if k == "episodes":
            out[k] = [e for p in parts for e in p[k]]
        else:
            out[k] = np.concatenate([p[k] for p in parts], axis=1)
    return out


def cfg_of(args) -> dict:
    return {"scenario": args.scenario, "n_agents": args.n_agents, "dr": args.dr,
            "n_steps": args.n_steps, "mix": getattr(args, "mix", "")}


def split_mix(text: str) -> tuple[str, float]:
    """``--mix SCENARIO[:SHARE]`` -> (scenario, share of the envs, default 0.25); ('', 0)
    for none."""
    if not text:
        return "", 0.0
    path, sep, share = text.rpartition(":")
    if sep and path:
        try:
            return path, float(share)
        except ValueError:
            pass
    return text, 0.25


def scales_header(scenario: str, n_agents: int) -> dict:
    """The observation scales an actor trained on ``scenario`` carries in its header."""
    from learn.dispatch_twin import DispatchTwin
    spec, _ = DispatchTwin.spec_only(scenario, n_agents)
    return {"horizon_s": spec.horizon, "deadline_scale_s": spec.deadline,
            "revisit_s": spec.revisit, "mate_range_m": spec.radio_range,
            "sectors": spec.sectors}


class LocalSamplers:
    """``workers`` sampler processes (or one in-process sampler for 0) behind one
    ``collect`` that returns their rollouts concatenated along the env axis."""

    def __init__(self, args):
        cfg = cfg_of(args)
        p = args.workers
        self.local = None
        self.conns, self.procs = [], []
        if p <= 0:
            import numba
            numba.set_num_threads(1)
            self.local = Sampler(cfg, args.n_envs, args.seed)
            self.state_dim = self.local.state_dim
            return
        ctx = mp.get_context("spawn")
        for w in range(p):
            a, b = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(b, cfg, args.n_envs // p,
                                                     args.seed * 1000 + w), daemon=True)
            proc.start()
            self.conns.append(a)
            self.procs.append(proc)
        self.state_dim = [c.recv()[1] for c in self.conns][0]

    def collect(self, arrays: dict, mode: str = "policy", beta: float = 0.0) -> dict:
        if self.local is not None:
            return self.local.collect(arrays, mode, beta)
        for c in self.conns:
            c.send((arrays, mode, beta))
        return _concat([c.recv() for c in self.conns])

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


class RaySamplers:
    """The same samplers as Ray actors (one CPU each), on a local Ray or the cluster at
    ``args.ray_address``; the weights go out once per iteration through the object store."""

    def __init__(self, args):
        try:
            import ray
        except ImportError:
            raise SystemExit("--backend ray needs ray: pip install 'ray'") from None
        self.ray = ray
        if not ray.is_initialized():
            kw = {"address": args.ray_address} if args.ray_address else {
                "num_cpus": max(1, args.workers), "include_dashboard": False,
                "object_store_memory": 200 * 1024 * 1024}
            ray.init(log_to_driver=False, **kw)
        remote = ray.remote(num_cpus=1)(_RayWorker)
        p = max(1, args.workers)
        cfg = cfg_of(args)
        self.actors = [remote.remote(cfg, args.n_envs // p, args.seed * 1000 + w)
                       for w in range(p)]
        self.state_dim = ray.get([a.state_dim.remote() for a in self.actors])[0]

    def collect(self, arrays: dict, mode: str = "policy", beta: float = 0.0) -> dict:
        ref = self.ray.put(arrays)
        parts = self.ray.get([a.collect.remote(ref, mode, beta) for a in self.actors])
        # Ray hands back read-only arrays: copy what the learner edits
        return _concat([{k: (np.array(v) if isinstance(v, np.ndarray) else v)
                         for k, v in p.items()} for p in parts])

    def close(self) -> None:
        for a in self.actors:
            self.ray.kill(a)


class _RayWorker:
    def __init__(self, cfg: dict, n_envs: int, seed: int):
        os.environ["NUMBA_NUM_THREADS"] = "1"
        self.s = Sampler(cfg, n_envs, seed)

    def state_dim(self) -> int:
        return self.s.state_dim

    def collect(self, arrays: dict, mode: str, beta: float) -> dict:
        return self.s.collect(arrays, mode, beta)


def make_samplers(args):
    """The rollout workers of ``args.backend`` (``local`` or ``ray``)."""
    return RaySamplers(args) if args.backend == "ray" else LocalSamplers(args)
