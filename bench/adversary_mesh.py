"""Allocation and map liars against the real process mesh, hardened and not: every row is a
``python -m world --chaos PLAN`` run with its agent and faults processes on the secure bus.

- allocation: examples/chaos/scenarios/mission_liars.toml (12 agents, 12 tasks) with
  examples/chaos/alloc_liars.toml (two ``grab`` liars): today's shell, the own-bundle settle
  rule alone (``settle_on_bundle``), and every claim check on (which implies that rule);
- maps: world/scenarios/mapping.toml with examples/chaos/map_liars.toml (three ``invert``
  liars), plain and robust fusion.

Prints one line per run and the table rows (and --json). Run it alone on the machine:

    python bench/adversary_mesh.py --seeds 1 2 3 --port 7670
    python bench/adversary_mesh.py --seeds 1 2 3 --port 7670 --no-liars    # the reference
    python bench/adversary_mesh.py --curve grab --ks 0 1 2 3 4 5 --seeds 1  # k liars of 12
    python bench/adversary_mesh.py --curve invert --ks 0 1 3 5 --seeds 1    # map liars

``--curve STRATEGY`` runs k = ``--ks`` liars of that strategy (ids 3, 8, 1, 10, 5 in that
order, joining at 0.5 s), unhardened and hardened (for ``invert``: plain and robust
fusion), and prints the curve: honest tasks serviced (or honest map error) against k.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHAOS = ROOT / "examples" / "chaos"
GUARDS = ("guard_progress", "guard_damping", "guard_plausible")


def variant(base: Path, params: dict, tmp: Path) -> Path:
    """``base`` with ``params`` added under its [params] table."""
    lines = "".join(f"{k} = {str(v).lower()}\n" for k, v in params.items())
    out = tmp / base.name
    out.write_text(base.read_text().replace("[params]\n", "[params]\n" + lines, 1))
    return out


def run(args, name: str, scenario: Path, plan: Path, seed: int, duration: float) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix=f"advbench-{name}-"))
    summary = tmp / "summary.json"
    cmd = [sys.executable, "-m", "world", "--agents", "12", "--scenario", str(scenario),
           "--duration", str(duration), "--no-record", "--no-progress", "--seed", str(seed),
           "--listen", f"tcp/127.0.0.1:{args.port}", "--run", f"advb{os.getpid() % 10000}",
           "--chaos", str(plan), "--summary", str(summary)]
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       timeout=duration + 120)
    if p.returncode != 0 or not summary.exists():
        return {"error": f"rc {p.returncode}: {p.stderr.decode()[-500:]}"}
    s = json.loads(summary.read_text())
    s["_wall"] = round(time.monotonic() - t0, 1)
    return s


LIARS = (3, 8, 1, 10, 5)


def plan_with(tmp: Path, strategy: str, k: int, bid: str | None) -> Path:
    """A chaos plan with k liars of ``strategy`` (none for k = 0)."""
    p = tmp / f"plan-{strategy}-{k}.toml"
    text = "seed = 14\n"
    if k:
        text += (f'[[fault]]\nkind = "byzantine"\nat = 0.5\nagents = {list(LIARS[:k])}\n'
                 f'strategy = "{strategy}"\n' + (f'bid = "{bid}"\n' if bid else ""))
    p.write_text(text)
    return p


def curve(args) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="advcurve-"))
    maps = args.curve == "invert"
    base = ROOT / "world" / "scenarios" / "mapping.toml" if maps else \
        CHAOS / "scenarios" / "mission_liars.toml"
    (tmp / "h").mkdir()
    shells = [("robust" if maps else "hardened",
               variant(base, {"map_robust": True} if maps else dict.fromkeys(GUARDS, True),
                       tmp / "h")), ("plain", base)]
    shells = [sh for sh in shells if args.only is None or args.only in sh[0]]
    if not shells:
        raise SystemExit(f"--only {args.only!r}: no shell of the curve is named so")
    bid = None if maps else args.bid
    rows = []
    for k in args.ks:
        plan = plan_with(tmp, args.curve, k, bid)
        for shell, sc in shells:
            for seed in args.seeds:
                dur = 30.0 if maps else 40.0      # the same time for both shells
                s = run(args, f"{args.curve}-{k}-{shell}", sc, plan, seed, dur)
                r = {"strategy": args.curve, "bid": bid, "k": k, "shell": shell, "seed": seed}
                if "error" in s:
                    # a failed run is counted, as the worst outcome, never left out
                    print(f"k={k} {shell} seed {seed}: {s['error']}", flush=True)
                    r.update(error=s["error"], error_honest=1.0, honest_serviced=0,
                             honest_tasks=12 - k, double_serviced=0)
                    rows.append(r)
                    continue
                r["adversaries"] = [a["agent"] for a in s["faults"]["adversaries"]]
                if maps:
                    m = s["mapping"]
                    r.update(error_honest=m["error_honest"], error_all=m["error"])
                else:
                    a = s["allocation"]
                    r.update(honest_serviced=a["honest_serviced"], honest_tasks=a["honest_tasks"],
                             double_serviced=a["double_serviced"], guard=a.get("guard"),
                             false_bans=a.get("false_bans"), liar_bans=a.get("liar_bans"))
                rows.append(r)
                print(json.dumps(r), flush=True)
    what = "honest map error" if maps else "honest tasks serviced / honest tasks"
    print("\n| k of 12 | " + " | ".join(f"{sh}: {what}" for sh, _ in shells) + " |")
    print("|---" * (len(shells) + 1) + "|")
    for k in args.ks:
        cells = []
        for shell, _ in shells:
            rs = [r for r in rows if r["k"] == k and r["shell"] == shell]
            cells.append(", ".join(("failed" if "error" in r else
                                    f"{r['error_honest']:.4f}" if maps else
                                    f"{r['honest_serviced']}/{r['honest_tasks']}"
                                    f" ({r['double_serviced']} double)") for r in rs) or "-")
        print("| " + " | ".join([str(k), *cells]) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--port", type=int, default=7670)
    ap.add_argument("--only", default=None, metavar="TEXT",
                    help="only the cases whose name contains TEXT (alloc, map, bundle, ...; with "
                         "--curve: the shells, hardened, plain, robust)")
    ap.add_argument("--no-liars", action="store_true",
                    help="the same runs under an empty plan: the reference without liars")
    ap.add_argument("--json", default=None)
    ap.add_argument("--curve", default=None, choices=("grab", "flip", "forge", "squat", "ghost", "invert"),
                    help="k liars of this strategy against both shells (see above)")
    ap.add_argument("--ks", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--bid", default="max", choices=("max", "plausible", "lock"))
    args = ap.parse_args()
    if args.curve:
        return curve(args)
    tmp = Path(tempfile.mkdtemp(prefix="advbench-"))
    empty = tmp / "empty.toml"
    empty.write_text("seed = 0\n")
    alloc = CHAOS / "scenarios" / "mission_liars.toml"
    maps = ROOT / "world" / "scenarios" / "mapping.toml"
    for d in ("h", "b", "r"):
        (tmp / d).mkdir()
    cases = [("alloc plain", alloc, CHAOS / "alloc_liars.toml", 25.0),
             ("alloc bundle rule", variant(alloc, {"settle_on_bundle": True}, tmp / "b"),
              CHAOS / "alloc_liars.toml", 25.0),
             ("alloc hardened", variant(alloc, dict.fromkeys(GUARDS, True), tmp / "h"),
              CHAOS / "alloc_liars.toml", 40.0),
             ("map plain", maps, CHAOS / "map_liars.toml", 30.0),
             ("map robust", variant(maps, {"map_robust": True}, tmp / "r"),
              CHAOS / "map_liars.toml", 30.0)]
    cases = [c for c in cases if args.only is None or args.only in c[0]]
    if args.no_liars:
        cases = [(f"{name} (no liars)", sc, empty, dur) for name, sc, _, dur in cases]
    rows = []
    for name, sc, plan, dur in cases:
        for seed in args.seeds:
            s = run(args, name.replace(" ", "-"), sc, plan, seed, dur)
            if "error" in s:
                # counted as a failed run in the rows and the JSON, never left out
                print(f"{name} seed {seed}: {s['error']}", flush=True)
                rows.append({"case": name, "seed": seed, "error": s["error"]})
                continue
            r = {"case": name, "seed": seed, "wall_s": s["_wall"], "sim_s": s["duration_s"],
                 "adversaries": [a["agent"] for a in s["faults"]["adversaries"]]}
            if name.startswith("alloc"):
                a = s["allocation"]
                r.update(honest_serviced=a["honest_serviced"], honest_tasks=a["honest_tasks"],
                         all_serviced_s=a["all_serviced_s"], double_serviced=a["double_serviced"],
                         guard=a.get("guard"), hardening=a["hardening"])
            else:
                m = s["mapping"]
                r.update(robust=m["robust"], error_honest=m["error_honest"],
                         error_honest_mean=m["error_honest_mean"], error_all=m["error"],
                         observed=m["observed_fraction"])
            rows.append(r)
            print(json.dumps(r), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
