"""Per-agent ORCA decision time with 10 neighbours, and RVO2 (pyrvo) side by side.

Why: every agent runs ORCA in its own Python process at 20 Hz; the budget is
<= 0.5 ms per decision with 10 neighbours. This times exactly what the agent process runs
(``agent.avoidance.OrcaMode.step`` on a ``View`` with a real ``NeighbourTable`` holding 10
heard neighbours and a range scan with hits), and the bare ORCA core (lines + 2-D LP).
For reference it times RVO2's C++ ``doStep`` through ``pyrvo`` (if installed: ``pip install
--no-deps pyrvo``; its metadata pulls ``ir-sim``, which it does not need) on the same crowd,
and flies the antipodal swap holonomically with both (our ORCA core vs RVO2, same radius,
horizon, speed, time step) to compare the paths: completion time, path length over the
straight line, minimum centre distance.

    python bench/orca_time.py                 # ~20 s
    python bench/orca_time.py --repeat 20000

(The world summary's ``avoidance.decision_ms`` gives the same figure measured inside the
real agent processes during a run; bench/avoidance.py prints it.)
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from agent.behaviour import View  # noqa: E402
from agent.neighbours import NeighbourTable  # noqa: E402
from agent.avoidance import OrcaMode  # noqa: E402
from agent.orca import orca_velocity, preferred_velocity  # noqa: E402
from mesh.messages import Heartbeat, Mission  # noqa: E402
from mesh.rng import stream  # noqa: E402

TARGET_MS = 0.5
R = 0.25


def crowd(k: int, seed: int = 0):
    """k neighbours around the origin within 3 m, moving at up to 1 m/s, none overlapping."""
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < k:
        a, d = rng.uniform(0, 2 * math.pi), rng.uniform(0.8, 3.0)
        x, y = d * math.cos(a), d * math.sin(a)
        if all(math.dist((x, y), q[:2]) > 0.7 for q in pts):
            b = rng.uniform(0, 2 * math.pi)
            pts.append((x, y, math.cos(b), math.sin(b)))
    return pts


def time_agent_step(k: int, repeat: int) -> list[float]:
    """The agent process's full decision (neighbour extrapolation, scan -> obstacle points,
    ORCA lines, LP) on a View as agent.node builds it."""
    now = 1000.0
    table = NeighbourTable(0)
    for j, (x, y, vx, vy) in enumerate(crowd(k), start=1):
        table.update(Heartbeat(id=j, seq=1, t=now - 0.05, x=x, y=y, vx=vx, vy=vy,
                               heading=math.atan2(vy, vx)), now)
    scan = [4.0] * 8
    scan[0], scan[1], scan[7] = 1.2, 1.6, 1.6          # a wall to the east
    mission = Mission(id=0, mode="orca", arena=[20.0, 20.0], obstacles=[], goal=[10.0, 0.0],
                      radius=R, vmax=1.0, params={})
    mode = OrcaMode(0, stream(0, "bench", "orca"))
    view = View(0, now, 0.0, 0.0, 0.8, 0.1, scan, 4.0, table, mission,
                stream(0, "bench", "view"))
    for _ in range(200):
        mode.step(view)
    out, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        mode.step(view)
        out.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.thread_time() - c0) * 1000.0)
    return out, cpu


def time_core(k: int, repeat: int) -> list[float]:
    nb = [(x, y, vx, vy, R + 0.2, 0.5) for x, y, vx, vy in crowd(k)]
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        orca_velocity(0.0, 0.0, 0.8, 0.1, 1.0, 0.0, R + 0.2, 1.0, nb, [], horizon=2.5)
        out.append((time.perf_counter() - t0) * 1000.0)
    return out


def time_rvo2(k: int, repeat: int) -> float | None:
    """ms per agent of RVO2's doStep on the same crowd (k + 1 agents, everyone sees all)."""
    try:
        import pyrvo
    except ImportError:
        return None
    sim = pyrvo.RVOSimulator(0.05, 10.0, k, 2.5, 1.0, R + 0.2, 1.0)
    ids = [sim.add_agent((0.0, 0.0))] + [sim.add_agent((x, y)) for x, y, _, _ in crowd(k)]
    for i in ids:
        sim.set_agent_pref_velocity(i, (1.0, 0.0))
    steps = max(50, repeat // 20)
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.do_step()           # it moves: the crowd changes as it would
    return (time.perf_counter() - t0) * 1000.0 / steps / len(ids)


def antipodal_ours(n: int, radius_circle: float, dt: float, horizon: float, steps: int):
    starts = [(radius_circle * math.cos(2 * math.pi * i / n),
               radius_circle * math.sin(2 * math.pi * i / n)) for i in range(n)]
    goals = [(-x, -y) for x, y in starts]
    side = 0.05 * np.random.default_rng(0).uniform(0.5, 1.5, n)
    p = np.array(starts)
    v = np.zeros_like(p)
    track = [p.copy()]
    for s in range(steps):
        nv = np.zeros_like(v)
        for i in range(n):
            pref = preferred_velocity(p[i, 0], p[i, 1], goals[i], 1.0, 1e9, side[i])
            nb = [(p[j, 0], p[j, 1], v[j, 0], v[j, 1], R, 0.5)
                  for j in range(n) if j != i and math.dist(p[i], p[j]) < 10.0]
            nb = sorted(nb, key=lambda q: (q[0] - p[i, 0]) ** 2 + (q[1] - p[i, 1]) ** 2)[:10]
            vx, vy, _ = orca_velocity(p[i, 0], p[i, 1], v[i, 0], v[i, 1], pref[0], pref[1],
                                      R, 1.0, nb, [], horizon=horizon, step=dt)
            nv[i] = (vx, vy)
        v = nv
        p = p + v * dt
        track.append(p.copy())
        if max(math.dist(p[i], goals[i]) for i in range(n)) < 0.05:
            break
    return np.array(track), goals


def antipodal_rvo2(n: int, radius_circle: float, dt: float, horizon: float, steps: int,
                   keep_right: bool = False):
    """RVO2 on the swap; preferred velocity as in RVO2's Circle example (goal-directed plus
    a 1e-4 m/s random perturbation), or with our seeded keep-right bias instead."""
    import pyrvo
    sim = pyrvo.RVOSimulator(dt, 10.0, 10, horizon, 1.0, R, 1.0)
    starts = [(radius_circle * math.cos(2 * math.pi * i / n),
               radius_circle * math.sin(2 * math.pi * i / n)) for i in range(n)]
    goals = [(-x, -y) for x, y in starts]
    for s in starts:
        sim.add_agent(s)
    rng = np.random.default_rng(0)
    side = 0.05 * np.random.default_rng(0).uniform(0.5, 1.5, n)
    track = [np.array(starts)]
    for s in range(steps):
        for i in range(n):
            q = sim.get_agent_position(i)
            dx, dy = goals[i][0] - q.x, goals[i][1] - q.y
            d = math.hypot(dx, dy)
            sp = min(1.0, d / dt) if d > 1e-9 else 0.0
            # RVO2's own Circle example: goal-directed plus a tiny random perturbation
            a, m = rng.uniform(0, 2 * math.pi), 1e-4 * rng.uniform()
            ux, uy = dx / max(d, 1e-9), dy / max(d, 1e-9)
            if keep_right:
                b = side[i] if d > 0.5 else 0.0
                sim.set_agent_pref_velocity(i, (sp * ux + b * uy, sp * uy - b * ux))
            else:
                sim.set_agent_pref_velocity(i, (sp * ux + m * math.cos(a),
                                                sp * uy + m * math.sin(a)))
        sim.do_step()
        P = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)])
        track.append(P)
        if max(math.dist(P[i], goals[i]) for i in range(n)) < 0.05:
            break
    return np.array(track), goals


