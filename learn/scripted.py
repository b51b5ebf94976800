"""The scripted swarm in the twin: any agent behaviour of ``agent.modes.MODES`` (the mission:
coverage + CBBA + ORCA) stepped on the twin's physics, sensors and radio.

Why: the evaluation compares controllers in the twin and in the mesh, and asks whether
their ranking survives the crossing; the scripted baseline must be run in both. The
behaviours are pure step functions of a ``View``, so the twin builds each agent's view as the
agent process would: the noisy fix and scan from the twin, the task sensor and the mission
clock as the world's hooks give them, and a ``NeighbourTable`` fed with the heartbeats (with
their ``ext`` payloads: CBBA bids, coverage bitmaps, map tiles) whose delivery the twin's
radio masks decided (same range, loss, delay, age). One env, Python speed (about real time
x 2-5 for 12 mission agents).
"""

from __future__ import annotations

import types

import numpy as np

from learn.twin import MAX_LAG, NEIGHBOUR_TIMEOUT, Twin, TwinSpec


def run_scripted(scenario_path: str, seed: int, starts=None, tasks=None, n_agents: int = 12,
                 mode: str | None = None, row=None) -> dict:
    """One episode of the scripted swarm on the twin (the world run of ``seed``: its starts,
    tasks and radio draws; or the layout given); returns the twin's episode record
    (completion, mean_time, hits ...)."""
    from agent.behaviour import View
    from agent.registry import MODES
    from agent.neighbours import NeighbourTable
    from mesh.params import resolve_mode
    from mesh.rng import stream
    from world.config import Scenario
    sc = Scenario.load(scenario_path)
    spec = TwinSpec.from_scenario(sc, n_agents=n_agents)
    mode = mode or sc.mode
    tw = Twin(spec, 1, seed=seed, params=row, auto_reset=False)
    tw.reset()
    if starts is None:
        tw.set_seed(0, seed)
    else:
        tw.set_layout(0, starts, tasks)
    N, P = n_agents, spec.period
    params = resolve_mode(mode, {"eta": sc.eta, "speed": sc.speed, **sc.params})
    missions = [types.SimpleNamespace(id=i, mode=mode, arena=list(sc.arena), obstacles=[],
                                      goal=None, radius=spec.phys.radius, vmax=sc.speed,
                                      params=dict(params)) for i in range(N)]
    behaviours = [MODES[mode](i, stream(seed, "agent", i, mode)) for i in range(N)]
    rngs = [stream(seed, "agent", i, "decide") for i in range(N)]
    tables = [NeighbourTable(i, NEIGHBOUR_TIMEOUT) for i in range(N)]
    ring: list[list] = [[None] * N for _ in range(MAX_LAG)]
    seq = [0] * N
    for k in range(spec.ticks):
        now = k * P
        kg = tw.kg
        # heartbeats that the twin's radio delivered at this tick
        if k > 0:
            got = np.argwhere(tw.nb_heard[0] == kg)
            for j, i in got:
                st = int(tw.nb_tick[0, j, i])
                hb = ring[st % MAX_LAG][i]
                if hb is not None and st >= 0:
                    tables[j].update(hb, now)
        cmd = np.zeros((1, N, 2))
        for i in range(N):
            if not tw.alive[0, i]:
                continue
            tables[i].expire(now)
            sensed = tw.sensed(0, i)         # the world's task sensor, as Obs.ext carries it
            fx, fy = tw.fix[0, i]
            fvx, fvy = tw.fix_v[0, i]
            view = View(i, now, float(fx), float(fy), float(fvx), float(fvy),
                        [float(x) for x in tw.scan_out[0, i]], spec.phys.scan_range, tables[i],
                        missions[i], rngs[i], sensed={"tasks": sensed, "mission_t": round(now, 3)})
            dec = behaviours[i].step(view)
            cmd[0, i] = (dec.vx, dec.vy)
            bx, by, bvx, bvy = dec.est if dec.est is not None else (fx, fy, fvx, fvy)
            seq[i] += 1
            ring[kg % MAX_LAG][i] = types.SimpleNamespace(
                id=i, seq=seq[i], t=now, x=float(bx), y=float(by), vx=float(bvx),
                vy=float(bvy), heading=float(dec.heading), ext=dec.ext)
        tw.step(cmd)
        if tw.ended[0]:
            break
    return tw.finished[0]
