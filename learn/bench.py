"""``python -m learn bench``: the twin's throughput against VMAS at equal work, and the
dispatch twin's decisions per second; medians of repeats run back to back.

Equal work: 12 agents in an arena with obstacles, each with range rays, stepped with
observations built. The twin (``learn/twin.py``: 5 physics steps with contacts per control
period, 8 world-frame rays against walls, polygons and the other discs, the radio's links
with loss and delay, the task sensor and judge) on the service mission's arena (4
obstacles), with an observation built every ``obs_every`` control periods (1: every one, as
VMAS builds one every step) by ``observe`` below from the twin's state: per agent its own
GPS fix and velocity estimate (4), its 8 rays (8) and, for its ``K_NBR`` = 6 nearest
teammates in its neighbour table (nearest by the heard position; empty slots zero), their
positions relative to its fix, their heard velocities and the heartbeats' ages (6 x 5):
42 floats, in m, m/s and s, unnormalized. VMAS ``flocking`` with 12 agents, 4 obstacles, 8
lidar rays (its observation, built every step: own position and velocity, the offset to
the flock's target, the 8 rays), zero actions, on the CPU. Figures per agent-step and per
simulated second (a twin control period is 0.05 s of simulated time; a VMAS step 0.1 s).
The dispatch twin (``learn/dispatch_twin.py``) is reported in agent-decisions/s (one
decision = 0.5 s of flight) with the teacher choosing, as training samples it.

Each figure is the median of ``repeats`` runs of ``seconds`` each; the twin and VMAS repeats
alternate so that load on the machine hits both alike; every repeat is reported.
"""

from __future__ import annotations

import functools
import os
import time

import numba as nb
import numpy as np

SERVICE = "learn/scenarios/service.toml"
DISPATCH = "learn/scenarios/dispatch.toml"


K_NBR = 6             # neighbour slots of the bench's observation


def observe(tw, k: int = K_NBR) -> np.ndarray:
    """(E, N, 4 + rays + 5 k) float32: each agent's fix and velocity estimate, its rays, and
    its ``k`` nearest heard teammates' relative positions, velocities and message ages (the
    neighbour table as ``Twin`` keeps it and ``Twin.neighbour_ages`` reads it; nearest first,
    ties to the lower id); dead agents' rows are zero. Built by a compiled kernel, as VMAS
    builds its observation in compiled tensor ops."""
    k = min(k, tw.N - 1)
    out = np.empty((tw.E, tw.N, 4 + tw.scan_out.shape[2] + 5 * k), dtype=np.float32)
    _observe_kernel()(tw.fix, tw.fix_v, tw.scan_out, tw.nb_pos, tw.nb_vel, tw.nb_tick, tw.alive,
                      tw.kg, tw.phase, tw.spec.period, k, out)
    return out


def _observe_envs(fix, fix_v, scan, nb_pos, nb_vel, nb_tick, alive, kg, phase, period, k, out):
    E, N, R = scan.shape[0], scan.shape[1], scan.shape[2]
    for e in nb.prange(E):
        near = np.empty(k, dtype=np.int64)          # the k nearest held so far, nearest first
        dist = np.empty(k)
        for j in range(N):
            for q in range(out.shape[2]):
                out[e, j, q] = 0.0
            if not alive[e, j]:
                continue
            fx, fy = fix[e, j, 0], fix[e, j, 1]
            out[e, j, 0], out[e, j, 1] = fx, fy
            out[e, j, 2], out[e, j, 3] = fix_v[e, j, 0], fix_v[e, j, 1]
            for r in range(R):
                out[e, j, 4 + r] = scan[e, j, r]
            n = 0
            for i in range(N):
                if nb_tick[e, j, i] < 0:                # not held: never a neighbour
                    continue
                rx, ry = nb_pos[e, j, i, 0] - fx, nb_pos[e, j, i, 1] - fy
                d2 = rx * rx + ry * ry
                if n == k and not d2 < dist[k - 1]:
                    continue
                p = n if n < k else k - 1               # insert after every nearer-or-equal
                while p > 0 and dist[p - 1] > d2:
                    near[p], dist[p] = near[p - 1], dist[p - 1]
                    p -= 1
                near[p], dist[p] = i, d2
                n = min(n + 1, k)
            for s in range(n):
                best = near[s]
                q = 4 + R + 5 * s
                out[e, j, q] = nb_pos[e, j, best, 0] - fx
                out[e, j, q + 1] = nb_pos[e, j, best, 1] - fy
                out[e, j, q + 2] = nb_vel[e, j, best, 0]
                out[e, j, q + 3] = nb_vel[e, j, best, 1]
                out[e, j, q + 4] = max(((kg - nb_tick[e, j, best]) - phase[e, best]) * period,
                                       0.0)


