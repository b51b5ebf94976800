"""The antipodal crowd over many seeds, optionally with CPU hogs beside the swarm.

Why: one seed is an anecdote. The crowd (24 agents swapping sides through one centre) is
where the radio's degree peaks and where late data turns into collisions, so the radio at
scale is judged here: every seed must end with 0 collisions (the fcl judge) and the radio's
p99 must stay within a control period. ``--hogs K`` starts K busy processes at the swarm's
own priority for the whole sweep: agents may run late and slow down, never collide.

    python bench/crowd.py                          # seeds 0-19, recorder on (~8 min)
    python bench/crowd.py --hogs 2 --seeds 0-9     # under load
    python bench/crowd.py --json runs/crowd.json

Every figure is the world's own summary (``avoidance``, ``collisions``, ``radio``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HOG = "import time\nend = time.time() + {s}\nwhile time.time() < end:\n    pass\n"


def seeds_of(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def run_seed(seed: int, args, tmp: Path) -> dict:
    summary = tmp / f"s{seed}.json"
    cmd = [sys.executable, "-m", "world", "--agents", str(args.agents), "--scenario",
           "antipodal", "--seed", str(seed), "--summary", str(summary), "--no-progress",
           "--listen", f"tcp/127.0.0.1:{args.port}"]
    cmd += ["--record", str(tmp / f"s{seed}.mcap")] if not args.no_record else ["--no-record"]
    cmd += args.extra
    t0 = time.time()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if p.returncode != 0 or not summary.exists():
        return {"seed": seed, "error": (p.stderr or p.stdout)[-800:]}
    s = json.loads(summary.read_text())
    a, c, r = s["avoidance"], s["collisions"], s["radio"]
    return {
        "seed": seed, "wall_s": round(time.time() - t0, 1),
        "completed": a.get("completed"), "completion_time_s": a.get("completion_time_s"),
        "collisions": c["judge_agent_agent"] + c.get("judge_agent_obstacle", 0),
        "min_separation": a.get("min_separation"),
        "p50": r["latency_ms"]["p50"], "p99": r["latency_ms"]["p99"],
        "late": r.get("late", {}).get("total", 0), "delivered": r["delivered"],
        "rtf": s.get("real_time_factor"), "mean_degree": r.get("mean_degree"),
        "recorder_lost": (s.get("recording") or {}).get("lost"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-19", help="e.g. 0-19 or 1,4,7")
    ap.add_argument("--agents", type=int, default=24)
    ap.add_argument("--hogs", type=int, default=0, help="busy processes beside the swarm")
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--port", type=int, default=7471)
    ap.add_argument("--json", type=Path)
    ap.add_argument("extra", nargs="*", help="more world flags, after --")
    args = ap.parse_args(argv)
    seeds = seeds_of(args.seeds)
    hogs = [subprocess.Popen([sys.executable, "-c", HOG.format(s=3600)]) for _ in range(args.hogs)]
    rows = []
    try:
        with tempfile.TemporaryDirectory() as d:
            for seed in seeds:
                row = run_seed(seed, args, Path(d))
                rows.append(row)
                if "error" in row:
                    print(f"seed {seed}: FAILED {row['error']}", flush=True)
                    continue
                print(f"seed {seed:>3}: collisions {row['collisions']}  min gap "
                      f"{row['min_separation']:.3f} m  p50/p99 {row['p50']:.1f}/{row['p99']:.1f} ms  "
                      f"late {row['late']}/{row['delivered']}  done {row['completed']} in "
                      f"{row['completion_time_s']} s  RTF {row['rtf']:.3f}  degree "
                      f"{row['mean_degree']:.1f}  recorder lost {row['recorder_lost']}", flush=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait(timeout=10)
    ok = [r for r in rows if "error" not in r]
    if ok:
        p99 = [r["p99"] for r in ok]
        gaps = [r["min_separation"] for r in ok]
        print(f"\n{len(ok)}/{len(rows)} seeds ran, hogs {args.hogs}, recorder "
              f"{'off' if args.no_record else 'on'}: collisions total "
              f"{sum(r['collisions'] for r in ok)} (seeds with any: "
              f"{sum(1 for r in ok if r['collisions'])}), completed "
              f"{sum(1 for r in ok if r['completed'])}; radio p99 min/median/max "
              f"{min(p99):.1f}/{statistics.median(p99):.1f}/{max(p99):.1f} ms; min gap "
              f"min/median {min(gaps):.3f}/{statistics.median(gaps):.3f} m")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))
    return 0 if ok and len(ok) == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
