"""``info FILE...``: what is in a recording, like ``ros2 bag info``.

Duration, messages, bytes and rates per topic, the agents seen, liveliness changes, faults,
radio deliveries, and losses. A complete file written by our recorder is answered from its
summary section alone (the statistics record, the channel list, and the ``recording``
account the recorder stores as metadata, reached through the metadata index): a few reads at
the end of the file however large it is, and no chunk is decompressed or CRC-checked
(``--scan`` does that). Any other file (a killed recorder's, a recovered one) is read
message by message and counted with the same ``Census`` the recorder uses, so a broken file
still gets an account; ``source`` says which way a report was made.
"""

from __future__ import annotations

import json
import sys

from recorder.census import Census, needs_fields
from recorder.logfile import Log, LogError


def info(path: str, scan: bool = False) -> dict:
    """The report of one file (``LogError`` if it is no recording at all)."""
    log = Log(path)
    if not scan:
        rep = _from_summary(log)
        if rep is not None:
            return rep
    return _from_scan(log)


def _from_summary(log: Log) -> dict | None:
    """The report from the summary section, or None when the file has no usable one."""
    from mcap.reader import make_reader
    try:
        with open(log.path, "rb") as f:
            reader = make_reader(f)
            summ = reader.get_summary()
            if summ is None or summ.statistics is None:
                return None
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except Exception:               # no footer, a damaged summary: read it the long way
        return None
    rec = meta.get("recording") or {}
    acc = {k: _maybe_json(v) for k, v in rec.items()}
    if (not isinstance(acc.get("topics"), dict) or not isinstance(acc.get("streams"), dict)
            or not all(isinstance(p, dict) for p in acc["topics"].values())):
        return None                 # not our recorder's account (or an older one)
    st = summ.statistics
    counts: dict[str, int] = {}
    for cid, ch in summ.channels.items():
        counts[ch.topic] = counts.get(ch.topic, 0) + st.channel_message_counts.get(cid, 0)
    topics = {t: dict(p) for t, p in acc["topics"].items()}
    agree = (st.message_count == acc.get("messages")
             and all(counts.get(t, 0) == p.get("messages") for t, p in topics.items())
             and set(counts) <= set(topics) | {t for t, c in counts.items() if c == 0})
    if not agree:                   # the account does not describe this file: count it
        return None
    census = {"messages": st.message_count,
              "start_ns": st.message_start_time if st.message_count else None,
              "end_ns": st.message_end_time if st.message_count else None, "topics": topics,
              **{k: acc.get(k) for k in ("agents_seen", "liveliness", "faults", "fault_events",
                                         "gaps", "streams", "rejected", "rejected_by_reason",
                                         "radio")}}
    return _report(log, census, meta, acc, source="summary section", complete=True,
                   status="complete (from the summary section; --scan reads and CRC-checks "
                          "every chunk)")


def _from_scan(log: Log) -> dict:
    c = Census()
    for e in log.messages():
        fields = None
        if needs_fields(e.topic):
            try:
                fields = json.loads(e.data)
            except ValueError:
                fields = None
        c.add(e.topic, e.log_time, len(e.data), fields, e.sequence)
    c.close()
    meta = dict(log.metadata)
    rec = meta.get("recording")
    acc = {k: _maybe_json(v) for k, v in rec.items()} if rec else None
    return _report(log, c.as_dict(), meta, acc, source="scan",
                   complete=log.complete and not log.problem, status=log.status_line(),
                   problem=log.problem)


def _report(log: Log, c: dict, meta: dict, acc: dict | None, source: str, complete: bool,
            status: str, problem: str | None = None) -> dict:
    cfg = _maybe_json((meta.get("config") or {}).get("json")) or {}
    # metadata of a recording: any part may be missing in an old or damaged file
    run_cfg = (cfg.get("run") or {}) if isinstance(cfg, dict) else {}
    sc = (cfg.get("scenario") or {}) if isinstance(cfg, dict) else {}
    t0, t1 = c["start_ns"], c["end_ns"]
    duration = (t1 - t0) / 1e9 if c["messages"] and t0 is not None else 0.0
    topics = c["topics"]
    for p in topics.values():
        p["rate_hz"] = round(p["messages"] / duration, 2) if duration > 0 else None
    account = {k: acc.get(k) for k in ("messages", "gaps", "lost", "rejected")} if acc else None
    return {
        "path": str(log.path), "bytes": log.size, "status": status, "source": source,
        "complete": complete, "problem": problem,
        "run": (meta.get("recorder") or {}).get("run"),
        "scenario": sc.get("name"), "seed": run_cfg.get("seed"), "agents": run_cfg.get("agents"),
        "start_ns": t0, "end_ns": t1, "duration_s": round(duration, 3),
        "messages": c["messages"], "topics": topics,
        "agents_seen": c["agents_seen"], "liveliness": c["liveliness"],
        "faults": c["faults"], "fault_events": c.get("fault_events", len(c["faults"])),
        "radio": c.get("radio") or {},
        "losses": {"gaps": c["gaps"], "streams": c["streams"], "rejected": c["rejected"],
                   "rejected_by_reason": c["rejected_by_reason"],
                   "recorder_lost": account.get("lost") if account else None},
        "recorder_account": account, "metadata": sorted(meta),
    }


def info_many(paths: list[str], scan: bool = False) -> tuple[list[dict], list[str]]:
    """Reports of every readable file, and one error line per file that is not."""
    reps, errors = [], []
    for p in paths:
        try:
            reps.append(info(p, scan=scan))
        except LogError as e:
            errors.append(str(e))
    return reps, errors


def _maybe_json(v):
    if v is None or not isinstance(v, str):
        return v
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
    w(f"Faults:            {r['fault_events']}\n")
    for f in r["faults"][:20]:
        w(f"                   {f['kind']} {f['phase']} agents={f['agents']}\n")
    ra = r["radio"]
    if ra.get("deliveries_logged") or ra.get("deliveries_counted") is not None:
        line = f"{ra.get('deliveries_logged', 0)} deliveries in the broker's log"
        if ra.get("deliveries_counted") is not None:
            line += (f" (its final account: {ra['deliveries_counted']}, "
                     f"{ra.get('deliveries_unknown') or 0} unknown)")
        w(f"Radio:             {line}\n")
    lo = r["losses"]
    w(f"Losses:            {lo['gaps']} missing by sequence number, {lo['rejected']} rejected "
      f"(kept raw)" + (f", {lo['recorder_lost']} lost by the recorder"
                       if lo["recorder_lost"] is not None else "") + "\n")
    for s, v in lo["streams"].items():
        if v["gaps"] or v["restarts"] or v["reordered"]:
            tail = f" ({v['tail']} after the last one seen)" if v.get("tail") else ""
            w(f"                   {s}: {v['gaps']} missing{tail}, {v['restarts']} restarts, "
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
