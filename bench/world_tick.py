"""What the world process's own work costs per physics step and per control tick, by part.

Why: on a 2-CPU machine the world (physics, judge, sensors, truth) shares the cores with
every agent process; its per-step work has to stay a small slice of the 10 ms step at 192
agents. This measures it in-process, with no Zenoh and no agent processes: the
``flock_scale`` scenario (11 m^2 per agent, the spawn square grows with n) with seeded random
velocity commands, so every part sees a flock's neighbour counts. Each part is timed on the
same states by its per-body reference ("per-body": ``Arena.step_per_body``,
``Judge.step_per_pair`` fed by a per-body read, one pymunk segment query per ray,
``Arena.state_per_body``) and by the array path the world uses ("arrays": ``Arena.step``,
``Judge.step`` fed by ``Arena.positions``, ``Arena.scan_all``, ``Arena.state``). Two arenas
fed the same commands stay bit-identical, and the bench checks that (positions, judge
reports, scans within 1e-6) while it measures.

    python bench/world_tick.py                         # n = 12, 24, 48, 96, 192; 3 s each
    python bench/world_tick.py --agents 192 --seconds 5 --json out.json

Figures: median ms per call on this machine; "per sim s" = 100 steps + 20 ticks of the parts
listed, the share of one core the world needs to keep real time. Truth and Obs encoding are
not changed by either path: timed once, shown in both rows.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mesh.codec import encode  # noqa: E402
from mesh.messages import Obs, Truth  # noqa: E402
from mesh.rng import stream  # noqa: E402
from world.config import PhysicsConfig, Scenario  # noqa: E402
from world.judge import Judge  # noqa: E402
from world.layouts import LAYOUTS  # noqa: E402
from world.physics import Arena  # noqa: E402
from world.spatial import Snapshot  # noqa: E402

STEP_PARTS = ("pymunk step", "judge step")
TICK_PARTS = ("scan", "state/snapshot", "truth encode", "obs encode")


class Clock:
    """Per-part call timings (seconds)."""

    def __init__(self):
        self.t: dict[str, list[float]] = {}

    def __call__(self, part: str, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        self.t.setdefault(part, []).append(time.perf_counter() - t0)
        return out

    def ms(self, part: str) -> float:
        return 1000.0 * statistics.median(self.t[part])


def per_body_positions(arena: Arena):
    """The per-body read of every position: one pymunk call per body."""
    now = {i: tuple(b.position) for i, b in arena.bodies.items()}
    ids = sorted(now)
    return ids, np.array([now[i] for i in ids], dtype=float).reshape(-1, 2)


def truth_bytes(seq, t, ids, pos, vel) -> bytes:
    return encode(Truth(seq=seq, t=t, sim_t=t, ids=ids, x=pos[:, 0].tolist(),
                        y=pos[:, 1].tolist(), vx=vel[:, 0].tolist(), vy=vel[:, 1].tolist(),
                        hits_aa=0, hits_ao=0))


def obs_bytes(seq, t, ids, pos, vel, scans, n) -> int:
    """Every agent's Obs, as the world builds them per tick (noise left out)."""
    size = 0
    for k, i in enumerate(ids):
        size += len(encode(Obs(id=i, seq=seq, t=t, sim_t=t, x=float(pos[k, 0]),
                               y=float(pos[k, 1]), vx=float(vel[k, 0]), vy=float(vel[k, 1]),
                               scan=list(scans[k]), scan_range=4.0, n=n, ext={})))
    return size


