"""``python -m learn eval``: the learned dispatcher against the scripted swarm at its best, in
the twin and in the real mesh, with statistics. Writes a JSON and a markdown table.

Controllers (learn/runs.py): ``scripted`` (the scenario's mission: CBBA with deadlines,
persistent coverage, ORCA, the detour: tuned on training seeds, bench/dispatch_tune.py),
``teacher`` (the scripted rule on the learned actor's observation: the imitation start),
``learned_dr`` and ``learned_nodr`` (the exported actors, with and without domain
randomization). Rows, fast first:

1. twin: every learned controller and the teacher on the held-out twin seeds (the world's
   draws for those seeds: starts, arrivals, radio), deterministic actions, nominal physics;
   and the DR ablation on held-out pseudo-realities (``learn.dr.HELD_OUT``);
2. mesh: ``python -m world`` runs (real processes, real time, recorder on): the headline pair
   (scripted and learned with DR) on ``mesh_seeds``, the teacher and no-DR on
   ``mesh_seeds_small``, the static service task (scripted, the teacher and learned), and
   the edge budget (every agent under a CPU quota of Q cores) for scripted and learned.

For each controller: mean J (= tasks serviced before their deadline / tasks that arrived)
with a bootstrap 95 % CI over seeds, the paired per-seed difference against the scripted
swarm with its CI, collisions and waits; the twin -> mesh drop with its CI; whether the
ranking survives the crossing. Mesh runs are cached by controller, seed and everything they
depend on (learn/runs.py), so ``eval`` resumes where it stopped; a failed run counts as a
failure (J = 0), never dropped.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learn.runs import Cache, Runner, RunSpec
from learn.stats import bootstrap_ci, describe, paired


def seed_list(text: str) -> list[int]:
    """``"9001-9010"`` or ``"1,2,5"`` -> seeds."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            a, b = part.split("-", 1)
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


@dataclass
class EvalArgs:
    """Settings of ``python -m learn eval``."""
    scenario: str = "learn/scenarios/dispatch.toml"
    """the mission (the world and the twin read the same file)"""
    policy: str = "learn/policies/dispatch.npz"
    """the learned dispatcher trained with domain randomization"""
    policy_nodr: str = "learn/policies/dispatch_nodr.npz"
    """the one trained without it ('' to skip)"""
    service: str = "learn/scenarios/service.toml"
    """the static service task, the second row ('' to skip)"""
    twin_seeds: str = "9001-9020"
    """held-out seeds for the twin rows (training never draws these)"""
    mesh_seeds: str = "9001-9010"
    """held-out seeds for the headline pair in the mesh (scripted, learned with DR)"""
    mesh_seeds_small: str = "9001-9005"
    """held-out seeds for the teacher and no-DR in the mesh, the service task and quotas"""
    teacher_seeds: str = ""
    """held-out mesh seeds for the teacher, to pair it with learned on more of the
    headline's seeds ('' = --mesh-seeds-small)"""
    quotas: str = "1.0,0.1,0.03"
    """per-agent CPU quotas (cores) of the edge-budget rows ('' to skip; needs root)"""
    mesh: bool = True
    """run the mesh rows (real processes, real time: hours)"""
    agents: int = 12
    """agents"""
    out: str = "learn/eval/dispatch.json"
    """JSON results; the markdown table goes beside it (.md)"""
    cache: str = "runs/learn-eval/cache.jsonl"
    """finished mesh runs (resume)"""
    run_dir: str = "runs/learn-eval"
    """summaries and recordings of the mesh runs"""


RANGES = {"agents": (1, 256)}


