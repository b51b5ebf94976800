"""Coordination milestones (stages 2-4 of the staged build): run the sweeps, print the table.

Why: each stage deletes one centralized assumption and must prove it with a number against a
baseline. Every figure here comes from real runs (``python -m world``: world process, agent
processes, Zenoh over TCP), read from the world's summary JSON; the allocation claims are
re-checked from the MCAP recording (what crossed the bus on ``radio/tx``), not from what the
agents report about themselves.

    python bench/milestones.py                      # every section (~20 min on 2 CPUs)
    python bench/milestones.py --only coverage,allocation --write-md docs/MILESTONES.md

Sections: ``coverage`` (time to 95 % for n = 1, 2, 4, 8, 12 as a multiple of the floor
T0 = A / (n v 2r), against random search at 3.0 T0), ``range`` (radio-range sweep at n = 8,
connected to fragmented, naming the break point), ``allocation`` (CBBA: claims, double
assignments from the recording, rounds vs hop diameter, cost vs the Hungarian optimum, with
and without 20 % loss), ``fusion`` (fused map error / observed fraction / bytes, vs one
agent mapping alone), ``mission`` (everything together, with consensus). Each world run is
wrapped in ``flock LOCK`` (``--lock``) so heavy runs on a shared machine are serialized.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mesh.tasks import claims_from_packets, score_claims  # noqa: E402

RANGE_BREAK = 1.25      # coverage time "breaks" once it exceeds the connected time by 25 %
MAP_TOL = 0.05          # fused-map error tolerance on observed cells (every agent)
MAP_OBS = 0.90          # ... with at least this observed fraction (every agent)


class Runner:
    def __init__(self, args):
        self.args = args
        self.tmp = Path(tempfile.mkdtemp(prefix="milestones-"))
        self.k = 0
        self.log = []

    def world(self, scenario: str, n: int, *extra: str, record: bool = False,
              timeout: float = 900) -> dict:
        """One real run; returns its summary (plus ``_mcap`` when recorded)."""
        self.k += 1
        run = f"{self.args.run_prefix}{os.getpid() % 10000}x{self.k}"
        port = self.args.port_base + (self.k % self.args.ports)
        summ = self.tmp / f"{run}.json"
        cmd = [sys.executable, "-m", "world", "--agents", str(n), "--scenario", scenario,
               "--listen", f"tcp/127.0.0.1:{port}", "--run", run, "--summary", str(summ),
               "--no-progress", "--seed", str(self.args.seed), *extra]
        mcap = self.tmp / f"{run}.mcap"
        cmd += ["--record", str(mcap)] if record else ["--no-record"]
        if self.args.lock and shutil.which("flock"):
            cmd = ["flock", self.args.lock, *cmd]
        t0 = time.monotonic()
        p = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           timeout=timeout)
        wall = time.monotonic() - t0
        if p.returncode != 0 or not summ.exists():
            tail = p.stdout.decode(errors="replace")[-2000:]
            raise SystemExit(f"run failed: {' '.join(cmd)}\n{tail}")
        s = json.loads(summ.read_text())
        if record:
            s["_mcap"] = str(mcap)
        note = (f"  {scenario:<10} n={n:<2} {' '.join(extra):<28} sim {s['duration_s']:7.1f} s "
                f"RTF {s['real_time_factor']}  ({wall:.0f} s incl. waiting for the lock)")
        print(note, file=sys.stderr, flush=True)
        return s


# -- recording check ------------------------------------------------------------------------

def claims_from_recording(path: str) -> tuple[dict, int]:
    """Last CBBA path per agent from the ``/radio/tx`` channel of the MCAP file."""
    from mcap.reader import make_reader
    from recorder.wire import from_json

    def packets():
        with open(path, "rb") as f:
            for _, ch, msg in make_reader(f).iter_messages(log_time_order=True):
                if not ch.topic.startswith("/radio/tx"):
                    continue
                d = from_json(msg.data)
                if isinstance(d.get("id"), int):
                    yield d["id"], d.get("ext")
    n = 0
    pk = []
    for a, ext in packets():
        n += 1
        pk.append((a, ext))
    return claims_from_packets(pk), n


# -- sections -------------------------------------------------------------------------------

def coverage(r: Runner, ns=(1, 2, 4, 8, 12)) -> dict:
    rows = []
    for n in ns:
        t0 = 256.0 / (n * 1.0 * 2 * 1.0)           # coverage.toml: 16 x 16 m, v = 1, r = 1
        s = r.world("coverage", n, "--duration", f"{3.2 * t0 + 15:.0f}")
        c = s["coverage"]
        rows.append({"n": n, "t95_s": c["time_to_95_s"], "floor_s": c["floor_s"],
                     "t95_over_T0": c["time_to_95_over_floor"], "fraction": c["fraction"],
                     "rtf": s["real_time_factor"]})
    base = next((x for x in rows if x["n"] == 1 and x["t95_s"]), None)
    for x in rows:
        x["speedup_vs_1"] = (round(base["t95_s"] / x["t95_s"], 2)
                             if base and x["t95_s"] else None)
    return {"rows": rows}


def radio_range(r: Runner, n=8, ranges=(23.0, 8.0, 4.0, 2.0, 1.0, 0.3)) -> dict:
    rows = []
    for R in ranges:
        t0 = 256.0 / (n * 2.0)
        s = r.world("coverage", n, "--radio-range", str(R), "--duration", f"{3.2 * t0 + 15:.0f}")
        c = s["coverage"]
        rows.append({"R": R, "t95_s": c["time_to_95_s"],
                     "t95_over_T0": c["time_to_95_over_floor"],
                     "mean_degree": s["radio"]["mean_degree"],
                     "connected_fraction": s["radio"]["connected_fraction"],
                     "fraction": c["fraction"]})
    ref = rows[0]["t95_s"]
    brk = None
    for x in rows:
        x["vs_connected"] = round(x["t95_s"] / ref, 3) if (x["t95_s"] and ref) else None
        if brk is None and (x["t95_s"] is None or (ref and x["t95_s"] > RANGE_BREAK * ref)):
            brk = x["R"]
    held = [x["R"] for x in rows if x["vs_connected"] is not None
            and x["vs_connected"] <= RANGE_BREAK]
    return {"n": n, "rows": rows, "break_R": brk, "held_down_to_R": min(held) if held else None}


def allocation(r: Runner, cases=((6, 0.0), (12, 0.0), (6, 0.2), (12, 0.2))) -> dict:
    rows = []
    for n, loss in cases:
        extra = ["--radio-loss", str(loss)] if loss else []
        s = r.world("allocation", n, *extra, "--duration", "40", record=True)
        a = s["allocation"]
        claims, npk = claims_from_recording(s["_mcap"])
        tasks = [(x, y, 1.0) for x, y in a["task_xy"]]
        starts = {i: tuple(p) for i, p in enumerate(a["starts"])}
        rec = score_claims(tasks, starts, claims, a["capacity"])
        rows.append({"n": n, "loss": loss, "tasks": a["tasks"], "claimed": a["claimed"],
                     "double_assigned": a["double_assigned"],
                     "rec_claimed": rec["claimed"], "rec_double": rec["double_assigned"],
                     "rec_packets": npk, "double_serviced": a.get("double_serviced"),
                     "serviced": a["serviced"], "rounds": a["rounds"],
                     "diameter": a["network_diameter"],
                     "bound": a["tasks"] * a["network_diameter"]
                     if a["network_diameter"] else None,
                     "cost": a["cost"], "optimal_cost": a["optimal_cost"],
                     "greedy_cost": a.get("greedy_cost"), "gap": a["cost_gap"],
                     "agree": a["winner_lists_agree"],
                     "cbba_Bps": a["cbba_bytes_per_agent_s"], "rtf": s["real_time_factor"]})
    return {"rows": rows}


def fusion(r: Runner) -> dict:
    out = {}
    for n, extra in ((12, ()), (12, ("--radio-loss", "0.2")), (1, ())):
        s = r.world("mapping", n, *extra, "--duration", "40")
        m = s["mapping"]
        out[f"{n}{'_loss' if extra else ''}"] = {
            "n": n, "loss": 0.2 if extra else 0.0, "error_max": m["error"],
            "observed_min": m["observed_fraction"], "error_not_self_max": m["error_not_self_max"],
            "from_others_max": max((a["from_others_fraction"]
                                    for a in m["per_agent"].values()), default=None),
            "bytes_per_agent_s": m["bytes_per_agent_s"], "rtf": s["real_time_factor"]}
    return out


def mission(r: Runner, n=12) -> dict:
    s = r.world("mission", n)
    a, c, m, k = s["allocation"], s["coverage"], s["mapping"], s.get("consensus", {})
    return {"n": n, "duration_s": s["duration_s"], "rtf": s["real_time_factor"],
            "order": k.get("order_parameter"), "flock_s": k.get("flock_s"),
            "t95_over_T0": c["time_to_95_over_floor"], "t95_s": c["time_to_95_s"],
            "claimed": a["claimed"], "tasks": a["tasks"], "double": a["double_assigned"],
            "double_serviced": a.get("double_serviced"), "serviced": a["serviced"],
            "map_error": m["error"], "map_observed": m["observed_fraction"],
            "crashes": n - s["agents_alive_end"], "collisions": s["collisions"]}


# -- the table ------------------------------------------------------------------------------

def fmt(x, nd=2):
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    return str(x)


def mission_met(m: dict) -> str:
    """Every stage's own target inside the one run; names the ones missed."""
    miss = []
    if not (m["order"] is not None and m["order"] >= 0.95):
        miss.append("consensus")
    if not (m["claimed"] == m["tasks"] and m["double"] == 0 and m["double_serviced"] == 0):
        miss.append("allocation")
    if not (m["t95_over_T0"] is not None and m["t95_over_T0"] < 3.0):
        miss.append(f"coverage ({fmt(m['t95_over_T0'])} T0 >= 3.0)")
    if not (m["map_error"] is not None and m["map_error"] <= MAP_TOL
            and m["map_observed"] >= MAP_OBS):
        miss.append("mapping")
    return "yes" if not miss else "partly: not " + ", ".join(miss)


