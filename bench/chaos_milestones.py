"""Fault milestones, measured: crash k of 12, hang/restart detection, Byzantine liars against
the plain mean and W-MSR, and the 100,000-message fuzz flood. Prints a table (and --json).

Every row is a real run: ``python -m world`` with its agents and ``--chaos PLAN`` (the faults
process), secure bus, as a user would start it. Run it alone on the machine:

    flock /tmp/swarm-heavy.lock python bench/chaos_milestones.py --port 7660
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OPEN = str(ROOT / "examples" / "chaos" / "scenarios" / "open.toml")


def plan_text(seed: int, faults: list[dict]) -> str:
    def val(v):
        return json.dumps(v) if not isinstance(v, bool) else str(v).lower()
    out = [f"seed = {seed}"]
    for f in faults:
        out.append("[[fault]]")
        out += [f"{k} = {val(v)}" for k, v in f.items()]
    return "\n".join(out) + "\n"


def run(args, name: str, faults: list[dict], duration: float, consensus: str = "mean",
        F: int = 0, noise: str = "actuation", scenario: str = OPEN, n: int = 12) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix=f"chaosbench-{name}-"))
    plan = tmp / "plan.toml"
    plan.write_text(plan_text(args.seed, faults))
    summary = tmp / "summary.json"
    agent = ["--consensus", consensus, "--F", str(F), "--noise", noise]
    cmd = [sys.executable, "-m", "world", "--agents", str(n), "--scenario", scenario,
           "--duration", str(duration), "--no-record", "--no-progress", "--seed",
           str(args.seed), "--listen", f"tcp/127.0.0.1:{args.port}", "--run",
           f"fltb{name}{os.getpid() % 10000}", "--chaos", str(plan), "--summary", str(summary),
           *[f"--agent-arg={a}" for a in agent]]
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       timeout=duration + 120)
    if p.returncode != 0 or not summary.exists():
        return {"name": name, "error": f"rc {p.returncode}: {p.stderr.decode()[-500:]}"}
    s = json.loads(summary.read_text())
    s["_wall"] = round(time.monotonic() - t0, 1)
    return s


def row(name, s, n, k, F, consensus, noise="actuation") -> dict:
    if "error" in s:
        return {"fault": name, "error": s["error"]}
    hop = s.get("honest_order_parameter", {})
    det = s.get("faults", {}).get("detected", [])
    lat = [d["latency_s"] for d in det if d.get("latency_s") is not None
           and d["kind"] in ("crash", "hang")]
    nlat = [d["neighbour_latency_s"] for d in det if d.get("neighbour_latency_s") is not None
            and d["kind"] in ("crash", "hang")]
    byz = s.get("byzantine", {})
    return {"fault": name, "n": n, "k": k, "F": F, "consensus": consensus, "noise": noise,
            "honest_final": hop.get("final"), "honest_steady": hop.get("steady_mean"),
            "heading_shift_rad": byz.get("heading_shift_rad"),
            "detect_max_s": max(lat) if lat else None,
            "neighbour_detect_max_s": max(nlat) if nlat else None,
            "alive_end": s.get("agents_alive_end"), "completed": s.get("duration_s"),
            "rejected": {k: s.get("rejected", {}).get(k) for k in
                         ("malformed", "spoofed", "unauthorized", "overflow")},
            "fuzz_sent": s.get("faults", {}).get("fuzz_sent"),
            "rtf": s.get("real_time_factor")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", type=int, default=7660)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--only", default="crash,hang,byz,fuzz",
                    help="comma list of parts: crash, hang, byz, fuzz")
    args = ap.parse_args()
    parts = set(args.only.split(","))
    rows = []

    def add(r):
        rows.append(r)
        print(json.dumps(r), flush=True)

    if "crash" in parts:     # k of 12 SIGKILLed at random times in [5, 17] s, 25 s runs
        for k in range(1, 6):
            s = run(args, f"crash{k}", [{"kind": "crash", "at": 5.0, "count": k,
                                         "spread": 12.0}], 25.0, "mean", 0, "state",
                    scenario="flock")
            add(row("crash", s, 12, k, 0, "mean", "state"))
    if "hang" in parts:      # 3 hung 3 s at random times, 2 restarted
        s = run(args, "hang", [{"kind": "hang", "at": 4.0, "count": 3, "spread": 6.0,
                                "duration": 3.0},
                               {"kind": "restart", "at": 6.0, "count": 2, "spread": 6.0}],
                20.0, "wmsr", 1)
        add(row("hang3+restart2", s, 12, 3, 1, "wmsr"))
        if "error" not in s:
            for d in s["faults"]["detected"]:
                print("   ", json.dumps(d))
    if "byz" in parts:
        liars = [3, 9, 6, 0]
        cases = []
        for k in (1, 2):
            for method, F in (("mean", 0), ("wmsr", k)):
                cases.append(("fixed", k, method, F, "actuation"))
        for strat in ("random", "drift", "collude", "position"):
            for method, F in (("mean", 0), ("wmsr", 2)):
                cases.append((strat, 2, method, F, "actuation"))
        cases += [("fixed", 3, "wmsr", 3, "actuation"), ("fixed", 4, "wmsr", 4, "actuation"),
                  ("fixed", 2, "median", 0, "actuation"), ("fixed", 2, "wmsr", 2, "state")]
        for strat, k, method, F, noise in cases:
            faults = [{"kind": "byzantine", "at": 3.0, "agents": liars[:k], "strategy": strat}]
            s = run(args, f"byz{strat}{k}{method}{noise[0]}", faults, 20.0, method, F, noise)
            add(row(f"byzantine {strat}", s, 12, k, F, method, noise))
        # the honest-only reference: the same two agents simply leave at onset
        s = run(args, "honestonly", [{"kind": "crash", "at": 3.0, "agents": [3, 9]}], 20.0,
                "wmsr", 2)
        r = row("honest-only (2 leave)", s, 12, 2, 2, "wmsr")
        if "error" not in s:
            hs = s["honest_order_parameter"]["heading_series"]
            at3 = [h for t, h in hs if t >= 3.0]
            if at3:
                d = math.atan2(math.sin(hs[-1][1] - at3[0]), math.cos(hs[-1][1] - at3[0]))
                r["heading_shift_rad"] = round(abs(d), 4)
        add(r)
    if "fuzz" in parts:
        s = run(args, "fuzz", [{"kind": "fuzz", "at": 3.0, "messages": 100000,
                                "rate": 20000}], 15.0, "wmsr", 1)
        add(row("fuzz 100k", s, 12, 0, 1, "wmsr"))

    print()
    print("| fault | n | k | F | consensus | noise | honest order final / steady | heading "
          "shift rad | detect max s (liveliness / neighbours) | alive end | notes |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['fault']} | error: {r['error'][:80]} |")
            continue
        notes = ""
        if r["fuzz_sent"]:
            rj = r["rejected"]
            notes = (f"sent {r['fuzz_sent']}, rejected malformed {rj['malformed']} + spoofed "
                     f"{rj['spoofed']} + overflow {rj['overflow']}")
        print(f"| {r['fault']} | {r['n']} | {r['k']} | {r['F']} | {r['consensus']} | "
              f"{r['noise']} | {r['honest_final']} / {r['honest_steady']} | "
              f"{r['heading_shift_rad']} | {r['detect_max_s']} / {r['neighbour_detect_max_s']} | "
              f"{r['alive_end']} | {notes} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