def check_args(a: EvalArgs) -> None:
    """A value out of range, or a missing file, is one line and exit 2 (``SystemExit``)."""
    from mesh import cli
    if not (RANGES["agents"][0] <= a.agents <= RANGES["agents"][1]):
        raise SystemExit(f"--agents {a.agents} is outside {list(RANGES['agents'])}")
    for flag, path in (("--scenario", a.scenario), ("--service", a.service)):
        if path and not os.path.isfile(path):
            raise SystemExit(f"{flag} {path}: no such file")
    for flag, path in (("--policy", a.policy), ("--policy-nodr", a.policy_nodr)):
        if path:
            cli.npz_file(path, flag)
    for flag, text in (("--twin-seeds", a.twin_seeds), ("--mesh-seeds", a.mesh_seeds),
                       ("--mesh-seeds-small", a.mesh_seeds_small),
                       ("--teacher-seeds", a.teacher_seeds or a.mesh_seeds_small)):
        try:
            if not seed_list(text):
                raise ValueError("no seed")
        except ValueError:
            raise SystemExit(f"{flag} {text!r}: seeds like 9001-9010 or 1,2,3") from None
    try:
        qs = [float(q) for q in a.quotas.split(",") if q.strip()]
    except ValueError:
        raise SystemExit(f"--quotas {a.quotas!r}: cores like 1.0,0.1") from None
    if any(not 0 < q <= (os.cpu_count() or 1) for q in qs):
        raise SystemExit(f"--quotas {a.quotas!r}: each in (0, {os.cpu_count()}] cores")


# ---------------------------------------------------------------------------- twin rows
def twin_rows(scenario: str, seeds: list[int], actors: dict, n_agents: int, params=None,
              teacher: bool = True) -> dict:
    """Per controller, per seed: the episode's score in the twin (the world's draws for the
    seed, ``params``: a ``learn.twin.PARAMS`` row, None = nominal); actors act greedily."""
    from agent import macro
    from learn.dispatch_twin import DispatchTwin
    out: dict = {}
    ctrls = dict(actors)
    if teacher:
        ctrls["teacher"] = None
    for name, actor in ctrls.items():
        tw = DispatchTwin(scenario, n_envs=len(seeds), n_agents=n_agents, seed=0, params=params,
                          header=getattr(actor, "header", None))
        tw.reset()
        for e, s in enumerate(seeds):
            tw.set_seed(e, s)
        done: dict[int, dict] = {}
        finished = np.zeros(len(seeds), dtype=bool)
        # an actor's decisions that differ from what the teacher would choose in its place
        # (on the actor's own trajectory): how far the RL moved it from its imitation start
        n_dec = np.zeros(len(seeds))
        n_diff = np.zeros(len(seeds))
        while not finished.all():
            inp = tw.decide_inputs()
            if actor is None:
                a = macro.teacher(inp)
            else:
                a = actor.choose(inp.obs, inp.mask)
                m = (tw.acting() & ~finished[:, None]).reshape(-1)
                d = (m & (a != macro.teacher(inp))).reshape(tw.E, tw.N)
                n_dec += m.reshape(tw.E, tw.N).sum(1)
                n_diff += d.sum(1)
            res = tw.step(inp, a.reshape(tw.E, tw.N))
            for ep in res["episodes"]:
                if not finished[ep["env"]]:
                    done[ep["seed"]] = ep
                    if actor is not None and n_dec[ep["env"]]:
                        ep["differ_from_teacher"] = float(n_diff[ep["env"]]
                                                          / n_dec[ep["env"]])
                    finished[ep["env"]] = True
        out[name] = {s: done[s] for s in seeds}
    return out


def summarize(per_seed: dict) -> dict:
    """J and the rest over seeds (a failed run is J = 0, counted)."""
    js = {s: (0.0 if (r is None or "error" in r or r.get("J", r.get("completion")) is None)
              else float(r.get("J", r.get("completion")))) for s, r in per_seed.items()}
    failed = [s for s, r in per_seed.items() if r is None or "error" in r]
    aa = [r.get("collisions_aa", r.get("hits_aa")) for r in per_seed.values() if r and "error" not in r]
    ao = [r.get("collisions_ao", r.get("hits_ao")) for r in per_seed.values() if r and "error" not in r]
    waits = [r.get("wait_p50_s") for r in per_seed.values() if r and "error" not in r
             and r.get("wait_p50_s") is not None]
    dft = [r["differ_from_teacher"] for r in per_seed.values()
           if r and "differ_from_teacher" in r]
    return {"J": describe(list(js.values())), "per_seed": js, "failed": failed,
            "collisions_aa_mean": round(float(np.mean(aa)), 2) if aa else None,
            "collisions_ao_mean": round(float(np.mean(ao)), 2) if ao else None,
            "wait_p50_s_median": round(float(np.median(waits)), 2) if waits else None,
            "differ_from_teacher_mean": round(float(np.mean(dft)), 4) if dft else None}


