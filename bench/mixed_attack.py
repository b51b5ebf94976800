"""The mixed attack in the real process mesh: heading liars and allocation liars at once
(examples/chaos/mixed_liars.toml: one `fixed` and one `collude` heading liar, two `grab`
allocation liars), on the short chaos mission (examples/chaos/scenarios/mission_liars.toml)
with a flock phase long enough to settle (``flock_s`` 10 s, service from 14 s on).

Two shells: today's (mean consensus, no claim checks) and the hardened one (W-MSR with
F = 2, every claim check on), each also without liars (the reference). Per run it prints the
honest agents' order parameter over the second half of the flock phase (from truth, liars
left out), the honest tasks serviced, and the liars the faults process made. The two heading
liars push different headings (a stubborn offset and a colluders' value), so a flock that
listens to them cannot align: the order parameter shows the attack. (The honest heading
itself is no measure here: the liars join while headings are still random, and respawning
four agents alone changes where an unattacked flock would settle.) Run it alone on the
machine:

    python bench/mixed_attack.py --seeds 1 2 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHAOS = ROOT / "examples" / "chaos"
FLOCK_S, SERVICE_AFTER, DURATION = 10.0, 14.0, 45.0
GUARDS = ("guard_progress", "guard_damping", "guard_plausible")


def scenario(tmp: Path, hardened: bool) -> Path:
    base = (CHAOS / "scenarios" / "mission_liars.toml").read_text()
    lines = base.splitlines()
    out = []
    for line in lines:
        key = line.split("=")[0].strip()
        if key == "flock_s":
            line = f"flock_s = {FLOCK_S}"
        elif key == "service_after":
            line = f"service_after = {SERVICE_AFTER}"
        elif key == "duration":
            line = f"duration = {DURATION}"
        out.append(line)
        if line.strip() == "[params]" and hardened:
            out += [f"{g} = true" for g in GUARDS]
    p = tmp / ("mission_mixed_hardened.toml" if hardened else "mission_mixed.toml")
    p.write_text("\n".join(out) + "\n")
    return p


def flock_heading(s: dict) -> float | None:
    """The honest agents' circular-mean heading (truth) at the end of the flock phase."""
    hs = (s.get("honest_order_parameter") or {}).get("heading_series") or []
    hs = [h for t, h in hs if t <= FLOCK_S]
    return hs[-1] if hs else None


def honest_flock_order(s: dict) -> float | None:
    """Mean honest order parameter over the second half of the flock phase."""
    series = (s.get("honest_order_parameter") or {}).get("series") or []
    xs = [o for t, o in series if FLOCK_S / 2 <= t <= FLOCK_S]
    return round(statistics.mean(xs), 4) if xs else None


def run(args, hardened: bool, seed: int, tmp: Path, liars: bool = True) -> dict:
    summary = tmp / f"summary-{int(hardened)}-{int(liars)}-{seed}.json"
    consensus = ["--agent-arg=--consensus", "--agent-arg=wmsr", "--agent-arg=--F",
                 "--agent-arg=2"] if hardened else []
    cmd = [sys.executable, "-m", "world", "--agents", "12",
           "--scenario", str(scenario(tmp, hardened)), "--chaos",
           str(CHAOS / "mixed_liars.toml" if liars else empty_plan(tmp)), "--no-record", "--no-progress", "--seed", str(seed),
           "--listen", f"tcp/127.0.0.1:{args.port}", "--run", f"mixb{os.getpid() % 10000}",
           "--log-dir", str(tmp), "--summary", str(summary), *consensus]
    p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       timeout=DURATION + 150)
    if p.returncode != 0 or not summary.exists():
        return {"error": f"rc {p.returncode}: {p.stderr.decode()[-500:]}"}
    s = json.loads(summary.read_text())
    a = s["allocation"]
    return {"shell": "hardened (W-MSR F=2 + claim checks)" if hardened else "plain (mean)",
            "liars": liars, "seed": seed, "honest_flock_order": honest_flock_order(s),
            "flock_heading": flock_heading(s),
            "flock_order_all": (s.get("consensus") or {}).get("order_parameter"),
            "honest_serviced": a["honest_serviced"], "honest_tasks": a["honest_tasks"],
            "double_serviced": a["double_serviced"],
            "adversaries": [[x["agent"], x["strategy"]] for x in s["faults"]["adversaries"]]}


def empty_plan(tmp: Path) -> Path:
    p = tmp / "empty.toml"
    p.write_text("seed = 0\n")
    return p





def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--port", type=int, default=7710)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="mixedattack-"))
    rows = []
    for seed in args.seeds:
        for hardened in (False, True):
            ref = run(args, hardened, seed, tmp, liars=False)
            r = run(args, hardened, seed, tmp)
            if "error" not in r and "error" not in ref:
                r["reference"] = {k: ref[k] for k in ("honest_flock_order", "honest_serviced",
                                                      "honest_tasks", "double_serviced")}
            rows.append(r)
            print(json.dumps(r), flush=True)
    print("\n| shell | honest order, 2nd half of the flock phase (per seed; no liars) | "
          "honest tasks serviced (per seed; no liars) | double services |")
    print("|---|---|---|---|")
    for shell in ("plain (mean)", "hardened (W-MSR F=2 + claim checks)"):
        rs = [r for r in rows if r.get("shell") == shell and "reference" in r]
        orders = ", ".join(f"{r['honest_flock_order']} ({r['reference']['honest_flock_order']})"
                           for r in rs)
        served = ", ".join(f"{r['honest_serviced']}/{r['honest_tasks']} "
                           f"({r['reference']['honest_serviced']})" for r in rs)
        doubles = ", ".join(f"{r['double_serviced']} ({r['reference']['double_serviced']})"
                            for r in rs)
        print(f"| {shell} | {orders} | {served} | {doubles} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