def path_stats(track, goals, dt):
    n = track.shape[1]
    done = [next((k for k in range(len(track)) if math.dist(track[k, i], goals[i]) < 0.05),
                 None) for i in range(n)]
    length = [float(np.sum(np.hypot(*np.diff(track[:, i], axis=0).T))) for i in range(n)]
    straight = [math.dist(track[0, i], goals[i]) for i in range(n)]
    dmin = min(float(np.min(np.hypot(*(track[:, i] - track[:, j]).T)))
               for i in range(n) for j in range(i + 1, n))
    completed = all(d is not None for d in done)
    return {"completion_s": round(max(done) * dt, 2) if completed else "-",
            "mean_path_over_straight": round(float(np.mean(np.divide(length, straight))), 3),
            "min_centre_dist_m": round(dmin, 3)}


def q(xs, f):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(f * len(xs)))]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--neighbours", type=int, default=10)
    p.add_argument("--repeat", type=int, default=5000)
    p.add_argument("--no-paths", action="store_true", help="skip the antipodal comparison")
    args = p.parse_args(argv)
    k = args.neighbours
    full, full_cpu = time_agent_step(k, args.repeat)
    core = time_core(k, args.repeat)
    rvo = time_rvo2(k, args.repeat)
    print(f"ORCA decision with {k} neighbours ({args.repeat} repeats, this machine, "
          f"python {sys.version.split()[0]})")
    print(f"  {'what':44s} {'p50 ms':>8s} {'p99 ms':>8s} {'mean ms':>8s}")
    print(f"  {'agent behaviour OrcaMode.step (+8-ray scan)':44s} {q(full, .5):8.4f} "
          f"{q(full, .99):8.4f} {statistics.fmean(full):8.4f}")
    print(f"  {'  the same, thread CPU time (no preemption)':44s} {q(full_cpu, .5):8.4f} "
          f"{q(full_cpu, .99):8.4f} {statistics.fmean(full_cpu):8.4f}")
    print(f"  {'ORCA core: lines + 2-D LP':44s} {q(core, .5):8.4f} {q(core, .99):8.4f} "
          f"{statistics.fmean(core):8.4f}")
    if rvo is None:
        print("  RVO2 (pyrvo): not installed (pip install --no-deps pyrvo)")
    else:
        print(f"  {'RVO2 C++ doStep per agent (pyrvo)':44s} {rvo:8.4f} {'':8s} {'':8s}"
              f"  ({1.0 / rvo:.0f} agents per ms)")
    ok = q(full_cpu, .99) <= TARGET_MS and q(full, .5) <= TARGET_MS
    print(f"target: per-agent decision <= {TARGET_MS} ms with {k} neighbours -> wall p50 "
          f"{q(full, .5):.4f} ms / p99 {q(full, .99):.4f} ms (wall includes being preempted "
          f"on a shared box), CPU p99 {q(full_cpu, .99):.4f} ms: {'MET' if ok else 'NOT MET'}")
    if args.no_paths:
        return 0
    print()
    print("antipodal swap, holonomic discs r = 0.25 m, v = 1 m/s, dt = 0.1 s, horizon 2 s, "
          "k = 10 nearest")
    print(f"  {'n':>3s} {'who':28s} {'completion s':>12s} {'path/straight':>14s} "
          f"{'min centre m':>13s}")
    for n, rc in ((12, 8.5), (24, 8.5)):
        tr, g = antipodal_ours(n, rc, 0.1, 2.0, 1200)
        st = path_stats(tr, g, 0.1)
        print(f"  {n:3d} {'ours (agent/orca.py core)':28s} {str(st['completion_s']):>12s} "
              f"{st['mean_path_over_straight']:14.3f} {st['min_centre_dist_m']:13.3f}")
        if rvo is not None:
            for kr, who in ((False, "RVO2, its 1e-4 perturbation"), (True, "RVO2 + our keep-right")):
                tr, g = antipodal_rvo2(n, rc, 0.1, 2.0, 1200, keep_right=kr)
                st = path_stats(tr, g, 0.1)
                print(f"  {n:3d} {who:28s} {str(st['completion_s']):>12s} "
                      f"{st['mean_path_over_straight']:14.3f} {st['min_centre_dist_m']:13.3f}")
    print(f"  (straight line {2 * 8.5:.1f} m at 1 m/s = {2 * 8.5:.1f} s; contact below "
          f"{2 * R:.2f} m; completion '-' = not all at their goals within 120 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