def table(res: dict) -> str:
    L = []
    L.append("| stage | mechanism | centralized assumption deleted | milestone target | "
             "measured | baseline | met |")
    L.append("|---|---|---|---|---|---|---|")
    if "allocation" in res:
        rows = res["allocation"]["rows"]
        ok = all(x["claimed"] == x["tasks"] and x["rec_claimed"] == x["tasks"]
                 and x["double_assigned"] == 0 and x["rec_double"] == 0 for x in rows)
        lossy = [x for x in rows if x["loss"] > 0]
        meas = "; ".join(f"n={x['n']} loss {int(x['loss'] * 100)} %: {x['rec_claimed']}/"
                         f"{x['tasks']} claimed, {x['rec_double']} double (recording), gap "
                         f"{fmt(100 * x['gap'], 1)} %" for x in rows)
        base = "; ".join(f"n={x['n']}: Hungarian {fmt(x['optimal_cost'], 1)} m, greedy "
                         f"{fmt(x['greedy_cost'], 1)} m" for x in rows if x["loss"] == 0)
        L.append(f"| 2 | CBBA over the radio | a scheduler assigns every task | every task "
                 f"claimed, 0 double assignments, also with 20 % loss | {meas} | {base} | "
                 f"{'yes' if ok and lossy else 'NO'} |")
    if "coverage" in res:
        rows = res["coverage"]["rows"]
        meas = ", ".join(f"n={x['n']}: {fmt(x['t95_over_T0'])} T0" for x in rows)
        ok = all(x["t95_over_T0"] is not None and x["t95_over_T0"] < 3.0 for x in rows)
        L.append(f"| 3 | frontier / Voronoi sweep from local knowledge | one planner splits the "
                 f"arena | 95 % coverage within a constant factor of T0, below random search, "
                 f"time ~ 1/n | {meas} | random search 3.0 T0 | {'yes' if ok else 'NO'} |")
    if "range" in res:
        rr = res["range"]
        meas = ", ".join(f"R={fmt(x['R'], 1)} m: {fmt(x['t95_over_T0'])} T0" for x in rr["rows"])
        L.append(f"| 3 | range-limited radio (n={rr['n']}) | every agent hears every agent | "
                 f"coverage time held as R shrinks; break point named | {meas}; held (within "
                 f"{int((RANGE_BREAK - 1) * 100)} %) down to R = {fmt(rr['held_down_to_R'], 1)} "
                 f"m, breaks at R = {fmt(rr['break_R'], 1)} m | fully connected "
                 f"(R={fmt(rr['rows'][0]['R'], 0)} m) {fmt(rr['rows'][0]['t95_over_T0'])} T0 | "
                 f"{'yes' if rr['held_down_to_R'] is not None and rr['held_down_to_R'] < rr['rows'][0]['R'] else 'NO'} |")
    if "fusion" in res:
        f = res["fusion"]
        sw = [v for k, v in f.items() if not k.startswith("_") and v["n"] > 1]
        one = f.get("1")
        ok = all(v["error_max"] is not None and v["error_max"] <= MAP_TOL
                 and v["observed_min"] >= MAP_OBS for v in sw)
        meas = "; ".join(f"n={v['n']} loss {int(v['loss'] * 100)} %: error <= "
                         f"{fmt(100 * v['error_max'], 2)} %, observed >= "
                         f"{fmt(100 * v['observed_min'], 1)} % (every agent), "
                         f"{fmt(v['bytes_per_agent_s'], 0)} B/agent/s" for v in sw)
        base = (f"one agent alone, same 40 s: observed {fmt(100 * one['observed_min'], 1)} %, "
                f"error {fmt(100 * one['error_max'], 2)} %" if one else "n/a")
        L.append(f"| 4 | per-source log-odds tiles, idempotent merge | one global map is given "
                 f"| error <= {int(MAP_TOL * 100)} % on observed cells with >= "
                 f"{int(MAP_OBS * 100)} % observed, for every agent | {meas} | {base} | "
                 f"{'yes' if ok else 'NO'} |")
    if "mission" in res:
        m = res["mission"]
        L.append(f"| 1-4 | mission: consensus, then coverage + fusion + CBBA of found tasks | all "
                 f"of the above | each stage's milestone in one run | order {fmt(m['order'], 3)} "
                 f"in the flock phase, 95 % covered at {fmt(m['t95_over_T0'])} T0, "
                 f"{m['claimed']}/{m['tasks']} claimed, {m['double']} double, "
                 f"{m['serviced']} serviced, map error {fmt(100 * m['map_error'], 2)} % "
                 f"(observed {fmt(100 * m['map_observed'], 1)} %), {m['crashes']} crashes, RTF "
                 f"{fmt(m['rtf'])} | the stages run one by one | {mission_met(m)} |")
    return "\n".join(L)


