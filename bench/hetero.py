"""A mixed team against a uniform one on the same mission.

Every row is ``--scenario hetero`` (scouts and lifters) or ``--scenario hetero_uniform`` (one
generalist class with the mean of every attribute) on the same seed: same starts, same
tasks; in-process by default (``python -m inproc``: the agents' real code on a simulated
clock), with ``--real`` as real processes (``python -m world``, each run a real swarm: run it
alone on the machine). It prints, per run, when the last task was serviced (the completion
time), tasks serviced per minute of that, capability violations, double assignments
(claims) and double services (truth), agents stuck at the end and per class what was
claimed and serviced; then mean, min and max of the completion times, the mixed team's
lift over the uniform one and on how many seeds it was ahead. A run that leaves a task
undone is a failure: it counts at the run's end (a lower bound on its completion), it is
never left out of a mean, and a seed where the mixed team fails is not a seed it is ahead.

    python bench/hetero.py --seeds 1 2 3 4 5 6 7 8 9 10
    python bench/hetero.py --seeds 1 2 3 4 5 6 7 8 9 10 --agents 24 --json hetero.json
    python bench/hetero.py --seeds 1 2 3 --real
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
    cmd = [sys.executable, "-m", "world" if args.real else "inproc", "--agents",
           str(args.agents), "--scenario", scenario, "--no-progress", "--seed", str(seed),
           "--summary", str(summary)]
    if args.real:
        cmd += ["--no-record", "--log-dir", str(tmp), "--listen",
                f"tcp/127.0.0.1:{args.port}", "--run", f"hetb{os.getpid() % 10000}"]
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       timeout=300)
    if p.returncode != 0 or not summary.exists():
        return {"error": f"rc {p.returncode}: {p.stderr.decode()[-500:]}"}
    s = json.loads(summary.read_text())
    a = s.get("allocation", {})
    done = a.get("all_serviced_s")
    return {"tasks": a.get("tasks"), "serviced": a.get("serviced"),
            "completion_s": done, "end_s": s.get("duration_s"),
            "stuck": (s.get("stuck") or {}).get("count"),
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


def finished(r) -> bool:
    return "error" not in r and r.get("completion_s") is not None


def time_of(r):
    """The completion time, or for a run that left a task undone its end (a failure: a
    lower bound on when it would have finished, never left out)."""
    if "error" in r:
        return None
    return r["completion_s"] if finished(r) else r["end_s"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--port", type=int, default=7690)
    ap.add_argument("--real", action="store_true", help="real processes (python -m world)")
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
    where = "real processes" if args.real else "in-process"
    print(f"\n{args.agents} agents, {where}, seeds {args.seeds}")
    print("\n| team | completion s, mean (min, max) | tasks/min | violations | "
          "double assigned / serviced | all serviced | stuck at the end |")
    print("|---|---|---|---|---|---|---|")
    for team, _ in TEAMS:
        crashed = sum(1 for r in rows[team].values() if "error" in r)
        rs = [r for r in rows[team].values() if "error" not in r]
        failed = sum(1 for r in rs if not finished(r))
        print(f"| {team} | {spread(time_of(r) for r in rs)}"
              + (f", {failed} unfinished counted at the end" if failed else "")
              + (f", {crashed} failed runs (no time; counted as not finished)" if crashed
                 else "") + " | "
              f"{spread(r['tasks_per_min'] for r in rs)} | "
              f"{sum(r['capability_violations'] or 0 for r in rs)} | "
              f"{sum(r['double_assigned'] or 0 for r in rs)} / "
              f"{sum(r['double_serviced'] or 0 for r in rs)} | "
              f"{sum(1 for r in rs if r['serviced'] == r['tasks'])}/{len(rows[team])} | "
              f"{sum(r['stuck'] or 0 for r in rs)} |")
    lifts, ahead, lost = [], 0, []
    for seed in args.seeds:
        m, u = rows["mixed"].get(seed, {}), rows["uniform"].get(seed, {})
        tm, tu = time_of(m), time_of(u)
        if tm is None or tu is None:
            lost.append(seed)            # a failed run: no lift to average, and not ahead
            continue
        lifts.append(100 * (1 - tm / tu))
        ahead += finished(m) and (not finished(u) or tm < tu)
    if lifts:
        print(f"\ncompletion time lower by {statistics.mean(lifts):.1f} % on the mean over "
              f"{len(lifts)} seeds (per seed {', '.join(f'{x:.1f}' for x in lifts)}); "
              f"target >= 20 %; mixed ahead on {ahead} of {len(args.seeds)} seeds"
              + (f" (seeds {lost} failed in a team: not ahead, no lift)" if lost else ""))
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "lift_pct": lifts,
                                               "ahead": ahead}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
