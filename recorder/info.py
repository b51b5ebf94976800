"""``info FILE``: what is in a recording, like ``ros2 bag info``.

Duration, messages, bytes and rates per topic, the agents seen, liveliness changes, faults,
and losses. Losses are recounted from the messages themselves (sequence gaps per sender, the
raw channel of rejected messages), so a broken file that has no final account still gets
one; the recorder's own account is shown beside it when the file has it.
"""

from __future__ import annotations

import json
import sys

from recorder.gaps import GapTracker
from recorder.logfile import Log
from recorder.wire import ALIVE_TOPIC, NOT_FROM_ONE, RAW_TOPIC, SEQ_STREAMS

FAULT_TOPIC = "/faults/event"


def info(path: str) -> dict:
    log = Log(path)
    per: dict[str, dict] = {}
    gaps = GapTracker()
    agents: set[int] = set()
    alive = {"up": 0, "down": 0}
    faults: list[dict] = []
    rejected: dict[str, int] = {}
    t0 = t1 = None
    n = 0
    for e in log.messages():
        n += 1
        p = per.get(e.topic)
        if p is None:
            p = per[e.topic] = {"messages": 0, "bytes": 0, "first_ns": e.log_time,
                                "last_ns": e.log_time}
        p["messages"] += 1
        p["bytes"] += len(e.data)
        if e.log_time < p["first_ns"]:
            p["first_ns"] = e.log_time
        if e.log_time > p["last_ns"]:
            p["last_ns"] = e.log_time
        t0 = e.log_time if t0 is None or e.log_time < t0 else t0
        t1 = e.log_time if t1 is None or e.log_time > t1 else t1
        if e.topic in SEQ_STREAMS:
            if e.sequence:
                sender = None
                if SEQ_STREAMS[e.topic]:
                    d = json.loads(e.data)
                    sender = d.get("id")
                    if isinstance(sender, int):
                        agents.add(sender)
                gaps.observe(e.topic, sender, e.sequence, e.topic not in NOT_FROM_ONE)
        elif e.topic == ALIVE_TOPIC:
            d = json.loads(e.data)
            alive[d.get("event", "up")] = alive.get(d.get("event", "up"), 0) + 1
            if isinstance(d.get("agent"), int):
                agents.add(d["agent"])
        elif e.topic == FAULT_TOPIC:
            d = json.loads(e.data)
            faults.append({"t": d.get("t"), "kind": d.get("kind"), "phase": d.get("phase"),
                           "agents": d.get("agents")})
        elif e.topic == RAW_TOPIC:
            d = json.loads(e.data)
            rejected[d.get("reason", "?")] = rejected.get(d.get("reason", "?"), 0) + 1
    duration = (t1 - t0) / 1e9 if n else 0.0
    for p in per.values():
        p["rate_hz"] = round(p["messages"] / duration, 2) if duration > 0 else None
    rec = log.metadata.get("recording")
    account = None
    if rec:
        account = {k: _maybe_json(rec.get(k)) for k in ("messages", "gaps", "lost", "rejected")}
    cfg = log.meta_json("config") or {}
    run_cfg = cfg.get("run", {}) if isinstance(cfg, dict) else {}
    sc = cfg.get("scenario", {}) if isinstance(cfg, dict) else {}
    return {
        "path": str(log.path), "bytes": log.size, "status": log.status_line(),
        "complete": log.complete and not log.problem, "problem": log.problem,
        "run": (log.metadata.get("recorder") or {}).get("run"),
        "scenario": sc.get("name"), "seed": run_cfg.get("seed"), "agents": run_cfg.get("agents"),
        "start_ns": t0, "end_ns": t1, "duration_s": round(duration, 3), "messages": n,
        "topics": dict(sorted(per.items())),
        "agents_seen": sorted(agents), "liveliness": alive, "faults": faults,
        "losses": {"gaps": gaps.total_gaps, "streams": gaps.by_stream(),
                   "rejected": sum(rejected.values()), "rejected_by_reason": rejected,
                   "recorder_lost": account.get("lost") if account else None},
        "recorder_account": account, "metadata": sorted(log.metadata),
    }


def _maybe_json(v):
    if v is None:
        return None
    try:
        return json.loads(v)
    except ValueError:
        return v


def print_info(r: dict, out=sys.stdout) -> None:
    w = out.write
    w(f"Files:             {r['path']}\n")
    w(f"Bytesize:          {r['bytes'] / 1e6:.2f} MB\n")
    w(f"Status:            {r['status']}\n")
    w(f"Run / scenario:    {r['run']} / {r['scenario']} (seed {r['seed']}, "
      f"{r['agents']} agents configured)\n")
    w(f"Duration:          {r['duration_s']:.3f} s\n")
    if r["start_ns"] is not None:
        w(f"Start / end:       {r['start_ns'] / 1e9:.3f} / {r['end_ns'] / 1e9:.3f} (Unix s)\n")
    w(f"Messages:          {r['messages']}\n")
    ag = r["agents_seen"]
    w(f"Agents seen:       {len(ag)} {_ranges(ag)}\n")
    lv = r["liveliness"]
    w(f"Liveliness:        {lv.get('up', 0)} up, {lv.get('down', 0)} down\n")
    w(f"Faults:            {len(r['faults'])}\n")
    for f in r["faults"][:20]:
        w(f"                   {f['kind']} {f['phase']} agents={f['agents']}\n")
    lo = r["losses"]
    w(f"Losses:            {lo['gaps']} sequence gaps, {lo['rejected']} rejected (kept raw)"
      + (f", {lo['recorder_lost']} lost by the recorder" if lo["recorder_lost"] is not None
         else "") + "\n")
    for s, v in lo["streams"].items():
        if v["gaps"] or v["restarts"] or v["reordered"]:
            w(f"                   {s}: {v['gaps']} gaps, {v['restarts']} restarts, "
              f"{v['reordered']} reordered over {v['senders']} senders\n")
    w("Topic information:\n")
    tw = max([len(t) for t in r["topics"]] + [5])
    w(f"  {'topic':<{tw}}  {'count':>8}  {'rate Hz':>9}  {'bytes':>10}\n")
    for t, p in r["topics"].items():
        rate = f"{p['rate_hz']:.1f}" if p["rate_hz"] is not None else "-"
        w(f"  {t:<{tw}}  {p['messages']:>8}  {rate:>9}  {p['bytes']:>10}\n")


def _ranges(ids: list[int]) -> str:
    if not ids:
        return ""
    out, start, prev = [], ids[0], ids[0]
    for i in ids[1:] + [None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(str(start) if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return "[" + ", ".join(out) + "]"
