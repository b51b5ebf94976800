"""The mission under k of n failures: crashes, hangs and radio partitions at random times in
its service phase, k = 0.. over seeds. Every row is a whole swarm run with a chaos plan,
in-process by default (``python -m inproc``: the agents' real code on a simulated clock,
deterministic per seed) or with ``--real`` as real processes (``python -m world``).

Per k it prints the tasks serviced of those the survivors can still do (a task serviced
before its claimant died counts; one only a dead class could do does not), the runs with
every such task serviced, the time to all serviced (an unfinished run counts at the run's
end, as a failure: never left out of the mean), the re-auction latency (from the fault to
the first claim of an orphaned task by another agent, read off the radio by the world;
pooled p50 / p99 over the seeds), double services (and how many of them the later
servicer could not have known of: mesh/tasks.py unknowable_doubles), false bans, agents
stuck at the end;
then the largest k at which every task was serviced on every seed.

    python bench/mission_faults.py --kind crash --ks 0..6 --seeds 1 2 3 4 5
    python bench/mission_faults.py --kind hang --ks 0..6 --seeds 1 2 3 4 5
    python bench/mission_faults.py --kind partition --ks 0..6 --seeds 1 2 3 4 5
    python bench/mission_faults.py --kind crash --scenario hetero --ks 0..4 --seeds 1 2 3
    python bench/mission_faults.py --kind crash --ks 3 --seeds 1 --set silence_s=0 --set lease_s=0
    python bench/mission_faults.py --kind liars --strategy grab --bid plausible --ks 0..5 \
        --scenario mission_hardened --seeds 1 2 3

Faults (``--at``/``--spread`` override the window): ``crash`` = SIGKILL of k random live
agents at uniform times in the window; ``hang`` = SIGSTOP of each for ``--hang-s``, then
SIGCONT; ``partition`` = the radio cuts k random agents off from the rest for
``--hang-s`` (one link cut splitting the swarm, from the window's start); ``liars`` = agents
3, 8, 1, 10, 5 (the first k) respawned at 0.5 s as liars of ``--strategy`` with ``--bid``
(agent/adversary.py; the tasks counted are those an honest survivor can do, serviced by an
honest agent).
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
SCENARIOS = ROOT / "world" / "scenarios"
# the service phase of each scenario (run seconds): where the faults fall by default
WINDOWS = {"mission": (48.0, 10.0), "mission_hardened": (48.0, 10.0), "hetero": (4.0, 8.0),
           "hetero_uniform": (4.0, 8.0)}


def ks_of(text: list[str]) -> list[int]:
    out = []
    for t in text:
        if ".." in t:
            a, b = t.split("..")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(t))
    return out


LIARS = (3, 8, 1, 10, 5)


def plan_text(kind: str, k: int, at: float, spread: float, hang_s: float, seed: int,
              strategy: str = "grab", bid: str | None = None) -> str:
    text = f"seed = {seed}\n"
    if k == 0:
        return text
    if kind == "liars":
        return text + (f'[[fault]]\nkind = "byzantine"\nat = 0.5\nagents = {list(LIARS[:k])}\n'
                       f'strategy = "{strategy}"\n' + (f'bid = "{bid}"\n' if bid else ""))
    if kind == "crash":
        return text + f'[[fault]]\nkind = "crash"\nat = {at}\ncount = {k}\nspread = {spread}\n'
    if kind == "hang":
        return text + (f'[[fault]]\nkind = "hang"\nat = {at}\ncount = {k}\nspread = {spread}\n'
                       f"duration = {hang_s}\n")
    return text + (f'[[fault]]\nkind = "radio"\nat = {at}\ncount = {k}\nduration = {hang_s}\n'
                   f"partition = true\n")


def scenario_file(name: str, sets: list[str], tmp: Path) -> str:
    """The scenario as a user names it, or a copy with ``--set`` keys under [params]."""
    if not sets:
        return name
    src = Path(name) if name.endswith(".toml") else SCENARIOS / f"{name}.toml"
    lines = "".join(f"{kv.split('=', 1)[0].strip()} = {kv.split('=', 1)[1].strip()}\n"
                    for kv in sets)
    out = tmp / src.name
    out.write_text(src.read_text().replace("[params]\n", "[params]\n" + lines, 1))
    return str(out)


def run(args, scenario: str, plan: Path, seed: int, tmp: Path) -> dict:
    summary = tmp / f"summary-{seed}-{plan.stem}.json"
    cmd = [sys.executable, "-m", "world" if args.real else "inproc", "--agents",
           str(args.agents), "--scenario", scenario, "--seed", str(seed), "--no-progress",
           "--chaos", str(plan), "--summary", str(summary)]
    if args.duration:
        cmd += ["--duration", str(args.duration)]
    if args.real:
        cmd += ["--no-record", "--listen", f"tcp/127.0.0.1:{args.port}",
                "--run", f"mfb{os.getpid() % 10000}", "--log-dir", str(tmp)]
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       timeout=900)
    if p.returncode != 0 or not summary.exists():
        return {"error": f"rc {p.returncode}: {p.stderr.decode()[-400:]}"}
    s = json.loads(summary.read_text())
    a = s.get("allocation", {})
    return {"seed": seed, "tasks": a.get("tasks"), "survivor_tasks": a.get("survivor_tasks"),
            "survivor_serviced": a.get("survivor_serviced"), "serviced": a.get("serviced"),
            "all_serviced_s": a.get("all_serviced_s"), "end_s": s.get("duration_s"),
            "crashed": s.get("faults", {}).get("crashed"),
            "orphaned": a.get("orphaned"), "reauctioned": a.get("reauctioned"),
            "latency": (a.get("reauction_latency_s") or {}).get("values", []),
            "double_serviced": a.get("double_serviced"), "false_bans": a.get("false_bans"),
            # of those doubles, the ones the later servicer could not have known of
            "doubles_unknowable": (a.get("doubles_untold") or 0) + (a.get("doubles_presumed_gone")
                                                                     or 0),
            "liar_bans": a.get("liar_bans"),
            "adversaries": [x["agent"] for x in s.get("faults", {}).get("adversaries", [])],
            "stuck": (s.get("stuck") or {}).get("count"),
            "collisions": (s.get("collisions") or {}).get("agent_agent"),
            "wall_s": round(time.monotonic() - t0, 1)}


def pct(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    return round(xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))], 2)


def done(r) -> bool:
    return "error" not in r and r["survivor_serviced"] == r["survivor_tasks"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=("crash", "hang", "partition", "liars"), default="crash")
    ap.add_argument("--strategy", default="grab", choices=("grab", "flip", "forge", "squat", "ghost"),
                    help="liars: the allocation liars' strategy")
    ap.add_argument("--bid", default=None, choices=("max", "plausible", "lock"),
                    help="liars: their bid (default: the strategy's)")
    ap.add_argument("--ks", nargs="+", default=["0..6"], help="k values: 0 1 2 or 0..6")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--scenario", default="mission")
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--at", type=float, default=None, help="window start, run s")
    ap.add_argument("--spread", type=float, default=None, help="window length, s")
    ap.add_argument("--hang-s", type=float, default=8.0, help="hang / partition length, s")
    ap.add_argument("--duration", type=float, default=None, help="run length (scenario's)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario [params] key for every run (e.g. silence_s=0)")
    ap.add_argument("--real", action="store_true", help="real processes (python -m world)")
    ap.add_argument("--port", type=int, default=7695)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    at, spread = WINDOWS.get(Path(args.scenario).stem, (30.0, 10.0))
    at = args.at if args.at is not None else at
    spread = args.spread if args.spread is not None else spread
    tmp = Path(tempfile.mkdtemp(prefix="mission-faults-"))
    scenario = scenario_file(args.scenario, args.set, tmp)
    rows: dict[int, list[dict]] = {}
    for k in ks_of(args.ks):
        plan = tmp / f"plan-{args.kind}-{k}.toml"
        plan.write_text(plan_text(args.kind, k, at, spread, args.hang_s, seed=100 + k,
                                  strategy=args.strategy, bid=args.bid))
        for seed in args.seeds:
            r = run(args, scenario, plan, seed, tmp)
            r["k"] = k
            rows.setdefault(k, []).append(r)
            print(json.dumps(r), flush=True)
    where = "real processes" if args.real else "in-process"
    what = (f"liars {args.strategy}" + (f" ({args.bid})" if args.bid else "")
            + ", agents " + ", ".join(map(str, LIARS)) + " in that order from 0.5 s"
            if args.kind == "liars" else f"{args.kind}, faults at {at}..{at + spread} s")
    print(f"\n{what}, {args.scenario}, {args.agents} agents, {where}, seeds {args.seeds}"
          + (f", set {args.set}" if args.set else ""))
    print("| k | serviced of survivors' tasks, per seed | all serviced | time to all "
          "serviced s, mean (min, max) | re-auction latency s p50 / p99 (n) | double "
          "services (of them unknowable) | false bans | liar bans | stuck |")
    print("|---|---|---|---|---|---|---|---|---|")
    best = None
    for k, rs in rows.items():
        ok = [r for r in rs if "error" not in r]
        # an unfinished run counts at its end: a lower bound on its time, flagged as failed
        times = [r["all_serviced_s"] if done(r) else r["end_s"] for r in ok]
        lat = [x for r in ok for x in r["latency"]]
        n_done = sum(1 for r in ok if done(r))
        failed = len(rs) - n_done
        cells = ", ".join("error" if "error" in r else
                          f"{r['survivor_serviced']}/{r['survivor_tasks']}" for r in rs)
        print(f"| {k} | {cells} | "
              f"{n_done}/{len(rs)} | "
              + (f"{statistics.mean(times):.1f} ({min(times):.1f}, {max(times):.1f})"
                 + (f", {failed} unfinished counted at the end" if failed else "")
                 if times else "-") + " | "
              f"{pct(lat, 50)} / {pct(lat, 99)} ({len(lat)}) | "
              f"{sum(r['double_serviced'] or 0 for r in ok)} "
              f"({sum(r.get('doubles_unknowable') or 0 for r in ok)}) | "
              f"{sum(r['false_bans'] or 0 for r in ok)} | {sum(r['liar_bans'] or 0 for r in ok)} | "
              f"{sum(r['stuck'] or 0 for r in ok)} |")
        if n_done == len(rs) and (best is None or k == best + 1):
            best = k
    print(f"\nlargest k with every task serviced on every seed (from k = 0 up): {best}")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