@functools.cache
def _observe_kernel():
    """``_observe_envs`` compiled (numba, parallel over envs), on first use."""
    from learn.jit import kernel
    return kernel(parallel=True)(_observe_envs)


def bench_twin(n_envs: int, seconds: float, n_agents: int = 12, obs_every: int = 1) -> dict:
    from learn.twin import Twin, TwinSpec
    spec = TwinSpec.from_scenario(SERVICE, n_agents=n_agents)
    tw = Twin(spec, n_envs, seed=0)
    tw.reset()
    cmd = np.random.default_rng(0).uniform(-1, 1, (n_envs, n_agents, 2))
    tw.step(cmd)
    if obs_every:
        observe(tw)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        tw.step(cmd)
        if obs_every and steps % obs_every == 0:
            observe(tw)
        steps += 1
    dt = time.perf_counter() - t0
    sps = n_envs * n_agents * steps / dt
    return {"envs": n_envs, "agent_steps_per_s": round(sps),
            "sim_s_per_s": round(n_envs * steps * spec.period / dt, 1)}


def bench_vmas(n_envs: int, seconds: float, n_agents: int = 12) -> dict:
    import torch
    import vmas
    env = vmas.make_env("flocking", num_envs=n_envs, device="cpu", continuous_actions=True,
                        n_agents=n_agents, n_obstacles=4, n_lidar_rays=8, seed=0)
    env.reset()
    acts = [torch.zeros(n_envs, 2) for _ in range(n_agents)]
    env.step(acts)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.step(acts)
        steps += 1
    dt = time.perf_counter() - t0
    return {"envs": n_envs, "agent_steps_per_s": round(n_envs * n_agents * steps / dt),
            "sim_s_per_s": round(n_envs * steps * 0.1 / dt, 1),
            "torch_threads": torch.get_num_threads()}


def bench_dispatch(n_envs: int, seconds: float, n_agents: int = 12) -> dict:
    from agent import macro
    from learn.dispatch_twin import DispatchTwin
    tw = DispatchTwin(DISPATCH, n_envs, n_agents, seed=0)
    tw.reset()
    inp = tw.decide_inputs()
    tw.step(inp, macro.teacher(inp).reshape(tw.E, tw.N))
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        inp = tw.decide_inputs()
        tw.step(inp, macro.teacher(inp).reshape(tw.E, tw.N))
        steps += 1
    dt = time.perf_counter() - t0
    return {"envs": n_envs, "decisions_per_s": round(n_envs * n_agents * steps / dt),
            "agent_steps_per_s": round(n_envs * n_agents * steps * tw.decide_every / dt),
            "sim_s_per_s": round(n_envs * steps * tw.decide_every * tw.spec.period / dt, 1)}


def median_of(runs: list[dict], key: str) -> float:
    return float(np.median([r[key] for r in runs]))


def run_bench(envs=(1024,), seconds: float = 3.0, repeats: int = 5, vmas: bool = True,
              dispatch_envs=(64,)) -> dict:
    import numba
    out = {"cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(),
           "repeats": repeats, "seconds": seconds, "rows": []}
    try:
        out["load_avg_before"] = os.getloadavg()
    except OSError:
        pass
    for n in envs:
        twin, vm = [], []
        for _ in range(repeats):
            twin.append(bench_twin(n, seconds))
            if vmas:
                vm.append(bench_vmas(n, seconds))
        row = {"envs": n, "twin": twin, "twin_median": median_of(twin, "agent_steps_per_s"),
               "twin_sim_s_median": median_of(twin, "sim_s_per_s")}
        if vm:
            row.update(vmas=vm, vmas_median=median_of(vm, "agent_steps_per_s"),
                       vmas_sim_s_median=median_of(vm, "sim_s_per_s"),
                       ratio_agent_steps=round(row["twin_median"] / median_of(
                           vm, "agent_steps_per_s"), 2),
                       ratio_sim_s=round(row["twin_sim_s_median"] / median_of(
                           vm, "sim_s_per_s"), 2))
        out["rows"].append(row)
    out["dispatch"] = []
    for n in dispatch_envs:
        runs = [bench_dispatch(n, seconds) for _ in range(repeats)]
        out["dispatch"].append({"envs": n, "runs": runs,
                                "decisions_median": median_of(runs, "decisions_per_s"),
                                "agent_steps_median": median_of(runs, "agent_steps_per_s")})
    try:
        out["load_avg_after"] = os.getloadavg()
    except OSError:
        pass
    return out