def details(res: dict) -> str:
    L = []
    if "coverage" in res:
        L += ["", "Coverage (scenario `coverage`: 16 x 16 m, start in one corner, v = 1 m/s, "
              "r = 1 m, radio 6 m):", "",
              "| n | T0 (s) | t95 (s) | t95 / T0 | speed-up vs n=1 | RTF |", "|---|---|---|---|---|---|"]
        L += [f"| {x['n']} | {fmt(x['floor_s'], 1)} | {fmt(x['t95_s'], 1)} | "
              f"{fmt(x['t95_over_T0'])} | {fmt(x['speedup_vs_1'])} | {fmt(x['rtf'])} |"
              for x in res["coverage"]["rows"]]
    if "range" in res:
        L += ["", f"Radio-range sweep (coverage, n = {res['range']['n']}):", "",
              "| R (m) | mean degree | connected fraction | t95 (s) | t95 / T0 | vs connected |",
              "|---|---|---|---|---|---|"]
        L += [f"| {fmt(x['R'], 1)} | {fmt(x['mean_degree'])} | {fmt(x['connected_fraction'])} "
              f"| {fmt(x['t95_s'], 1)} | {fmt(x['t95_over_T0'])} | {fmt(x['vs_connected'])} |"
              for x in res["range"]["rows"]]
    if "allocation" in res:
        L += ["", "Allocation (scenario `allocation`: one task per agent, capacity 1, lattice "
              "start 4 m apart, radio 5 m):", "",
              "| n | loss | claimed (summary / recording) | double (summary / recording) | "
              "double serviced (truth) | serviced | rounds | hop diameter | N_t x D | cost (m) | "
              "Hungarian (m) | greedy (m) | gap | CBBA B/agent/s |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        L += [f"| {x['n']} | {int(x['loss'] * 100)} % | {x['claimed']} / {x['rec_claimed']} | "
              f"{x['double_assigned']} / {x['rec_double']} | {x['double_serviced']} | "
              f"{x['serviced']} | {x['rounds']} | {x['diameter']} | {x['bound']} | "
              f"{fmt(x['cost'], 1)} | {fmt(x['optimal_cost'], 1)} | {fmt(x['greedy_cost'], 1)} | "
              f"{fmt(100 * x['gap'], 1)} % | {fmt(x['cbba_Bps'], 0)} |"
              for x in res["allocation"]["rows"]]
    if "fusion" in res:
        L += ["", "Fusion (scenario `mapping`: 16 x 16 m, 3 obstacles, 40 s):", "",
              "| n | loss | error max | observed min | error on cells only others saw (max) | "
              "share from others (max) | map bytes/agent/s |", "|---|---|---|---|---|---|---|"]
        L += [f"| {v['n']} | {int(v['loss'] * 100)} % | {fmt(100 * v['error_max'], 2)} % | "
              f"{fmt(100 * v['observed_min'], 1)} % | "
              f"{fmt(100 * v['error_not_self_max'], 2) + ' %' if v['error_not_self_max'] is not None else 'n/a'} | "
              f"{fmt(100 * v['from_others_max'], 1) if v['from_others_max'] is not None else 'n/a'} % | "
              f"{fmt(v['bytes_per_agent_s'], 0)} |"
              for k, v in res["fusion"].items() if not k.startswith("_")]
    return "\n".join(L)