# ---------------------------------------------------------------------------- all of it
def run_eval(a: EvalArgs) -> dict:
    from agent.dispatch import MacroActor
    from learn.dr import HELD_OUT, setting
    from learn.twin import TwinSpec
    check_args(a)
    policies = {"learned_dr": a.policy}
    if a.policy_nodr:
        policies["learned_nodr"] = a.policy_nodr
    actors = {k: MacroActor.load(p) for k, p in policies.items()}
    tseeds, mseeds, msmall = (seed_list(a.twin_seeds), seed_list(a.mesh_seeds),
                              seed_list(a.mesh_seeds_small))
    teach_seeds = seed_list(a.teacher_seeds) if a.teacher_seeds else msmall
    res: dict = {"scenario": a.scenario, "policies": policies, "twin_seeds": tseeds,
                 "mesh_seeds": mseeds, "mesh_seeds_small": msmall,
                 "teacher_seeds": teach_seeds, "twin": {}, "mesh": {},
                 "held_out": HELD_OUT, "headers": {k: v.header for k, v in actors.items()}}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save():
        res["derived"] = derive(res)
        out.write_text(json.dumps(res, indent=1, default=str))
        out.with_suffix(".md").write_text(markdown(res))

    t0 = time.time()
    print(f"twin: {len(actors) + 1} controllers x {len(tseeds)} held-out seeds", flush=True)
    rows = twin_rows(a.scenario, tseeds, actors, a.agents)
    res["twin"]["nominal"] = {k: summarize(v) for k, v in rows.items()}
    spec = TwinSpec.from_scenario(a.scenario, n_agents=a.agents)
    res["twin"]["pseudo_realities"] = {}
    for sname, kw in HELD_OUT.items():
        # the teacher too: whether the learned actor beats its start where the dynamics
        # are not the nominal ones (DR trained it there; the teacher is a fixed rule)
        r = twin_rows(a.scenario, tseeds, actors, a.agents, params=setting(spec, **kw))
        res["twin"]["pseudo_realities"][sname] = {k: summarize(v) for k, v in r.items()}
    res["twin_wall_s"] = round(time.time() - t0, 1)
    save()
    if not a.mesh:
        print(markdown(res))
        return res
    runner = Runner(Cache(a.cache), a.run_dir, workers=1)

    def spec_of(ctrl, seed, scenario=a.scenario, quota=0.0):
        pol = policies.get(ctrl, "")
        kind = "policy" if ctrl.startswith("learned") else ctrl
        return RunSpec(scenario, seed, kind, policy=pol, where="mesh", agents=a.agents,
                       cpu_quota=quota)
    plan = [("dispatch", c, s, 0.0) for c in ("scripted", "learned_dr") for s in mseeds]
    plan += [("dispatch", "teacher", s, 0.0) for s in teach_seeds]
    if "learned_nodr" in policies:
        plan += [("dispatch", "learned_nodr", s, 0.0) for s in msmall]
    if a.service:
        plan += [("service", c, s, 0.0) for c in ("scripted", "teacher", "learned_dr")
                 for s in msmall]
    quotas = [float(q) for q in a.quotas.split(",") if q.strip()]
    plan += [("quota", c, s, q) for q in quotas
             for c in ("scripted", "learned_dr") for s in msmall[:3]]
    specs = [spec_of(c, s, a.service if g == "service" else a.scenario, q)
             for g, c, s, q in plan]
    print(f"mesh: {len(specs)} runs ({sum(1 for s in specs if runner.cache.get(s))} cached)",
          flush=True)
    for (g, c, s, q), sp in zip(plan, specs):
        runner.run([sp])
        key = c if g == "dispatch" else f"{g}:{c}" + (f"@{q}" if g == "quota" else "")
        res["mesh"].setdefault(key, {})[s] = runner.cache.get(sp)
        save()
    res["mesh"] = {k: {"runs": v, **summarize(v)} for k, v in res["mesh"].items()}
    save()
    print(markdown(res))
    return res


