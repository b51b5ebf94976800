"""Collision-avoidance milestones (stage 5): ORCA vs the centralized planner vs no avoidance.

Why: stage 5 deletes the central planner. It must show, in the real mesh (world process,
agent processes, Zenoh over TCP, 10 % radio loss and 50 ms delay), that the swarm has zero
collisions at a stated density while the no-avoidance baseline collides (so the judge is not
blind), and that completion costs at most 1.5x what a planner that sees everything needs.
Every figure is read from the world's summary (``avoidance`` and ``collisions``: the fcl
judge, world/judge.py); nothing is computed here but ratios.

    python bench/avoidance.py                       # the milestones (~8 min on 2 CPUs)
    python bench/avoidance.py --only antipodal12 --plot docs/antipodal.png
    python bench/avoidance.py --json runs/avoidance.json

Cases: ``antipodal12``, ``antipodal24`` (20 x 20 m, circle radius 8.5 m), ``dense20``
(8 x 8 m, 0.31 agents/m^2, random goals), ``crossing12``; each in modes ``orca``
(decentralized), ``central`` (world-side prioritized space-time A*: the baseline that sees
everything) and ``direct`` (straight at the goal, no avoidance). ``--plot`` draws the
antipodal-12 trajectories of each mode from the world's ground truth, subscribed to over
Zenoh as the run's ``observer`` role (docs/antipodal.png). Each world run is wrapped in
``flock LOCK`` (``--lock``) so heavy runs on a shared machine are serialized.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mesh.procs import free_port  # noqa: E402

CASES = {   # name: (scenario, agents)
    "antipodal12": ("antipodal", 12),
    "antipodal24": ("antipodal", 24),
    "dense20": ("dense", 20),
    "crossing12": ("crossing", 12),
}
MODES = ("orca", "central", "direct")
RATIO_TARGET = 1.5


class TruthTap:
    """Subscribes to the run's ``world/truth`` as the ``observer`` role and keeps tracks."""

    def __init__(self, port: int, run: str, cred_dir: Path):
        self.port, self.run, self.cred_dir = port, run, cred_dir
        self.samples: list[tuple[float, list, list, list]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from mesh.codec import CodecError, decode
        from mesh.keys import Keys
        from mesh.messages import Truth
        from mesh.transport import Credentials, client
        cred = self.cred_dir / "observer.cred"
        while not cred.exists() and not self.stop.is_set():
            time.sleep(0.05)
        if self.stop.is_set():
            return
        t = client(f"tcp/127.0.0.1:{self.port}", credentials=Credentials.load(str(cred)))
        session = t.open(retry_s=60)

        def on_truth(sample):
            try:
                m = decode(sample.payload.to_bytes(), expect=Truth)
            except CodecError:
                return
            self.samples.append((m.sim_t, list(m.ids), list(m.x), list(m.y)))
        sub = session.declare_subscriber(Keys(self.run).truth, on_truth)
        self.stop.wait()
        sub.undeclare()
        session.close()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)


def run_case(name: str, mode: str, args, tap: bool = False) -> dict:
    scenario, n = CASES[name]
    port = free_port()
    run = f"orcb-{name}-{mode}-{os.getpid()}"
    tmp = Path(tempfile.mkdtemp(prefix="avoid-"))
    summary = tmp / "summary.json"
    cred_dir = tmp / "creds"
    cmd = ["flock", args.lock] if args.lock else []
    cmd += [sys.executable, "-m", "world", "--agents", str(n), "--scenario", scenario,
            "--mode", mode, "--listen", f"tcp/127.0.0.1:{port}", "--run", run,
            "--summary", str(summary), "--no-record", "--no-progress", "--seed", str(args.seed),
            "--radio-loss", str(args.loss), "--radio-delay-ms", str(args.delay_ms),
            "--duration", str(args.direct_duration if mode == "direct" else args.duration),
            "--credentials-dir", str(cred_dir)]
    t0 = time.monotonic()
    truth = TruthTap(port, run, cred_dir) if tap else None
    # no timeout here: the wait for the shared lock can be long; the world ends itself
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    if truth is not None:
        truth.close()
    if p.returncode != 0 or not summary.exists():
        tail = p.stdout.decode(errors="replace")[-2000:]
        raise SystemExit(f"{name}/{mode}: world failed (rc {p.returncode}):\n{tail}")
    s = json.loads(summary.read_text())
    s["_bench"] = {"case": name, "mode": mode, "wall_incl_lock_s": round(time.monotonic() - t0, 1)}
    if truth is not None:
        s["_tracks"] = truth.samples
    return s


