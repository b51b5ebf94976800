"""``python -m learn eval``: scripted vs learned (no DR) vs learned (DR), in the twin and in
the real mesh, on held-out seeds and pseudo-realities. Writes a JSON and a markdown table.

- Layouts: for every held-out seed, the agents' starts, the tasks and the radio's draws are
  the world's own for that seed (``Twin.set_seed``; ``world_layout``: the world's spawn
  layout and the coordination plugin's placement on the same seeded streams), so twin and
  mesh episodes of one seed are the same problem.
- Twin: each learned policy (its deterministic mean action) on each held-out pseudo-reality
  (``learn.dr.HELD_OUT``, never sampled in training), all seeds batched.
- Mesh: ``python -m world --scenario S --seed K --summary out.json`` as a subprocess, the
  scripted swarm (the scenario's mode, ``mission``: coverage sweep + CBBA + ORCA) or a policy
  (``--policy FILE``); task completion and service times from the world's truth judge
  (``summary.allocation``), collisions from the fcl judge; the policy's decision times from
  the agents' Status reports in the run's recording.
- J = task completion (fraction of tasks serviced within the horizon); sim-to-real relative
  drop (J_twin - J_mesh) / J_twin with J_twin on the nominal setting of the same seeds; the
  DR ablation: per randomization slice, how much the no-DR policy loses on a pseudo-reality
  that perturbs only that slice, and how much of it DR wins back.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class EvalArgs:
    """Settings of ``python -m learn eval``."""
    policy: str = "learn/policies/service.npz"
    """the learned policy trained with domain randomization"""
    policy_nodr: str = "learn/policies/service_nodr.npz"
    """the learned policy trained without it ('' to skip)"""
    scenario: str = "learn/scenarios/service.toml"
    """scenario (the world and the twin read the same file)"""
    seeds: str = "9001,9002,9003,9004,9005,9006,9007,9008"
    """held-out seeds for the twin (comma separated; training never uses these layouts)"""
    mesh_seeds: str = "9001,9002,9003"
    """held-out seeds for the real-mesh runs (a subset: each run is a real minute)"""
    mesh: bool = True
    """run the real mesh half (world + 12 agent processes per run)"""
    scripted: bool = True
    """run the scripted baseline in the mesh"""
    agents: int = 12
    """agents"""
    agent_nice: int = 0
    """nice level added to the spawned agents"""
    out: str = "learn/eval/service.json"
    """JSON results; the markdown table goes beside it (.md)"""
    run_dir: str = "runs/learn-eval"
    """summaries and recordings of the mesh runs"""


# ---------------------------------------------------------------------------- layouts
def world_layout(scenario, n: int, seed: int):
    """(starts (n, 2), tasks (m, 2)) exactly as ``python -m world --seed seed`` draws them:
    the world's layout, then the coordination plugin's placement (static, lift and arriving
    tasks: ``world.model.placement.run_tasks``) on the free ground with the agents at their
    starts (``learn.layout.WorldDraws``)."""
    from learn.layout import WorldDraws
    starts, ts = WorldDraws(scenario, n=n).draw(seed)
    return starts, ts.xy


def _summarize(eps: list[dict], horizon: float) -> dict:
    c = np.array([e["completion"] for e in eps])
    times = [e["mean_time"] for e in eps if e["mean_time"] is not None]
    hits = np.array([e["hits_aa"] + e["hits_ao"] for e in eps])
    return {"completion": round(float(c.mean()), 4), "completion_std": round(float(c.std()), 4),
            "mean_service_time_s": round(float(np.mean(times)), 2) if times else None,
            "all_serviced": sum(1 for e in eps if e.get("time_all") is not None),
            "collisions_aa": round(float(np.mean([e["hits_aa"] for e in eps])), 2),
            "collisions_ao": round(float(np.mean([e["hits_ao"] for e in eps])), 2),
            "collisions": round(float(hits.mean()), 2), "episodes": len(eps),
            "per_seed": [round(float(x), 4) for x in c]}


# ---------------------------------------------------------------------------- twin
def eval_twin(actor, scenario_path: str, seeds: list[int], row=None, n_agents: int = 12) -> dict:
    """One policy on one setting (``row``: a ``learn.twin.PARAMS`` vector; None = nominal)
    over the world's layouts of ``seeds``."""
    from agent.policy import action_to_velocity
    from learn.twin import Twin, TwinSpec
    from world.config import Scenario
    sc = Scenario.load(scenario_path)
    spec = TwinSpec.from_scenario(sc, n_agents=n_agents)
    tw = Twin(spec, len(seeds), seed=int(seeds[0]), params=row, auto_reset=False)
    tw.reset()
    for e, s in enumerate(seeds):
        tw.set_seed(e, s)             # the world run of seed s: starts, tasks, radio draws
    every = int(actor.header.get("decide_every", 1))
    for k in range(spec.ticks):
        if k % every == 0:
            obs = tw.observe()
            a = actor.act(obs.reshape(-1, obs.shape[-1])).reshape(tw.E, tw.N, 2)
            cmd = action_to_velocity(a, spec.speed)
        tw.step(cmd)
        if tw.ended.all():
            break
    eps = sorted(tw.finished, key=lambda e: e["env"])
    return _summarize(eps, spec.horizon)