def measure(n: int, seconds: float, seed: int) -> dict:
    sc = Scenario.load("flock_scale")
    phys = PhysicsConfig()
    arenas = {"per-body": Arena(sc, phys), "arrays": Arena(sc, phys)}
    starts, _ = LAYOUTS[sc.layout](sc, n, stream(seed, "world", "spawn"), arenas["arrays"])
    for a in arenas.values():
        for i, p in enumerate(starts):
            a.add_agent(i, p)
    judges = {k: Judge(phys.radius, sc.obstacles, tuple(sc.arena)) for k in arenas}
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi, n)
    clocks = {"per-body": Clock(), "arrays": Clock()}
    shared = Clock()            # parts no path changes: timed once, shown in both rows
    dt = 1.0 / phys.hz
    steps = int(round(seconds * phys.hz))
    prev = {k: arenas[k].positions() for k in arenas}
    worst_scan = 0.0
    for k in range(1, steps + 1):
        if k % 5 == 1:                 # a new command every control tick: turn a little
            heading += rng.normal(0.0, 0.3, n)
            speed = sc.speed * rng.uniform(0.5, 1.5, n)
            for a in arenas.values():
                for i in range(n):
                    a.command(i, float(speed[i] * np.cos(heading[i])),
                              float(speed[i] * np.sin(heading[i])))
        clocks["per-body"]("pymunk step", arenas["per-body"].step_per_body, dt)
        clocks["arrays"]("pymunk step", arenas["arrays"].step, dt)
        for key, read, judge_step in (
                ("per-body", per_body_positions, judges["per-body"].step_per_pair),
                ("arrays", Arena.positions, judges["arrays"].step)):
            def judged(read=read, judge_step=judge_step, key=key):
                ids, pos = read(arenas[key])
                judge_step(ids, prev[key][1], pos, k * dt, dt)
                return ids, pos
            prev[key] = clocks[key]("judge step", judged)
        if not np.array_equal(prev["per-body"][1], prev["arrays"][1]):
            raise SystemExit(f"n={n}: the two arenas diverged at step {k}")
        if k % 5 == 0:
            t = k * dt
            b, a = arenas["per-body"], arenas["arrays"]
            ids, pos, vel = clocks["per-body"]("state/snapshot",
                                             lambda: _snap(b.state_per_body(), t))
            clocks["arrays"]("state/snapshot", lambda: _snap(a.state(), t))
            ref = clocks["per-body"]("scan", lambda: [b.scan(i) for i in ids])
            _, new = clocks["arrays"]("scan", a.scan_all)
            worst_scan = max(worst_scan, float(np.abs(np.array(ref) - new).max()))
            shared("truth encode", truth_bytes, k // 5, t, ids, pos, vel)
            shared("obs encode", obs_bytes, k // 5, t, ids, pos, vel, new, n)
    rep = {key: {x: v for x, v in j.report().items() if x not in ("judge_checks",)}
           for key, j in judges.items()}
    if rep["per-body"] != rep["arrays"] or worst_scan > 1e-6:
        raise SystemExit(f"n={n}: the two paths disagree (scan {worst_scan})")
    out = {"agents": n, "sim_s": seconds, "scan_max_diff": worst_scan,
           "judge": {k: judges[k].checks for k in judges},
           "contacts": rep["arrays"]["judge_agent_agent"],
           "near_misses": rep["arrays"]["judge_near_misses"]}
    for key, c in clocks.items():
        c.t.update(shared.t)
        row = {p: round(c.ms(p), 4) for p in (*STEP_PARTS, *TICK_PARTS)}
        row["per step"] = round(sum(row[p] for p in STEP_PARTS), 4)
        row["per tick"] = round(sum(row[p] for p in TICK_PARTS), 4)
        row["per sim s"] = round(100 * row["per step"] + 20 * row["per tick"], 1)
        out[key] = row
    return out


def _snap(state, t):
    ids, pos, vel = state
    Snapshot(t, ids, pos, vel)
    return ids, pos, vel


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, nargs="+", default=[12, 24, 48, 96, 192])
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per n")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, metavar="PATH")
    args = ap.parse_args()
    rows = [measure(n, args.seconds, args.seed) for n in args.agents]
    cols = (*STEP_PARTS, "per step", *TICK_PARTS, "per tick", "per sim s")
    print("ms per call (median); per sim s = 100 steps + 20 ticks, ms of one core")
    print(f"{'n':>4} {'path':<9}" + "".join(f"{c:>15}" for c in cols))
    for r in rows:
        for key in ("per-body", "arrays"):
            print(f"{r['agents']:>4} {key:<9}" + "".join(f"{r[key][c]:>15.3f}" for c in cols))
        speed = r["per-body"]["per sim s"] / max(1e-9, r["arrays"]["per sim s"])
        print(f"{'':>4} {'speed-up':<9}{'':>{15 * (len(cols) - 1)}}{speed:>15.2f}")
    print("the paths agree: judge reports equal, positions equal, scans within "
          f"{max(r['scan_max_diff'] for r in rows):.1e} m; fcl checks per-body -> arrays: "
          + ", ".join(f"n={r['agents']} {r['judge']['per-body']} -> {r['judge']['arrays']}"
                      for r in rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