def _ci_text(ci) -> str:
    """``[lo, hi]``, or ``[no CI: < 2 seeds]`` (a partial evaluation saved as it goes)."""
    return "[no CI: < 2 seeds]" if ci is None else f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def derive(res: dict) -> dict:
    """Paired differences against the scripted swarm, twin -> mesh drops, the DR ablation,
    the ranking across the crossing."""
    d: dict = {"vs_scripted": {}, "vs_teacher": {}, "twin_to_mesh": {}, "dr_ablation": {}}
    mesh = res.get("mesh", {})

    def js(row):
        return row.get("per_seed") if "per_seed" in row else summarize(row)["per_seed"]
    if "scripted" in mesh:
        base = js(mesh["scripted"])
        for k in ("learned_dr", "learned_nodr", "teacher"):
            if k in mesh:
                d["vs_scripted"][k] = paired(js(mesh[k]), base)
    if "teacher" in mesh:
        for k in ("learned_dr", "learned_nodr"):
            if k in mesh:
                d["vs_teacher"][k] = paired(js(mesh[k]), js(mesh["teacher"]))
    if "service:scripted" in mesh:                 # the static task's row, paired the same way
        for k in ("learned_dr", "teacher"):
            if f"service:{k}" in mesh:
                d.setdefault("service_vs_scripted", {})[k] = paired(
                    js(mesh[f"service:{k}"]), js(mesh["service:scripted"]))
    tw = res.get("twin", {}).get("nominal", {})
    if "teacher" in tw:
        for k in ("learned_dr", "learned_nodr"):
            if k in tw:
                d.setdefault("twin_vs_teacher", {})[k] = paired(tw[k]["per_seed"],
                                                                 tw["teacher"]["per_seed"])
    for k in ("learned_dr", "learned_nodr", "teacher"):
        if k in tw and k in mesh:
            t, m = tw[k]["per_seed"], js(mesh[k])
            common = sorted(set(t) & set(m), key=str)
            drops = [(t[s] - m[s]) / t[s] for s in common if t[s]]
            ci = bootstrap_ci(drops)
            d["twin_to_mesh"][k] = {"seeds": len(common),
                                    "relative_drop_mean": round(float(np.mean(drops)), 4)
                                    if drops else None,
                                    "ci": None if ci is None else [round(ci[0], 4),
                                                                   round(ci[1], 4)]}
    pr = res.get("twin", {}).get("pseudo_realities", {})
    for sname, rows in pr.items():
        if "learned_dr" in rows and "learned_nodr" in rows:
            d["dr_ablation"][sname] = {
                "dr": rows["learned_dr"]["J"]["mean"], "nodr": rows["learned_nodr"]["J"]["mean"],
                "dr_minus_nodr": paired(rows["learned_dr"]["per_seed"],
                                        rows["learned_nodr"]["per_seed"])}
    for sname, rows in pr.items():
        if "teacher" in rows:
            for k in ("learned_dr", "learned_nodr"):
                if k in rows:
                    d.setdefault("pseudo_vs_teacher", {}).setdefault(sname, {})[k] = {
                        "learned": rows[k]["J"]["mean"], "teacher": rows["teacher"]["J"]["mean"],
                        "minus_teacher": paired(rows[k]["per_seed"],
                                                rows["teacher"]["per_seed"])}
    rank_t = sorted([k for k in tw], key=lambda k: -(tw[k]["J"]["mean"] or 0))
    rank_m = sorted([k for k in ("learned_dr", "learned_nodr", "teacher") if k in mesh],
                    key=lambda k: -(summarize(mesh[k]["runs"])["J"]["mean"] or 0)
                    if "runs" in mesh[k] else 0)
    d["ranking"] = {"twin": rank_t, "mesh": rank_m,
                    "survives": [k for k in rank_t if k in rank_m] == rank_m}
    return d