# ---------------------------------------------------------------------------- mesh
def _decision_times(recording: str) -> dict | None:
    """The policy's decision wall / CPU ms from the agents' Status reports in a recording."""
    try:
        from mesh.codec import decode
        from mesh.messages import Status
        from recorder.play import messages
    except ImportError:
        return None
    p50, p99, cpu, tick = [], [], [], []
    try:
        for _, key, data in messages(recording):
            if "status" not in key or not isinstance(data, bytes):
                continue
            try:
                s = decode(data, expect=Status)
            except Exception:         # noqa: BLE001  (a foreign or partial message: skip)
                continue
            rep = s.ext.get("policy") if isinstance(s.ext, dict) else None
            if isinstance(rep, dict) and rep.get("n_ms"):
                p50.append(rep["ms_p50"])
                p99.append(rep["ms_p99"])
                cpu.append(rep["cpu_p50"])
                tick.append(rep.get("tick_cpu_ms", rep["cpu_p50"]))
    except Exception as e:            # noqa: BLE001  (a recording we cannot read: say so)
        return {"error": repr(e)}
    if not p50:
        return None
    p50.sort(), p99.sort(), cpu.sort(), tick.sort()
    return {"what": "policy decision (beliefs + observation + numpy actor) per 1 s Status report",
            "p50_ms": p50[len(p50) // 2], "p99_ms_median": p99[len(p99) // 2],
            "p99_ms_worst": p99[-1], "cpu_p50_ms": cpu[len(cpu) // 2],
            "tick_cpu_ms": tick[len(tick) // 2],
            "cpu_share_at_20hz": round(tick[len(tick) // 2] * 20 / 1000.0, 5),
            "reports": len(p50)}


def run_mesh(scenario: str, seed: int, policy: str | None, agents: int, run_dir: str,
             agent_nice: int = 0, timeout: float = 240.0) -> dict:
    """One real-mesh run; returns its scores (and the summary path)."""
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    tag = f"{'policy-' + Path(policy).stem if policy else 'scripted'}-s{seed}"
    summ = os.path.join(run_dir, f"{tag}.json")
    rec = os.path.join(run_dir, f"{tag}.mcap")
    import socket
    with socket.socket() as so:                   # a free port: other worlds may hold 7447
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    cmd = [sys.executable, "-m", "world", "--agents", str(agents), "--scenario", scenario,
           "--listen", f"tcp/127.0.0.1:{port}",
           "--seed", str(seed), "--summary", summ, "--no-progress", "--record", rec,
           "--run", f"ev{seed}{'p' if policy else 's'}{int(time.time()) % 100000}"]
    if policy:
        cmd += ["--policy", policy]
    if agent_nice:
        cmd += ["--agent-nice", str(agent_nice)]
    t0 = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0 or not os.path.exists(summ):
        return {"error": f"world exited {r.returncode}", "stderr": r.stderr[-2000:]}
    with open(summ) as f:
        s = json.load(f)
    al = s.get("allocation") or {}
    col = s.get("collisions") or {}
    times = al.get("service_times_s") or []
    n = al.get("tasks") or 0
    out = {"completion": round(al.get("serviced", 0) / n, 4) if n else None,
           "mean_time": round(float(np.mean(times)), 2) if times else None,
           "time_all": al.get("all_serviced_s"),
           "hits_aa": int(col.get("judge_agent_agent", col.get("agent_agent", 0))),
           "hits_ao": int(col.get("judge_agent_obstacle", col.get("agent_obstacle", 0))),
           "duration_s": s.get("duration_s"), "rtf": s.get("real_time_factor"),
           "wall_s": round(time.time() - t0, 1), "summary": summ}
    if policy:
        out["decision"] = _decision_times(rec)
    try:
        os.remove(rec)                 # the recordings are large; the summary stays
    except OSError:
        pass
    return out


# ---------------------------------------------------------------------------- all of it
def run_eval(a: EvalArgs) -> dict:
    from agent.policy import Actor
    from learn.dr import HELD_OUT, SLICES, setting
    from learn.twin import TwinSpec
    seeds = [int(x) for x in a.seeds.split(",") if x]
    mseeds = [int(x) for x in a.mesh_seeds.split(",") if x]
    spec = TwinSpec.from_scenario(a.scenario, n_agents=a.agents)
    policies = {"learned_dr": a.policy}
    if a.policy_nodr:
        policies["learned_nodr"] = a.policy_nodr
    actors = {k: Actor.load(p) for k, p in policies.items() if os.path.exists(p)}
    res: dict = {"scenario": a.scenario, "seeds": seeds, "mesh_seeds": mseeds,
                 "horizon_s": spec.horizon, "policies": policies, "twin": {}, "mesh": {},
                 "held_out": HELD_OUT}
    t0 = time.time()
    for name, actor in actors.items():
        res["twin"][name] = {}
        for sname, kw in HELD_OUT.items():
            res["twin"][name][sname] = eval_twin(actor, a.scenario, seeds, setting(spec, **kw),
                                                 a.agents)
            # the same problem as the mesh runs: nominal setting on the mesh seeds
        res["twin"][name]["nominal_mesh_seeds"] = eval_twin(actor, a.scenario, mseeds, None,
                                                            a.agents)
    if a.scripted:
        # the scripted swarm in the twin (Python speed: the mesh seeds, nominal setting)
        from learn.scripted import run_scripted
        eps = [run_scripted(a.scenario, s_, n_agents=a.agents) for s_ in mseeds]
        res["twin"]["scripted"] = {"nominal_mesh_seeds": _summarize(eps, spec.horizon)}
    res["twin_wall_s"] = round(time.time() - t0, 1)
    if a.mesh:
        ctrls = ([("scripted", None)] if a.scripted else []) + \
                [(k, policies[k]) for k in actors]
        for name, pol in ctrls:
            runs = [run_mesh(a.scenario, s, pol, a.agents, a.run_dir, a.agent_nice) for s in mseeds]
            ok = [r for r in runs if "error" not in r]
            res["mesh"][name] = {"runs": runs}
            if ok:
                res["mesh"][name].update(_summarize(ok, spec.horizon))
                res["mesh"][name]["rtf_min"] = min(r["rtf"] or 0 for r in ok)
                dec = [r["decision"] for r in ok if r.get("decision") and "p50_ms" in r["decision"]]
                if dec:
                    res["mesh"][name]["decision"] = dec[0] | {
                        "p50_ms": float(np.median([d["p50_ms"] for d in dec])),
                        "p99_ms_median": float(np.median([d["p99_ms_median"] for d in dec]))}
    res["derived"] = derive(res, SLICES)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    md = markdown(res)
    out.with_suffix(".md").write_text(md)
    print(md)
    return res


def derive(res: dict, slices: dict) -> dict:
    """Sim-to-real drops, the learned-vs-scripted margin and the DR slice ablation."""
    d: dict = {"sim_to_real_drop": {}, "vs_scripted": {}, "ablation": {}}
    for name, tw in res["twin"].items():
        jt = tw["nominal_mesh_seeds"]["completion"]
        m = res["mesh"].get(name, {})
        if "completion" in m and jt:
            d["sim_to_real_drop"][name] = round((jt - m["completion"]) / jt, 4)
    sc = res["mesh"].get("scripted", {}).get("completion")
    for name in res["twin"]:
        if name == "scripted":
            continue
        m = res["mesh"].get(name, {}).get("completion")
        if sc and m is not None:
            d["vs_scripted"][name] = {"relative": round((m - sc) / sc, 4),
                                      "collisions": res["mesh"][name].get("collisions"),
                                      "scripted_collisions": res["mesh"]["scripted"].get("collisions")}
    # does the ranking of controllers survive the crossing? (nominal twin vs mesh, same seeds)
    rank_t = sorted(res["twin"], key=lambda k: -res["twin"][k]["nominal_mesh_seeds"]["completion"])
    rank_m = sorted([k for k in res["mesh"] if "completion" in res["mesh"][k]],
                    key=lambda k: -res["mesh"][k]["completion"])
    d["ranking"] = {"twin": rank_t, "mesh": rank_m,
                    "survives": [k for k in rank_t if k in rank_m] == rank_m}
    tw = res["twin"]
    if "learned_dr" in tw and "learned_nodr" in tw:
        slice_of = {"heavy_laggy": "dynamics+actuation", "noisy": "sensing+kicks",
                    "bad_radio": "radio", "everything": "all"}
        for s, label in slice_of.items():
            n0, n1 = tw["learned_nodr"]["nominal"]["completion"], tw["learned_nodr"][s]["completion"]
            r0, r1 = tw["learned_dr"]["nominal"]["completion"], tw["learned_dr"][s]["completion"]
            d["ablation"][s] = {"slices": label, "nodr_drop": round(n0 - n1, 4),
                                "dr_drop": round(r0 - r1, 4), "dr_gain": round(r1 - n1, 4)}
    return d


def markdown(res: dict) -> str:
    def f(x, nd=3):
        return "-" if x is None else (f"{x:.{nd}f}" if isinstance(x, float) else str(x))
    lines = [f"## Service task evaluation ({res['scenario']}, horizon {res['horizon_s']} s)", "",
             f"Twin: held-out seeds {res['seeds']} (the world's layouts), deterministic "
             "actions. Mesh: `python -m world` runs on seeds " f"{res['mesh_seeds']}.", "",
             "| controller | where | setting | completion (std) | mean service time s | "
             "collisions a-a / a-o per run |", "|---|---|---|---|---|---|"]
    for name, m in res["mesh"].items():
        if "completion" in m:
            lines.append(f"| {name} | mesh | real | {f(m['completion'])} ({f(m['completion_std'])}) | "
                         f"{f(m['mean_service_time_s'], 1)} | {f(m['collisions_aa'], 1)} / "
                         f"{f(m['collisions_ao'], 1)} |")
        else:
            lines.append(f"| {name} | mesh | real | failed | | |")
    for name, tw in res["twin"].items():
        for s, m in tw.items():
            if s == "nominal_mesh_seeds":
                s = "nominal, mesh seeds"
            lines.append(f"| {name} | twin | {s} | {f(m['completion'])} ({f(m['completion_std'])}) | "
                         f"{f(m['mean_service_time_s'], 1)} | {f(m['collisions_aa'], 1)} / "
                         f"{f(m['collisions_ao'], 1)} |")
    d = res.get("derived", {})
    if d.get("sim_to_real_drop"):
        lines += ["", "Sim-to-real relative drop (J_twin - J_mesh) / J_twin, nominal twin on the "
                  "mesh seeds: " + ", ".join(f"{k} {v:+.3f}" for k, v in d["sim_to_real_drop"].items())]
    if d.get("vs_scripted"):
        lines += ["", "Learned vs scripted in the mesh (relative completion): " +
                  ", ".join(f"{k} {v['relative']:+.3f}" for k, v in d["vs_scripted"].items())]
    if d.get("ranking"):
        r = d["ranking"]
        lines += ["", f"Ranking in the twin (mesh seeds): {' > '.join(r['twin'])}; in the mesh: "
                  f"{' > '.join(r['mesh'])}; survives the crossing: {r['survives']}"]
    if d.get("ablation"):
        lines += ["", "| pseudo-reality | slices perturbed | no-DR drop | DR drop | DR gain |",
                  "|---|---|---|---|---|"]
        for s, v in d["ablation"].items():
            lines.append(f"| {s} | {v['slices']} | {v['nodr_drop']:+.3f} | {v['dr_drop']:+.3f} | "
                         f"{v['dr_gain']:+.3f} |")
    for name, m in res["mesh"].items():
        dec = m.get("decision")
        if dec:
            lines += ["", f"{name}: decision time per agent p50 {dec['p50_ms']:.3f} ms, p99 "
                      f"{dec['p99_ms_median']:.3f} ms (worst report {dec['p99_ms_worst']:.3f}); "
                      f"CPU share at 20 Hz {dec['cpu_share_at_20hz']:.4f} of a core"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit("use python -m learn eval")
