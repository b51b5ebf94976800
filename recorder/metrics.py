"""``metrics FILE``: re-score a run from its recording alone, and check it against the live
summary the world wrote for the same run.

The numbers come from what crossed the bus: the order parameter and the radio degree from
``world/truth`` (the same formulas, ``mesh.metrics``, the world uses live), radio sends and
deliveries from ``radio/tx`` and ``radio/rx`` (cut at ``routed_upto``, the last sequence
number the broker counted per sender), collisions from the contact counts in truth, agents
alive at the end from liveliness. ``compare`` puts each next to the summary's value; a
mismatch means the log is missing something (a gap) or a formula drifted.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from mesh.metrics import components, mean_degree, order_parameter, steady_mean
from recorder.logfile import Log

SERIES_EVERY = 0.5      # s of sim time between order-parameter samples (as the world samples)
TOL_ABS = 1.5e-3        # "same within rounding": the summary rounds to 3-4 decimals


def metrics_from_log(path: str) -> dict:
    log = Log(path)
    arena = None
    summary = None
    series: list[tuple[float, float]] = []
    degrees: list[float] = []
    comps: list[int] = []
    last_series = -1e9
    hits_aa = hits_ao = 0
    last_sim_t = None
    truths = 0
    truth_gaps, last_truth_seq = 0, 0
    tx: list[tuple[int, int]] = []            # (sender, seq) in receive order
    rx: list[tuple[int, int]] = []
    alive: dict[int, bool] = {}
    alive_at_summary: dict[int, bool] | None = None
    events = 0
    events_at_summary = None
    r = None
    want = {"/world/arena", "/world/truth", "/world/summary", "/radio/tx", "/radio/rx", "/alive"}
    for e in log.messages(want):
        t = e.topic
        if t == "/radio/rx" or t == "/radio/tx":
            d = json.loads(e.data)
            (rx if t == "/radio/rx" else tx).append((d["id"], d["seq"]))
        elif t == "/world/truth":
            d = json.loads(e.data)
            truths += 1
            if d["seq"] != last_truth_seq + 1:
                truth_gaps += max(0, d["seq"] - last_truth_seq - 1)
            last_truth_seq = d["seq"]
            if r is None and arena is not None:
                r = arena["radio_range"]
            vel = np.column_stack([d["vx"], d["vy"]]) if d["ids"] else np.zeros((0, 2))
            pos = np.column_stack([d["x"], d["y"]]) if d["ids"] else np.zeros((0, 2))
            sim_t = d["sim_t"]
            if r is not None:
                degrees.append(mean_degree(pos, r))
            if sim_t - last_series >= SERIES_EVERY - 1e-9:
                series.append((round(sim_t, 3), round(order_parameter(vel), 4)))
                if r is not None:
                    comps.append(components(pos, r))
                last_series = sim_t
            hits_aa += d.get("hits_aa", 0)
            hits_ao += d.get("hits_ao", 0)
            last_sim_t = sim_t
        elif t == "/alive":
            d = json.loads(e.data)
            if isinstance(d.get("agent"), int):
                alive[d["agent"]] = d["event"] == "up"
                events += 1
        elif t == "/world/arena" and arena is None:
            d = json.loads(e.data)
            arena = {"size": d["size"], "radio_range": d["radio_range"], "config": d["config"]}
        elif t == "/world/summary" and summary is None:
            summary = json.loads(e.data)["data"]
            alive_at_summary = dict(alive)
            events_at_summary = events
    notes = []
    if log.problem or not log.complete:
        notes.append(log.status_line())
    if truth_gaps:
        notes.append(f"{truth_gaps} world/truth messages are missing from the log: the order "
                     f"parameter, degree and collision counts cannot all match")
    if arena is None:
        notes.append("no world/arena in the log: radio range unknown, no degree")
    cfg = (arena or {}).get("config", {})
    n = (cfg.get("run") or {}).get("agents") or (summary or {}).get("agents")
    routed = ((summary or {}).get("radio") or {}).get("routed_upto")
    if routed is not None:
        upto = {int(k): v for k, v in routed.items()}
        sent = sum(1 for s, q in tx if q <= upto.get(s, -1))
        delivered = sum(1 for s, q in rx if q <= upto.get(s, -1))
    else:
        notes.append("no routed_upto (no summary): every recorded send and delivery counted")
        sent, delivered = len(tx), len(rx)
    rounds = sent / max(1, n or 1) if sent else 0
    deg = float(np.mean(degrees)) if degrees else 0.0
    al = alive_at_summary if alive_at_summary is not None else alive
    m = {
        "agents": n,
        "duration_s": round(last_sim_t, 3) if last_sim_t is not None else None,
        "order_parameter": {
            "final": series[-1][1] if series else None,
            "steady_mean": steady_mean(series),
            "series": [list(p) for p in series],
        },
        "radio": {
            "sent": sent,
            "delivered": delivered,
            "range": arena["radio_range"] if arena else None,
            "mean_degree": round(deg, 3),
            "deliveries_per_round": round(delivered / rounds, 2) if rounds else 0.0,
            "n_times_degree": round((n or 0) * deg, 2),
            "all_to_all_per_round": (n or 0) * ((n or 0) - 1),
            "connected_fraction": round(float(np.mean([c == 1 for c in comps])), 4)
            if comps else None,
        },
        "collisions": {"agent_agent": hits_aa, "agent_obstacle": hits_ao},
        "agents_alive_end": sum(1 for v in al.values() if v),
        "liveliness_events": events_at_summary if events_at_summary is not None else events,
    }
    if summary is None:
        notes.append("no world/summary in the log: nothing to compare with")
    return {"metrics": m, "summary": summary, "notes": notes, "truth_messages": truths}


def _flat(d, prefix="") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def _close(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if math.isnan(a) or math.isnan(b):
            return False
        return abs(a - b) <= TOL_ABS + 1e-6 * abs(b)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    return a == b


def compare(metrics: dict, summary: dict) -> list[dict]:
    """One row per metric: the log's value, the live summary's, and whether they agree."""
    live = _flat(summary)
    if "liveliness_events" in live and isinstance(summary.get("liveliness_events"), list):
        live["liveliness_events"] = len(summary["liveliness_events"])
    rows = []
    for key, v in _flat(metrics).items():
        if key not in live:
            continue
        rows.append({"key": key, "log": v, "live": live[key], "match": _close(v, live[key])})
    return rows


def _short(v) -> str:
    if isinstance(v, list):
        return f"[{len(v)} items]"
    return str(v)


def print_metrics(res: dict, cmp: list[dict] | None, out=sys.stdout) -> None:
    w = out.write
    for note in res["notes"]:
        w(f"note: {note}\n")
    if cmp is None:
        for k, v in _flat(res["metrics"]).items():
            w(f"  {k:<36} {_short(v)}\n")
        return
    w(f"  {'metric':<36} {'from log':>14} {'live summary':>14}  match\n")
    for row in cmp:
        w(f"  {row['key']:<36} {_short(row['log']):>14} {_short(row['live']):>14}  "
          f"{'yes' if row['match'] else 'NO'}\n")
    bad = [r for r in cmp if not r["match"]]
    w(f"{len(cmp) - len(bad)}/{len(cmp)} metrics match the live summary\n")