def row(name: str, mode: str, s: dict, central_time: float | None) -> dict:
    a, c = s["avoidance"], s["collisions"]
    dm = a.get("decision_ms") or {}
    t = a["completion_time_s"]
    return {
        "case": name, "mode": mode, "agents": s["agents"],
        "density": a["density_per_m2"], "area_pct": round(100 * a["area_fraction"], 2),
        "completed": a["completed"], "time_s": t,
        "bound_s": a.get("straight_line_bound_s"),
        "vs_central": round(t / central_time, 3) if t and central_time else None,
        "min_sep_m": a["min_separation"], "collisions": a["collisions"],
        "rate": a["collision_rate"], "near_misses": c.get("judge_near_misses"),
        "obstacle_hits": c.get("judge_agent_obstacle"), "pymunk_contacts": c.get("agent_agent"),
        "orca_p50_ms": dm.get("p50_ms"), "orca_p99_ms": dm.get("p99_ms_median"),
        "infeasible_pct": round(100 * dm["infeasible"] / dm["decisions"], 2)
        if dm.get("decisions") else None,
        "rtf": s["real_time_factor"],
    }


COLS = [("case", "case"), ("mode", "mode"), ("agents", "n"), ("density", "agents/m^2"),
        ("area_pct", "area %"), ("completed", "done"), ("time_s", "completion s"),
        ("bound_s", "straight bound s"), ("vs_central", "vs central"),
        ("min_sep_m", "min gap m"), ("collisions", "judge collisions"),
        ("rate", "collision rate"), ("near_misses", "near misses"),
        ("pymunk_contacts", "pymunk contacts"), ("orca_p50_ms", "ORCA p50 ms"),
        ("orca_p99_ms", "ORCA p99 ms"), ("infeasible_pct", "LP fallback %"), ("rtf", "RTF")]


def fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1e-2 and v != 0 else f"{v:.3f}".rstrip("0").rstrip(".")
    return str(v)


def table(rows: list[dict]) -> str:
    head = "| " + " | ".join(h for _, h in COLS) + " |"
    sep = "|" + "|".join("---" for _ in COLS) + "|"
    body = ["| " + " | ".join(fmt(r[k]) for k, _ in COLS) + " |" for r in rows]
    return "\n".join([head, sep, *body])


def verdicts(rows: list[dict]) -> list[str]:
    out = []
    by = {(r["case"], r["mode"]): r for r in rows}
    for case in dict.fromkeys(r["case"] for r in rows):
        o, c, d = by.get((case, "orca")), by.get((case, "central")), by.get((case, "direct"))
        if o:
            ok = o["collisions"] == 0 and o["completed"]
            out.append(f"{case}: ORCA collisions {o['collisions']} (rate {fmt(o['rate'])}), "
                       f"min gap {fmt(o['min_sep_m'])} m, completed {fmt(o['completed'])} "
                       f"-> {'MET' if ok else 'NOT MET'}")
        if o and c:
            r = o["vs_central"]
            out.append(f"{case}: completion ORCA {fmt(o['time_s'])} s vs central "
                       f"{fmt(c['time_s'])} s = {fmt(r)}x (target <= {RATIO_TARGET}) -> "
                       f"{'MET' if r is not None and r <= RATIO_TARGET else 'NOT MET'}")
        if d:
            out.append(f"{case}: no-avoidance baseline: judge collisions {d['collisions']} "
                       f"-> {'judge sees them' if d['collisions'] > 0 else 'NONE SEEN'}")
    return out


