"""A mixed team against a uniform one on the same mission, in the real process mesh.

Every row is ``python -m world --agents N --scenario hetero`` (scouts and lifters) or
``--scenario hetero_uniform`` (one generalist class with the mean of every attribute) on the
same seed: same starts, same tasks. It prints, per run, when the last task was serviced
(the completion time), tasks serviced per minute of that, capability violations, double
assignments (claims) and double services (truth), and per class what was claimed and
serviced; then mean, min and max of the completion times and the mixed team's lift over
the uniform one. Run it alone on the machine (each run is a real swarm):

    python bench/hetero.py --seeds 1 2 3 4 5
    python bench/hetero.py --seeds 1 2 3 4 5 --agents 24 --json hetero.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TEAMS = (("mixed", "hetero"), ("uniform", "hetero_uniform"))


def run(args, scenario: str, seed: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix=f"hetero-{scenario}-"))
    summary = tmp / "summary.json"
    cmd = [sys.executable, "-m", "world", "--agents", str(args.agents), "--scenario", scenario,
           "--no-record", "--no-progress", "--seed", str(seed), "--log-dir", str(tmp),
           "--listen", f"tcp/127.0.0.1:{args.port}", "--run", f"hetb{os.getpid() % 10000}",
           "--summary", str(summary)]
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       timeout=300)
    if p.returncode != 0 or not summary.exists():
        return {"error": f"rc {p.returncode}: {p.stderr.decode()[-500:]}"}
    s = json.loads(summary.read_text())
    a = s.get("allocation", {})
    done = a.get("all_serviced_s")
    return {"tasks": a.get("tasks"), "serviced": a.get("serviced"),
            "completion_s": done,
            "tasks_per_min": round(60 * a["serviced"] / done, 2) if done else None,
            "capability_violations": a.get("capability_violations"),
            "double_assigned": a.get("double_assigned"),
            "double_serviced": a.get("double_serviced"),
            "by_class": a.get("by_class"),
            "collisions": s.get("collisions", {}).get("agent_agent"),
            "radio_p99_ms": (s.get("radio", {}).get("latency_ms") or {}).get("p99"),
            "rtf": s.get("real_time_factor"), "wall_s": round(time.monotonic() - t0, 1)}


def spread(xs) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    return f"{statistics.mean(xs):.1f} (min {min(xs):.1f}, max {max(xs):.1f}, n={len(xs)})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--port", type=int, default=7690)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows: dict[str, dict[int, dict]] = {team: {} for team, _ in TEAMS}
    for seed in args.seeds:
        for team, scenario in TEAMS:
            r = rows[team][seed] = run(args, scenario, seed)
            print(f"{team:8s} seed {seed}: " + (r["error"] if "error" in r else
                  f"serviced {r['serviced']}/{r['tasks']} at {r['completion_s']} s, "
                  f"{r['tasks_per_min']} tasks/min, violations {r['capability_violations']}, "
                  f"double assigned/serviced {r['double_assigned']}/{r['double_serviced']}, "
                  f"collisions {r['collisions']}, radio p99 {r['radio_p99_ms']} ms, "
                  f"rtf {r['rtf']}, by class {json.dumps(r['by_class'])}"), flush=True)
    print("\n| team | completion s, mean (min, max) | tasks/min | violations | "
          "double assigned / serviced | all serviced |")
    print("|---|---|---|---|---|---|")
    for team, _ in TEAMS:
        rs = [r for r in rows[team].values() if "error" not in r]
        print(f"| {team} | {spread(r['completion_s'] for r in rs)} | "
              f"{spread(r['tasks_per_min'] for r in rs)} | "
              f"{sum(r['capability_violations'] or 0 for r in rs)} | "
              f"{sum(r['double_assigned'] or 0 for r in rs)} / "
              f"{sum(r['double_serviced'] or 0 for r in rs)} | "
              f"{sum(1 for r in rs if r['serviced'] == r['tasks'])}/{len(rs)} |")
    lifts = []
    for seed in args.seeds:
        m, u = rows["mixed"].get(seed, {}), rows["uniform"].get(seed, {})
        if m.get("completion_s") and u.get("completion_s"):
            lifts.append(100 * (1 - m["completion_s"] / u["completion_s"]))
    if lifts:
        print(f"\ncompletion time lower by {statistics.mean(lifts):.1f} % on the mean over "
              f"{len(lifts)} seeds (per seed min {min(lifts):.1f}, max {max(lifts):.1f}); "
              f"target >= 20 %")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "lift_pct": lifts}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
