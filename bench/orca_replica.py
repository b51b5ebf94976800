"""In-process replica of the avoidance scenarios, for tuning ORCA over many seeds fast.

Why: a real-mesh run (bench/avoidance.py) takes 15-30 s of wall time and varies run to run
with the load on the bus; choosing ORCA's constants needs dozens of seeds. This replays one
scenario in a single process with the world's own pieces (``world.physics.Arena`` with pymunk,
the layouts, the same sensor noise and radio loss laws) and the agents' own behaviour classes
and neighbour tables, over a simulated radio (fixed delay + one 5 ms tick, loss
``base + 0.1 (d/R)^2``, range 6 m), at 100 Hz physics and 20 Hz decisions. It is a tuning
aid, not a measurement of the product: the figures that count come from bench/avoidance.py.
It also prints the centralized planner's planned makespan per seed (``world.central``), the
yardstick of the 1.5x milestone.

    python bench/orca_replica.py --seeds 0-15                      # dense, ~30 s
    python bench/orca_replica.py --scenario antipodal -n 24 --seeds 0-7
    python bench/orca_replica.py --seeds 0-7 -p orca_margin=0.1 -p orca_margin_speed=0 \\
        -p orca_margin_rel=0 -p orca_filter=false -p orca_guard=0  # a flat 0.1 m margin, raw fixes, no guard

Per seed: completion (every agent within 0.3 m of its goal at once), the planner's makespan
and the ratio, mean first arrival, minimum edge gap (physics samples) and contacts.
"""

from __future__ import annotations

import argparse
import heapq
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agent.behaviour import View  # noqa: E402
from agent.registry import MODES  # noqa: E402
from mesh import params as P  # noqa: E402
from agent.neighbours import NeighbourTable  # noqa: E402
from mesh.messages import Mission  # noqa: E402
from mesh.rng import stream  # noqa: E402
from world.central import prioritized_plan  # noqa: E402
from world.config import PhysicsConfig, Scenario  # noqa: E402
from world.layouts import LAYOUTS  # noqa: E402
from world.physics import Arena  # noqa: E402

GOAL_TOL = 0.3
RADIO_RANGE = 6.0


def run(scenario: str, n: int, seed: int, *, loss: float = 0.1, delay: float = 0.05,
        mode: str = "orca", duration: float = 60.0, params: dict | None = None) -> dict:
    sc = Scenario.load(scenario)
    sc.params.update(params or {})
    phys = PhysicsConfig()
    arena = Arena(sc, phys)
    starts, goals = LAYOUTS[sc.layout](sc, n, stream(seed, "world", "spawn"), arena)
    for i, p in enumerate(starts):
        arena.add_agent(i, p)
    rng_sense, rng_radio = stream(seed, "world", "sensors"), stream(seed, "radio")
    behaviours = [MODES[mode](i, stream(seed, "agent", i, mode)) for i in range(n)]
    tables = [NeighbourTable(i) for i in range(n)]
    missions = [Mission(id=i, mode=mode, arena=list(sc.arena), obstacles=[],
                        goal=list(goals[i]), radius=phys.radius, vmax=sc.speed,
                        params=P.resolve_mode(mode, {"eta": sc.eta, "speed": sc.speed,
                                                     **sc.params}))
                for i in range(n)]
    inbox: list = []                  # (delivery time, order, receiver, heartbeat)
    order = 0
    seqs = [0] * n
    dt, k = 1.0 / phys.hz, 0
    per_tick = int(round(phys.hz / 20.0))
    min_gap, contacts, touching = math.inf, 0, set()
    first: dict[int, float] = {}
    done = None
    while k * dt < duration:
        arena.step(dt)
        k += 1
        t = k * dt
        _, pos, vel = arena.state()
        d = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)) + np.eye(n) * 1e9
        min_gap = min(min_gap, float(d.min()) - 2 * phys.radius)
        now_touching = set(zip(*np.nonzero(np.triu(d < 2 * phys.radius, 1))))
        contacts += len(now_touching - touching)
        touching = now_touching
        while inbox and inbox[0][0] <= t + 1e-9:
            _, _, j, hb = heapq.heappop(inbox)
            tables[j].update(hb, t)
        if k % per_tick:
            continue
        at_goal = [math.dist(pos[i], goals[i]) < GOAL_TOL for i in range(n)]
        for i in range(n):
            if at_goal[i]:
                first.setdefault(i, t)
        if all(at_goal):
            done = t
            break
        for i in range(n):
            ox, oy = pos[i] + rng_sense.normal(0, phys.gps_sigma, 2)
            ovx, ovy = vel[i] + rng_sense.normal(0, phys.vel_sigma, 2)
            tables[i].expire(t)
            view = View(i, t, ox, oy, ovx, ovy, arena.scan(i), phys.scan_range, tables[i],
                        missions[i], stream(seed, "replica", i))
            dec = behaviours[i].step(view)
            arena.command(i, dec.vx, dec.vy)
            seqs[i] += 1
            bx, by, bvx, bvy = dec.est if dec.est is not None else (ox, oy, ovx, ovy)
            hb = SimpleNamespace(id=i, seq=seqs[i], t=t, x=bx, y=by, vx=bvx, vy=bvy,
                                 heading=dec.heading, ext=dec.ext)
            for j in range(n):
                dd = math.dist(pos[i], pos[j])
                if j == i or dd > RADIO_RANGE:
                    continue
                if rng_radio.random() < loss + 0.1 * (dd / RADIO_RANGE) ** 2:
                    continue
                order += 1
                heapq.heappush(inbox, (t + delay + 0.005, order, j, hb))
    plan = prioritized_plan(starts, goals, radius=phys.radius, speed=sc.speed,
                            arena=tuple(sc.arena), obstacles=sc.obstacles, seed=seed)
    return {"seed": seed, "done_s": done, "central_plan_s": round(plan.makespan, 2),
            "ratio": round(done / plan.makespan, 3) if done else None,
            "mean_arrival_s": round(float(np.mean(list(first.values()))), 2) if first else None,
            "min_gap_m": round(min_gap, 4), "contacts": contacts}


def seeds_arg(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="dense")
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--seeds", default="0-7", help="e.g. 0-15 or 0,2,5")
    ap.add_argument("--mode", default="orca")
    ap.add_argument("--loss", type=float, default=0.1)
    ap.add_argument("--delay", type=float, default=0.05, help="radio delay, s")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("-p", action="append", default=[], metavar="KEY=VALUE",
                    help="mission param override, e.g. -p orca_margin=0.05")
    a = ap.parse_args(argv)
    params = {k: P.value_from_text(P.OrcaParams, k, v)
              for k, v in (kv.split("=", 1) for kv in a.p)}
    rows = []
    for s in seeds_arg(a.seeds):
        r = run(a.scenario, a.n, s, loss=a.loss, delay=a.delay, mode=a.mode,
                duration=a.duration, params=params)
        rows.append(r)
        print(r, flush=True)
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    print(f"{a.scenario} n={a.n} seeds {a.seeds}: completed {len(ratios)}/{len(rows)}, "
          f"ratio to the planner's makespan max {max(ratios, default=float('nan')):.3f} "
          f"mean {np.mean(ratios) if ratios else float('nan'):.3f}, "
          f"min gap {min(r['min_gap_m'] for r in rows):.4f} m, "
          f"contacts {sum(r['contacts'] for r in rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
