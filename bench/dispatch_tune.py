"""The dispatch mission's calibration and the scripted swarm's sweep, before any training.

    python bench/dispatch_tune.py calibrate   # arrival rate x deadline -> the scripted J
    python bench/dispatch_tune.py sweep       # the scripted swarm's own knobs, one at a time

``calibrate`` flies the scripted swarm (the scenario's mission: CBBA with deadlines, persistent
coverage, ORCA) in-process on training seeds over a grid of arrival rates and deadlines (the
arrivals end one deadline before the horizon, so every task has its whole deadline), and the
dispatch teacher beside it: the mission must leave headroom (scripted J between 0.5 and 0.85)
before anything is trained. ``sweep`` then tunes the scripted swarm's knobs on the chosen
mission by coordinate search (each knob over its values with the others at their best so far,
two passes), so the learned policy is compared with the scripted swarm at its best. Every
figure is a mean over the training seeds with its bootstrap 95 % CI; a failed run counts as
J = 0, never dropped. Runs are cached (learn/runs.py), so a sweep resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from learn.runs import Cache, Runner, RunSpec  # noqa: E402
from learn.stats import describe  # noqa: E402

SCENARIO = "learn/scenarios/dispatch.toml"
HORIZON = 150.0

# the scripted swarm's knobs and the values the sweep tries (the scenario's value first)
KNOBS = {
    "revisit_s": (20.0, 10.0, 40.0),
    "stale_weight": (0.3, 0.0, 1.0),
    "capacity": (2, 1, 3),
    "settle_s": (0.5, 0.2, 1.0),
    "discount": (0.95, 0.9, 0.99),
    "sensor_r": (1.0, 1.5),
}


def js(results) -> list[float]:
    """Per-seed J, a failed run as 0 (counted, not dropped)."""
    return [0.0 if (r is None or "error" in r or r.get("J") is None) else float(r["J"])
            for r in results]


def tuned(a) -> tuple:
    """The sweep's best knobs as overrides (``--tuned SWEEP.json``), or none."""
    if not a.tuned:
        return ()
    return tuple(sorted(json.loads(Path(a.tuned).read_text())["best"].items()))


def calibrate(a, runner: Runner) -> dict:
    seeds = list(range(1, a.seeds + 1))
    rows = []
    specs = []
    knobs = tuned(a)

    def ov_of(rate, dl):          # the arrivals end one deadline before the horizon
        return knobs + (("arrival_rate", rate), ("deadline_s", dl),
                        ("arrival_until_s", HORIZON - dl))
    for rate in a.rates:
        for dl in a.deadlines:
            ov = ov_of(rate, dl)
            for ctrl in ("scripted", "teacher"):
                specs += [RunSpec(SCENARIO, s, ctrl, overrides=ov) for s in seeds]
    runner.run(specs)
    for rate in a.rates:
        for dl in a.deadlines:
            ov = ov_of(rate, dl)
            row = {"arrival_rate": rate, "deadline_s": dl}
            for ctrl in ("scripted", "teacher"):
                res = [runner.cache.get(RunSpec(SCENARIO, s, ctrl, overrides=ov)) for s in seeds]
                row[ctrl] = describe(js(res))
                row[ctrl]["failed"] = sum(1 for r in res if r is None or "error" in r)
                row[ctrl]["arrived_mean"] = round(sum((r or {}).get("arrived") or 0
                                                      for r in res) / len(res), 1)
            rows.append(row)
    out = {"scenario": SCENARIO, "seeds": seeds, "horizon_s": HORIZON, "rows": rows,
           "knobs": dict(knobs)}
    lines = ["| arrival rate /s | deadline s | tasks arrived | scripted J (95 % CI) | "
             "teacher J (95 % CI) |", "|---|---|---|---|---|"]
    for r in rows:
        s, t = r["scripted"], r["teacher"]
        lines.append(f"| {r['arrival_rate']} | {r['deadline_s']} | {s['arrived_mean']} | "
                     f"{s['mean']} ({s['ci']}) | {t['mean']} ({t['ci']}) |")
    return out, "\n".join(lines)


def sweep(a, runner: Runner) -> dict:
    seeds = list(range(1, a.seeds + 1))
    best = {k: v[0] for k, v in KNOBS.items()}
    trace = []

    def score(cfg):
        ov = tuple(sorted(cfg.items()))
        res = runner.run([RunSpec(SCENARIO, s, "scripted", overrides=ov) for s in seeds])
        return describe(js(res))
    base = score(best)
    trace.append({"knobs": dict(best), "J": base})
    for p in range(a.passes):
        for knob, values in KNOBS.items():
            scored = []
            for v in values:
                cfg = {**best, knob: v}
                d = score(cfg)
                scored.append((d["mean"] if d["mean"] is not None else -1.0, v, d))
                trace.append({"pass": p, "knob": knob, "value": v, "knobs": cfg, "J": d})
            top = max(scored, key=lambda x: x[0])
            best[knob] = top[1]
    final = score(best)
    out = {"scenario": SCENARIO, "seeds": seeds, "best": best, "best_J": final,
           "start_J": base, "trace": trace}
    lines = ["| knob | values tried (mean J over the training seeds) | chosen |",
             "|---|---|---|"]
    for knob, values in KNOBS.items():
        cells = []
        for v in values:
            hits = [t for t in trace if t.get("knob") == knob and t["value"] == v]
            if hits:
                cells.append(f"{v}: {hits[-1]['J']['mean']}")
        lines.append(f"| {knob} | {', '.join(cells)} | {best[knob]} |")
    lines.append(f"\nscripted J: start {base['mean']} ({base['ci']}) -> tuned {final['mean']} "
                 f"({final['ci']}) over seeds {seeds}")
    return out, "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("calibrate", "sweep"))
    p.add_argument("--rates", type=float, nargs="+", default=[0.25, 0.35, 0.5])
    p.add_argument("--deadlines", type=float, nargs="+", default=[15.0, 20.0, 30.0])
    p.add_argument("--seeds", type=int, default=3, help="training seeds 1..N")
    p.add_argument("--passes", type=int, default=2)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--cache", default="runs/tune/cache.jsonl")
    p.add_argument("--out", default="learn/eval")
    p.add_argument("--tuned", default=None, metavar="SWEEP.json",
                   help="calibrate: fly the scripted swarm with the sweep's best knobs")
    p.add_argument("--name", default=None, help="output file stem (default dispatch_WHAT)")
    a = p.parse_args(argv)
    runner = Runner(Cache(a.cache), "runs/tune", workers=a.workers)
    res, md = (calibrate if a.what == "calibrate" else sweep)(a, runner)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = a.name or f"dispatch_{a.what}"
    (out / f"{stem}.json").write_text(json.dumps(res, indent=1))
    (out / f"{stem}.md").write_text(md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