def markdown(res: dict) -> str:
    def f(x, nd=3):
        return "-" if x is None else (f"{x:.{nd}f}" if isinstance(x, float) else str(x))

    def ci(j):
        return f"{f(j['mean'])} [{f(j['ci'][0])}, {f(j['ci'][1])}]" if j.get("ci") else \
            f(j.get("mean"))
    lines = [f"## Dispatch evaluation ({res['scenario']})", "",
             "J = tasks serviced before their deadline / tasks that arrived; mean over seeds "
             "[bootstrap 95 % CI]; a failed run counts as J = 0.", "",
             "| controller | where | seeds | J | collisions a-a / a-o per run | wait p50 s |",
             "|---|---|---|---|---|---|"]
    for name, row in res.get("mesh", {}).items():
        s = row if "J" in row else summarize(row)
        lines.append(f"| {name} | mesh | {s['J']['n'] + s['J']['missing']} | {ci(s['J'])} | "
                     f"{f(s['collisions_aa_mean'], 1)} / {f(s['collisions_ao_mean'], 1)} | "
                     f"{f(s['wait_p50_s_median'], 1)} |")
    for name, row in res.get("twin", {}).get("nominal", {}).items():
        lines.append(f"| {name} | twin | {row['J']['n']} | {ci(row['J'])} | "
                     f"{f(row['collisions_aa_mean'], 1)} / {f(row['collisions_ao_mean'], 1)} | "
                     f"{f(row['wait_p50_s_median'], 1)} |")
    dft = {k: r.get("differ_from_teacher_mean")
           for k, r in res.get("twin", {}).get("nominal", {}).items()
           if r.get("differ_from_teacher_mean") is not None}
    if dft:
        lines += ["", "decisions that differ from the teacher's choice in the same place (twin, "
                  "on the actor's own trajectory): " + "; ".join(
                      f"{k} {100 * v:.2f} %" for k, v in dft.items())]
    d = res.get("derived", {})
    for title, key in (("vs the scripted swarm (mesh, paired per seed)", "vs_scripted"),
                       ("vs the teacher (mesh, paired per seed)", "vs_teacher"),
                       ("vs the teacher (twin, paired per seed)", "twin_vs_teacher"),
                       ("service task vs the scripted swarm (mesh, paired per seed)",
                        "service_vs_scripted")):
        if d.get(key):
            lines += ["", f"{title}: " + "; ".join(
                f"{k} {v['mean_diff']:+.3f} {_ci_text(v['ci'])} "
                f"({f(v['relative'])} relative, ahead on {v['ahead']}/{v['seeds']})"
                for k, v in d[key].items() if v.get("mean_diff") is not None)]
    if d.get("twin_to_mesh"):
        lines += ["", "twin -> mesh relative drop: " + "; ".join(
            f"{k} {f(v['relative_drop_mean'])} {v['ci']}" for k, v in d["twin_to_mesh"].items())]
    if d.get("dr_ablation"):
        lines += ["", "| pseudo-reality (twin) | learned DR J | learned no-DR J | DR - no-DR "
                  "[CI] |", "|---|---|---|---|"]
        for s, v in d["dr_ablation"].items():
            p = v["dr_minus_nodr"]
            lines.append(f"| {s} | {f(v['dr'])} | {f(v['nodr'])} | {f(p['mean_diff'])} "
                         f"{p['ci']} |")
    if d.get("pseudo_vs_teacher"):
        lines += ["", "| pseudo-reality (twin) | controller | J | teacher J | minus the teacher, "
                  "paired [CI] (ahead / seeds) |", "|---|---|---|---|---|"]
        for s_, per in d["pseudo_vs_teacher"].items():
            for k, v in per.items():
                p = v["minus_teacher"]
                lines.append(f"| {s_} | {k} | {f(v['learned'])} | {f(v['teacher'])} | "
                             f"{f(p['mean_diff'])} {_ci_text(p['ci'])} "
                             f"({p['ahead']} / {p['seeds']}) |")
    if d.get("ranking"):
        r = d["ranking"]
        lines += ["", f"ranking, twin: {' > '.join(r['twin'])}; mesh: {' > '.join(r['mesh'])}; "
                  f"survives: {r['survives']}"]
    return "\n".join(lines) + "\n"