BEGIN, END = "<!-- coordination-table:begin -->", "<!-- coordination-table:end -->"


def write_md(path: Path, body: str) -> None:
    """Put the table between the markers in the ``## Coordination`` section (hand-written
    notes around them stay); create the section at the end if it is not there. Other
    sections are not touched."""
    text = path.read_text() if path.exists() else "# Milestones\n"
    block = f"{BEGIN}\n{body.strip()}\n{END}"
    if BEGIN in text and END in text:
        a, b = text.index(BEGIN), text.index(END) + len(END)
        text = text[:a] + block + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n## Coordination\n\n" + block + "\n"
    path.write_text(text.rstrip("\n") + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", default="coverage,range,allocation,fusion,mission")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--port-base", type=int, default=7760)
    p.add_argument("--ports", type=int, default=30)
    p.add_argument("--run-prefix", default="crdm")
    p.add_argument("--lock", default="/tmp/swarm-heavy.lock",
                   help="flock this file around every world run ('' = no lock)")
    p.add_argument("--json", default=None, help="write the raw results here (and merge)")
    p.add_argument("--from-json", default=None, help="print the table from saved results")
    p.add_argument("--write-md", default=None, help="put the table into this markdown file")
    a = p.parse_args(argv)
    res: dict = {}
    if a.json and Path(a.json).exists():
        res = json.loads(Path(a.json).read_text())
    if a.from_json:
        res = json.loads(Path(a.from_json).read_text())
    else:
        r = Runner(a)
        for name in [x for x in a.only.split(",") if x]:
            fn = {"coverage": coverage, "range": radio_range, "allocation": allocation,
                  "fusion": fusion, "mission": mission}[name]
            res[name] = fn(r)
            res[name]["_measured"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
            if a.json:
                Path(a.json).write_text(json.dumps(res, indent=1))
        shutil.rmtree(r.tmp, ignore_errors=True)
    when = sorted({v.get("_measured", "") for v in res.values() if isinstance(v, dict)})
    body = (f"Measured by `python bench/milestones.py` ({', '.join(w for w in when if w)}; "
            f"seed {a.seed}; real processes at RTF ~1 on a shared, loaded 2-CPU box).\n\n"
            + table(res) + "\n" + details(res))
    print(body)
    if a.write_md:
        write_md(Path(a.write_md), body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
