"""Twin throughput, and VMAS navigation beside it in the same run (``python -m learn bench``).

Agent-steps/s = envs x agents x control steps per second of wall time. The twin figure is the
full world tick (5 physics steps with contacts, 8 scan rays against walls, polygons and the
other discs, radio masks with loss/delay, task sensor, beliefs, truth judge); ``with_obs``
adds the observation builder (numpy) every ``DECIDE_EVERY`` ticks, as training runs it.
VMAS navigation (12 agents, LIDAR on, zero actions, CPU, torch threads as set) is stepped the
same number of seconds right after.
"""

from __future__ import annotations

import time

import numpy as np


def bench_twin(n_envs: int, seconds: float, n_agents: int = 12, obs_every: int = 0) -> dict:
    from learn.twin import Twin, TwinSpec
    spec = TwinSpec.from_scenario("learn/scenarios/service.toml", n_agents=n_agents)
    tw = Twin(spec, n_envs, seed=0)
    tw.reset()
    cmd = np.random.default_rng(0).uniform(-1, 1, (n_envs, n_agents, 2))
    tw.step(cmd)
    if obs_every:
        tw.observe()
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        tw.step(cmd)
        if obs_every and steps % obs_every == 0:
            tw.observe()
        steps += 1
    dt = time.perf_counter() - t0
    return {"envs": n_envs, "agents": n_agents, "steps": steps,
            "agent_steps_per_s": round(n_envs * n_agents * steps / dt),
            "with_obs_every": obs_every}


def bench_vmas(n_envs: int, seconds: float, n_agents: int = 12) -> dict:
    import torch
    import vmas
    env = vmas.make_env("navigation", num_envs=n_envs, device="cpu", continuous_actions=True,
                        n_agents=n_agents, seed=0)
    env.reset()
    acts = [torch.zeros(n_envs, 2) for _ in range(n_agents)]
    env.step(acts)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.step(acts)
        steps += 1
    dt = time.perf_counter() - t0
    return {"envs": n_envs, "agents": n_agents, "steps": steps,
            "agent_steps_per_s": round(n_envs * n_agents * steps / dt),
            "torch_threads": torch.get_num_threads()}


def run_bench(envs=(1024, 4096), seconds: float = 3.0, vmas: bool = True) -> dict:
    import os
    import numba
    out = {"cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(), "twin": [],
           "twin_with_obs": [], "vmas": []}
    for e in envs:
        out["twin"].append(bench_twin(e, seconds))
    for e in envs:
        out["twin_with_obs"].append(bench_twin(e, seconds, obs_every=4))
    if vmas:
        try:
            for e in envs:
                out["vmas"].append(bench_vmas(e, seconds))
        except ImportError as ex:
            out["vmas_error"] = repr(ex)
    best_t = max(r["agent_steps_per_s"] for r in out["twin"])
    out["twin_best"] = best_t
    if out["vmas"]:
        best_v = max(r["agent_steps_per_s"] for r in out["vmas"])
        out["vmas_best"] = best_v
        out["twin_over_vmas"] = round(best_t / best_v, 2)
    return out