def plot(results: dict, path: Path) -> None:
    """Trajectories of the antipodal swap per mode, from the subscribed ground truth."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    modes = [m for m in MODES if ("antipodal12", m) in results
             and results[("antipodal12", m)].get("_tracks")]
    fig, axes = plt.subplots(1, len(modes), figsize=(5.2 * len(modes), 5.4), squeeze=False)
    for ax, mode in zip(axes[0], modes):
        s = results[("antipodal12", mode)]
        tracks: dict[int, list] = {}
        for _, ids, xs, ys in s["_tracks"]:
            for i, x, y in zip(ids, xs, ys):
                tracks.setdefault(i, []).append((x, y))
        n = max(tracks) + 1 if tracks else 1
        cmap = plt.get_cmap("hsv")
        for i, pts in sorted(tracks.items()):
            P = np.array(pts)
            col = cmap(i / n)
            ax.plot(P[:, 0], P[:, 1], "-", color=col, lw=1.2)
            ax.plot(*P[0], "o", color=col, ms=5)
            ax.plot(*P[-1], "s", color=col, ms=5, mfc="none")
        for ev in s["avoidance"].get("events", [])[:200]:
            if ev["kind"] == "agent_agent":
                ax.plot(*ev["at"], "kx", ms=7, mew=1.5)
        a = s["avoidance"]
        w, h = 20.0, 20.0
        ax.set_xlim(0, w)
        ax.set_ylim(0, h)
        ax.set_aspect("equal")
        title = {"orca": "ORCA (decentralized, radio only)",
                 "central": "centralized prioritized planner",
                 "direct": "no avoidance (x = judged collision)"}[mode]
        ax.set_title(f"{title}\ncompletion {fmt(a['completion_time_s'])} s, "
                     f"collisions {a['collisions']}, min gap {fmt(a['min_separation'])} m",
                     fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle("Antipodal swap, 12 agents (o start, square goal), 10 % radio loss, "
                 "50 ms delay: real runs, ground truth over Zenoh", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"picture written to {path}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--only", default=",".join(["antipodal12", "antipodal24", "dense20"]),
                   help=f"comma list of cases ({', '.join(CASES)})")
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", default=None,
                   help="comma list of seeds: every case per seed (rows labelled case/sSEED)")
    p.add_argument("--loss", type=float, default=0.1, help="radio base loss probability")
    p.add_argument("--delay-ms", type=float, default=50.0, help="radio delay")
    p.add_argument("--duration", type=float, default=60.0, help="sim-time cap per run, s")
    p.add_argument("--direct-duration", type=float, default=30.0,
                   help="sim-time cap of the no-avoidance runs (they jam), s")
    p.add_argument("--lock", default="/tmp/swarm-heavy.lock",
                   help="flock file around each world run ('' for none)")
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="draw the antipodal-12 trajectories per mode here")
    p.add_argument("--json", default=None, metavar="PATH", help="write rows + verdicts here")
    args = p.parse_args(argv)
    cases = [c for c in args.only.split(",") if c]
    modes = [m for m in args.modes.split(",") if m]
    for c in cases:
        if c not in CASES:
            raise SystemExit(f"unknown case {c!r}; known: {', '.join(CASES)}")
    results: dict = {}
    rows = []
    seeds = [int(x) for x in args.seeds.split(",")] if args.seeds else [args.seed]
    for seed in seeds:
        args.seed = seed
        for case in cases:
            label = case if len(seeds) == 1 else f"{case}/s{seed}"
            # central first: the others are compared with it
            for mode in sorted(modes, key=lambda m: m != "central"):
                t0 = time.monotonic()
                s = run_case(case, mode, args, tap=bool(args.plot) and case == "antipodal12")
                results[(label, mode)] = s
                a = s["avoidance"]
                print(f"  {label:12s} {mode:8s} done={a['completed']} t={a['completion_time_s']} "
                      f"collisions={a['collisions']} min_gap={a['min_separation']} "
                      f"({time.monotonic() - t0:.0f} s wall)", flush=True)
            ct = results.get((label, "central"), {}).get("avoidance", {}).get("completion_time_s")
            for mode in modes:
                rows.append(row(label, mode, results[(label, mode)], ct))
    print()
    print(f"loss {args.loss:g}, delay {args.delay_ms:g} ms, seed(s) {','.join(map(str, seeds))}, "
          f"rate 20 Hz, collision rate = judged collisions / (bodies x 100 Hz physics steps)")
    print(table(rows))
    print()
    v = verdicts(rows)
    for line in v:
        print(line)
    if args.plot:
        plot(results, Path(args.plot))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"rows": rows, "verdicts": v,
                                               "loss": args.loss, "delay_ms": args.delay_ms,
                                               "seeds": seeds}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
