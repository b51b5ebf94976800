"""The dispatch mission's controllers side by side, in-process (``python -m inproc``: the
world core, the broker core and the real agent behaviours in lockstep, as fast as the CPU
allows), with paired statistics against the tuned scripted swarm.

    python bench/dispatch_inproc.py                        # seeds 1-5 and 9001-9005
    python bench/dispatch_inproc.py --seeds 9001-9010 --controllers scripted policy
    python bench/dispatch_inproc.py --scenario learn/scenarios/service.toml --seeds 9001-9005 \
        --out learn/eval/service_inproc                    # the static service task
    python bench/dispatch_inproc.py --scenario learn/scenarios/service.toml --seeds 9001-9005 \
        --where mesh --out learn/eval/service_mesh         # the same as real processes

Why in-process: a mesh run of this mission is 150 s of real time, so ten seeds of three
controllers is over an hour; in-process the same agents' code flies a seed in about 40 s,
two at a time. It is not the mesh (no Zenoh, no real radio timing): ``python -m learn eval``
measures that, and the gap between the two is the in-process-vs-mesh figure in
docs/MILESTONES.md (``--where mesh`` runs these rows as ``python -m world``, one at a time,
in real time). Besides J it reports on how many runs every task was serviced, and when (a
run that did not finish counts at its end, never left out). A failed run counts as J = 0,
never dropped. Runs are cached by scenario bytes, policy bytes, controller and seed
(``learn/runs.py``), so the report resumes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from learn.evaluate import seed_list  # noqa: E402
from learn.runs import Cache, Runner, RunSpec  # noqa: E402
from learn.stats import describe, paired  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="learn/scenarios/dispatch.toml")
    p.add_argument("--policy", default="learn/policies/dispatch.npz")
    p.add_argument("--seeds", default="1-5,9001-9005")
    p.add_argument("--controllers", nargs="+", default=["scripted", "teacher", "policy"],
                   choices=("scripted", "teacher", "policy"))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--where", default="inproc", choices=("inproc", "mesh"))
    p.add_argument("--cache", default="runs/tune/cache.jsonl")
    p.add_argument("--out", default="learn/eval/dispatch_inproc")
    a = p.parse_args(argv)
    seeds = seed_list(a.seeds)
    runner = Runner(Cache(a.cache), "runs/tune", workers=a.workers)

    def spec(ctrl, s):
        return RunSpec(a.scenario, s, ctrl, policy=a.policy if ctrl == "policy" else "",
                       where=a.where)
    runner.run([spec(c, s) for c in a.controllers for s in seeds])
    per = {}
    for c in a.controllers:
        res = {s: runner.cache.get(spec(c, s)) for s in seeds}
        per[c] = {"J": {s: (0.0 if r is None or "error" in r or r.get("J") is None
                            else float(r["J"])) for s, r in res.items()},
                  "failed": [s for s, r in res.items() if r is None or "error" in r],
                  "aa": [r.get("collisions_aa") for r in res.values() if r],
                  "wait": [r.get("wait_p50_s") for r in res.values() if r],
                  # when every task was serviced; an unfinished (or failed) run at its end
                  "all": [(r.get("all_serviced_s") if r and "error" not in r else None,
                           (r or {}).get("duration_s")) for r in res.values()]}
    out = {"scenario": a.scenario, "policy": a.policy, "seeds": seeds, "rows": {}}
    lines = ["| controller | J mean [95 % CI] | median | min-max | vs scripted, paired "
             "[95 % CI] | ahead / behind | a-a contacts per run | wait p50 s (median) "
             "| all serviced | time to all serviced s, median (min, max) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in a.controllers:
        d = describe(list(per[c]["J"].values()))
        row = {"J": d, "per_seed": per[c]["J"], "failed": per[c]["failed"],
               "collisions_aa_mean": (sum(x or 0 for x in per[c]["aa"]) / len(per[c]["aa"])
                                      if per[c]["aa"] else None)}
        cmp = "-"
        ahead = "-"
        if c != "scripted" and "scripted" in per:
            pr = paired(per[c]["J"], per["scripted"]["J"])
            row["vs_scripted"] = pr
            cmp = f"{pr['mean_diff']:+.3f} {pr['ci']} ({pr['relative']:+.1%})"
            ahead = f"{pr['ahead']} / {pr['behind']}"
        if c == "policy" and "teacher" in per:
            row["vs_teacher"] = paired(per[c]["J"], per["teacher"]["J"])
        done = [t for t, _ in per[c]["all"] if t is not None]
        ends = sorted(t if t is not None else (end or float("nan")) for t, end in per[c]["all"])
        row["all_serviced"] = {"runs": len(done), "of": len(seeds),
                               "time_s": [t for t, _ in per[c]["all"]]}
        out["rows"][c] = row
        waits = sorted(w for w in per[c]["wait"] if w is not None)
        when = (f"{ends[len(ends) // 2]:.1f} ({ends[0]:.1f}, {ends[-1]:.1f})"
                + (" (unfinished runs at their end)" if len(done) < len(ends) else "")) \
            if ends else "-"
        lines.append(f"| {c} | {d['mean']} {d['ci']} | {d['median']} | {d['min']}-{d['max']} "
                     f"| {cmp} | {ahead} | {row['collisions_aa_mean']} | "
                     f"{waits[len(waits) // 2] if waits else None} | {len(done)}/{len(seeds)} "
                     f"| {when} |")
    if "vs_teacher" in out["rows"].get("policy", {}):
        pt = out["rows"]["policy"]["vs_teacher"]
        lines.append(f"\nlearned vs its teacher, paired: {pt['mean_diff']:+.3f} {pt['ci']} "
                     f"(ahead on {pt['ahead']}, behind on {pt['behind']} of {pt['seeds']})")
    where = "in-process" if a.where == "inproc" else "mesh (python -m world, real time)"
    lines.append(f"\nseeds {a.seeds}, {where}, {a.scenario}, policy {a.policy}")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out + ".json").write_text(json.dumps(out, indent=1))
    Path(a.out + ".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
