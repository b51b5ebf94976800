"""The run's summary, assembled from the world core's measures and every plugin's sections:
one function for every shell (the Zenoh world, world/node.py; the in-process swarm,
inproc/swarm.py), so both write the same keys.

The shell owns the run's own sections (``agents``, ``duration_s``, ``real_time_factor``,
``order_parameter``, ``agents_alive_end``, ``liveliness_events``, ``status_seq``,
``world_tick_ms``, ``params``, ``ended_by``, ...) and ``rejected``; each plugin owns the
sections it returns (world/plugin.py). A section written twice is an error.
"""

from __future__ import annotations

import sys

from mesh.metrics import percentiles, steady_mean


def build_summary(core, cfg, sc, run: str, plugins, rejections, *, wall_s: float,
                  startup_s: float, ended_by: str | None, agent_pids: list, alive: set,
                  statuses: dict, liveliness: list, tick_ms: list) -> dict:
    """The summary of a run that ended: ``core`` the world core (world/core.py), ``cfg`` /
    ``sc`` the run config and scenario, ``rejections`` the world's own, ``statuses`` the
    last Status taken from each agent, ``liveliness`` the run's up/down events."""
    end = core.end_view(wall_s, statuses, liveliness)
    series = list(core.order_series)
    summary = {
        "agents": core.n,
        "scenario": sc.name,
        "seed": cfg.seed,
        "run": run,
        "duration_s": round(core.sim_t, 3),
        "wall_s": round(wall_s, 3),
        "real_time_factor": round(core.sim_t / wall_s, 4) if wall_s > 0 else None,
        "startup_s": round(startup_s, 3),
        "ended_by": ended_by,
        "agent_pids": list(agent_pids),
        "order_parameter": {"final": series[-1][1] if series else None,
                            "steady_mean": steady_mean(series), "series": series},
        "agents_alive_end": len(alive),
        # the last Status taken from each agent: every figure from agent reports used
        # these (a recording re-scores the same ones)
        "status_seq": {str(i): st.seq for i, st in sorted(statuses.items())},
        "liveliness_events": list(liveliness),     # as of the run's end
        "world_tick_ms": percentiles(tick_ms),
        "params": {"eta": sc.eta, "speed": sc.speed,
                   "density_per_m2": round(core.density(), 5), "rate_hz": cfg.rate},
    }
    if core.roster.declared:
        summary["classes"] = core.roster.describe()
    for p in plugins:
        for section, value in p.summary(end).items():
            if section in summary:
                raise RuntimeError(f"summary section {section!r} written twice "
                                   f"(plugin {p.name})")
            summary[section] = value
    rej = summary["rejected"] = rejected(rejections, statuses, plugins)
    summary["rejected_messages"] = sum(sum(rej[who].values())
                                       for who in ("world", "agents", "broker"))
    return summary


def rejected(rejections, statuses, plugins) -> dict:
    """Rejections by who caught them, and totals by kind: ``malformed`` (every decode
    failure), ``spoofed`` (a sender id that is not the key's, caught by a receiver, plus
    spoofs the router dropped), ``unauthorized`` (refused joins), ``overflow`` (an
    inbox full)."""
    agents: dict[str, int] = {}
    for s in statuses.values():
        for reason, count in s.rejected.items():
            if isinstance(count, int):
                agents[reason] = agents.get(reason, 0) + count
    extra: dict[str, dict] = {}
    for p in plugins:
        for who, counts in p.rejected().items():
            extra.setdefault(who, {})
            for k, v in counts.items():
                extra[who][k] = extra[who].get(k, 0) + v
    parts = {"world": rejections.snapshot(), "agents": agents,
             "broker": extra.pop("broker", {})}
    router = extra.pop("router", {})
    counted = list(parts.values())

    def total(*names):
        return sum(int(d.get(k, 0)) for d in counted for k in names)
    out = dict(parts)
    out["malformed"] = total("oversize", "malformed", "version", "kind", "schema", "type",
                             "nonfinite", "range", "unknown_id")
    out["spoofed_at_router"] = router.get("spoofed", 0)
    out["spoofed"] = total("spoofed") + out["spoofed_at_router"]
    out["unauthorized"] = total("unauthorized") + router.get("unauthorized", 0)
    out["overflow"] = total("overflow")
    out["total"] = out["malformed"] + out["spoofed"] + out["unauthorized"] + out["overflow"]
    return out


def _ms(v) -> str:
    return "-" if v is None else f"{v:.1f}"


def print_table(s: dict, out=sys.stdout) -> None:
    op = s["order_parameter"]
    r = s.get("radio", {})
    rows = [
        ("agents / scenario / seed", f"{s['agents']} / {s['scenario']} / {s['seed']}"),
        ("duration (sim s) / RTF", f"{s['duration_s']} / {s['real_time_factor']}"),
        ("order parameter final / steady", f"{op['final']} / {op['steady_mean']}"),
    ]
    if r:
        rows += [
            ("mean radio degree / connected", f"{r['mean_degree']} / {r['connected_fraction']}"),
            ("deliveries per round", f"{r['deliveries_per_round']} (n*d={r['n_times_degree']}, "
                                     f"n(n-1)={r['all_to_all_per_round']})"),
            ("radio sent / delivered", f"{r['sent']} / {r['delivered']} (range drop "
                                       f"{r['dropped_range']}, loss {r['dropped_loss']})"),
            ("radio latency ms p50 / p99", f"{r['latency_ms']['p50']} / {r['latency_ms']['p99']}"),
            *([(f"  once settled (after {r['latency_settled_ms']['after_s']:g} s)",
                f"{r['latency_settled_ms']['p50']} / {r['latency_settled_ms']['p99']}")]
              if (r.get("latency_settled_ms") or {}).get("p99") is not None else []),
            *([("  broker: bus to it / in it, p50 / p99",
                f"{r['broker_latency_parts_ms']['to_broker']['p50']} / "
                f"{r['broker_latency_parts_ms']['to_broker']['p99']}, "
                f"{r['broker_latency_parts_ms']['in_broker']['p50']} / "
                f"{r['broker_latency_parts_ms']['in_broker']['p99']}")]
              if ((r.get("broker_latency_parts_ms") or {}).get("in_broker") or {}).get("p99")
              is not None else []),
            ("radio late drops / batches", f"{r['late']['total']} "
                                           f"({100.0 * r['late']['total'] / max(1, r['delivered']):.2f} %) / "
                                           f"{r['broker']['batches']}"),
        ]
    c = s.get("collisions", {})
    rows += [
        ("collisions agent-agent / obstacle", f"{c.get('agent_agent')} / "
                                              f"{c.get('agent_obstacle')}"),
        ("rejected messages", str(s["rejected_messages"])),
        ("agents alive at end", str(s["agents_alive_end"])),
    ]
    if "goal" in s:
        g = s["goal"]
        rows.append(("goal reached / time s", f"{g['reached']} / {g['time_s']}"))
        rows.append(("path / shortest (m)", f"{g['path_length']} / {g['shortest_length']} "
                                            f"(ratio {g['ratio']})"))
    cs = s.get("consensus")
    if cs:
        rows.append((f"order after consensus phase ({cs['flock_s']} s)", str(cs["order_parameter"])))
    cv = s.get("coverage")
    if cv:
        rows.append(("coverage / time to 95 % s (x T0)",
                     f"{cv['fraction']} / {cv['time_to_95_s']} ({cv.get('time_to_95_over_floor')})"))
    al = s.get("allocation")
    if al:
        rows.append(("tasks claimed / double / cost gap",
                     f"{al['claimed']}/{al['tasks']} / {al['double_assigned']} / "
                     f"{al.get('cost_gap')}"))
        rows.append(("tasks serviced / all by s", f"{al['serviced']}/{al['tasks']} / "
                                                  f"{al.get('all_serviced_s')}"))
        for name, c in (al.get("by_class") or {}).items():
            rows.append((f"  class {name}: agents / claimed / serviced",
                         f"{c['agents']} / {c['claimed']} / {c['serviced']}"))
        if al.get("by_class"):
            rows.append(("capability violations", str(al.get("capability_violations"))))
    mp = s.get("mapping")
    if mp:
        rows.append(("map error / observed / B per agent s",
                     f"{mp['error']} / {mp['observed_fraction']} / {mp['bytes_per_agent_s']}"))
    av = s.get("avoidance")
    if av and av.get("completed") is not None and s.get("goal") is None and av.get("arrived"):
        rows.append(("avoidance completed / time s / min gap",
                     f"{av['completed']} / {av['completion_time_s']} / {av['min_separation']}"))
    ft = s.get("faults")
    if ft and ft.get("events"):
        det = ft.get("detected") or []
        rows.append(("faults / detected", f"{len(ft['events'])} / {len(det)}"))
        hop = s.get("honest_order_parameter")
        if hop:
            rows.append(("honest order final / steady", f"{hop['final']} / {hop['steady_mean']}"))
    w = max(len(a) for a, _ in rows)
    print("-" * (w + 40), file=out)
    for a, b in rows:
        print(f"{a:<{w}}  {b}", file=out)
    print("-" * (w + 40), file=out)
