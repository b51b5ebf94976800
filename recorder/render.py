"""``render FILE -o OUT.png [--gif OUT.gif]``: the picture of a run, from its recording alone.

Left, the map: the arena (walls, obstacles), every agent's true trajectory in its own colour
(the colours of the Foxglove scene, ``recorder/scene.py``) with its start and its end
position labelled with its id, the radio links that carried packets in the run's last half
second (from the broker's delivery log; bold, over everything else), and what the run was
for: where truth coverage swept and when (shaded by the time each cell was first swept),
the tasks (filled in the colour of the agent that serviced them, outlined in a claimant's
colour while only claimed), the avoidance goals, where faults hit.

Right, over sim time, the panels the run calls for (``recorder/mission.py`` folds them
from the recording):

- mission / allocation: one row per agent, its phase (flock, sweep, service) as coloured
  bars, a tick where it first claimed each task and a star where it serviced one; then
  truth coverage and tasks claimed / serviced over time; the consensus phase shaded;
- avoidance (goals in the layout): the closest gap between any two agents per tick (edge
  to edge), contacts, the share of agents at their goals;
- chaos (fault events): one row per agent a fault touched, each event, when liveliness and
  the neighbours noticed (the summary's ``faults.detected``), agents alive;
- always: the order parameter (and the honest agents' when some lied) and the mean radio
  degree, with the same ``mesh.metrics`` formulas the world uses.

The GIF replays the map: positions with short trails, the links of that moment, coverage
growing, tasks changing hands. Matplotlib with the Agg backend: no display needed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from mesh.metrics import mean_degree, order_parameter
from recorder.logfile import Log
from recorder.mission import MissionState, fault_label
from recorder.scene import agent_hex, class_bodies, heard_pairs

MAX_FRAMES = 300
LINKS_NS = 500_000_000       # the radio log's last half second draws the links
TOPICS = {"/world/truth", "/world/arena", "/faults/event", "/radio/log", "/radio/tx",
          "/agent/status", "/alive", "/world/summary"}
PHASE_COLORS = {"flock": "#9ecae1", "sweep": "#a1d99b", "service": "#fdae6b"}
FAULT_COLORS = {"crash": "#d62728", "kill": "#d62728", "hang": "#ff7f0e", "stop": "#ff7f0e",
                "restart": "#2ca02c", "respawn": "#2ca02c", "byzantine": "#9467bd"}
LINK_COLOR = "#111111"


def load_tracks(path: str) -> dict:
    """Truth as arrays (times, per-agent positions/velocities, NaN when absent), the radio
    log's links, and the run's story (``MissionState``) from one pass over the file."""
    log = Log(path)
    st = MissionState()
    times, rows, ticks_ns = [], [], []
    ids_seen: dict[int, int] = {}
    order, degree = [], []
    hits = []
    links: list[tuple[int, np.ndarray]] = []       # per radio/log message: pairs heard
    for e in log.messages(TOPICS):
        d = json.loads(e.data)
        if e.topic == "/radio/log":
            pairs = heard_pairs([d.get("src") or []], [d.get("dst") or []])
            links.append((e.log_time, np.asarray(pairs, dtype=np.int64).reshape(-1, 2)))
            continue
        st.feed(e.topic, d)
        if e.topic == "/world/truth":
            times.append(d["sim_t"])
            ticks_ns.append(e.log_time)
            rows.append(d)
            for i in d["ids"]:
                ids_seen.setdefault(i, len(ids_seen))
            vel = np.column_stack([d["vx"], d["vy"]]) if d["ids"] else np.zeros((0, 2))
            pos = np.column_stack([d["x"], d["y"]]) if d["ids"] else np.zeros((0, 2))
            order.append(order_parameter(vel))
            rr = st.arena["radio_range"] if st.arena is not None else None
            degree.append(mean_degree(pos, rr) if rr else math.nan)
            hits.append((d.get("hits_aa", 0), d.get("hits_ao", 0)))
    ids = sorted(ids_seen)
    col = {i: k for k, i in enumerate(ids)}
    n_t, n_a = len(rows), len(ids)
    x = np.full((n_t, n_a), np.nan)
    y = np.full((n_t, n_a), np.nan)
    vx = np.full((n_t, n_a), np.nan)
    vy = np.full((n_t, n_a), np.nan)
    wall_t = np.zeros(n_t)
    for k, d in enumerate(rows):
        c = [col[i] for i in d["ids"]]
        x[k, c], y[k, c], vx[k, c], vy[k, c] = d["x"], d["y"], d["vx"], d["vy"]
        wall_t[k] = d["t"]
    end_ns = ticks_ns[-1] if ticks_ns else 0
    last = [p for ns, p in links if end_ns - LINKS_NS <= ns <= end_ns]
    return {"log": log, "arena": st.arena, "state": st, "t": np.asarray(times),
            "wall_t": wall_t, "ticks_ns": np.asarray(ticks_ns, dtype=np.int64), "ids": ids,
            "x": x, "y": y, "vx": vx, "vy": vy, "order": np.asarray(order),
            "degree": np.asarray(degree), "hits": np.asarray(hits).reshape(-1, 2),
            "faults": [f for _, f in st.faults], "linklog": links,
            "links": _pairs(last)}


def _pairs(arrays: list[np.ndarray]) -> list[tuple[int, int]]:
    if not arrays:
        return []
    a = np.unique(np.concatenate(arrays), axis=0)
    return [(int(p), int(q)) for p, q in a]


def _links_at(tr: dict, k: int) -> list[tuple[int, int]]:
    """The pairs the radio log shows in the half second up to truth tick ``k``."""
    ns = int(tr["ticks_ns"][k])
    return _pairs([p for t, p in tr["linklog"] if ns - LINKS_NS <= t <= ns])


def _fault_times(tr: dict) -> list[tuple[float, str, str]]:
    """(sim time, kind, phase) of each fault event."""
    return [(t, f.get("kind", "?"), f.get("phase", "")) for t, f in tr["state"].faults]


def _draw_arena(ax, arena: dict | None, tr: dict) -> None:
    from matplotlib.patches import Polygon, Rectangle
    if arena is not None:
        w, h = arena["size"]
        ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=2.0, ec="0.25"))
        for poly in arena["obstacles"]:
            ax.add_patch(Polygon(poly, closed=True, fc="#b8a48c", ec="#6b5a45", lw=1.0,
                                 zorder=2))
        ax.set_xlim(-0.5, w + 0.5)
        ax.set_ylim(-0.5, h + 0.5)
    elif np.isfinite(tr["x"]).any():
        ax.set_xlim(np.nanmin(tr["x"]) - 1, np.nanmax(tr["x"]) + 1)
        ax.set_ylim(np.nanmin(tr["y"]) - 1, np.nanmax(tr["y"]) + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _last(a: np.ndarray) -> np.ndarray:
    """The last finite value of each column."""
    out = np.full(a.shape[1], np.nan)
    for c in range(a.shape[1]):
        f = np.flatnonzero(np.isfinite(a[:, c]))
        if len(f):
            out[c] = a[f[-1], c]
    return out


def _halo(lw=2.5):
    import matplotlib.patheffects as pe
    return [pe.withStroke(linewidth=lw, foreground="white")]


def _coverage_image(ax, st: MissionState, upto: float | None = None, end: float = 1.0):
    """Truth coverage on the map: each swept cell shaded by when it was first swept."""
    if st.cov is None or st.first_covered is None:
        return None
    fc = st.first_covered.copy()
    if upto is not None:
        fc[fc > upto] = np.nan
    fc[~st.cov.valid] = np.nan
    w, h = st.cov.nx * st.cov.cell, st.cov.ny * st.cov.cell
    return ax.imshow(np.ma.masked_invalid(fc), origin="lower", extent=(0, w, 0, h),
                     cmap="GnBu_r", vmin=0.0, vmax=max(end, 1e-3), alpha=0.45,
                     interpolation="nearest", zorder=0)


def _task_states_at(st: MissionState, t: float) -> list[dict]:
    """Each task's claimants and service as they stood at sim time ``t``."""
    if st.board is None:
        return []
    claims: dict[int, tuple] = {}
    for when, a, path in st.path_log:
        if when > t:
            break
        claims[a] = path
    out = []
    for k in st.task_states():
        k = dict(k)
        k["claimants"] = sorted(a for a, p in claims.items() if k["id"] in p)
        if k["at"] is not None and k["at"] > t:
            k["by"] = k["at"] = None
        out.append(k)
    return out


def _draw_tasks(ax, tasks: list[dict], labels: bool = True, ms: float = 9.0) -> list:
    arts = []
    for k in tasks:
        if k["by"] is not None:
            fc, ec, lw = agent_hex(k["by"]), "black", 1.6 if k["double"] else 0.8
            if k["double"]:
                ec = "#d62728"
        elif k["claimants"]:
            fc, ec, lw = "white", agent_hex(k["claimants"][0]), 2.0
        else:
            fc, ec, lw = "white", "0.45", 1.0
        arts += ax.plot(k["x"], k["y"], "s", ms=ms, mfc=fc, mec=ec, mew=lw, zorder=4)
        if labels:
            arts.append(ax.text(k["x"] + 0.3, k["y"] + 0.3, f"t{k['id']}", fontsize=6.5,
                                color="0.15", zorder=5, path_effects=_halo(2)))
    return arts


def _phase_bands(ax, st: MissionState, t_end: float) -> None:
    """Shade the mission's consensus phase and, from the first agent servicing, the
    service phase."""
    fs = st.flock_s
    if fs is not None:
        ax.axvspan(0, min(fs, t_end), color=PHASE_COLORS["flock"], alpha=0.25, lw=0)
        svc = [t for t, _, ph in st.phase_log if ph == "service"]
        if svc:
            ax.axvspan(min(svc), t_end, color=PHASE_COLORS["service"], alpha=0.15, lw=0)


def _panel_timeline(ax, tr: dict, t_end: float) -> None:
    """Per agent: its phases as bars, first claim of each task (|), service (star)."""
    st, ids = tr["state"], tr["ids"]
    row = {i: k for k, i in enumerate(ids)}
    segs: dict[int, list] = {}
    for t, a, ph in st.phase_log:
        segs.setdefault(a, []).append((t, ph))
    for a, ss in segs.items():
        if a not in row:
            continue
        for (t0, ph), nxt in zip(ss, ss[1:] + [(t_end, None)]):
            ax.barh(row[a], nxt[0] - t0, left=t0, height=0.7,
                    color=PHASE_COLORS.get(ph, "0.85"), lw=0)
    for t, a, j in st.claim_log:
        if a in row:
            ax.plot(t, row[a], "|", ms=7, mew=1.3, color="0.25")
    for j, (a, t) in (st.board.serviced.items() if st.board else ()):
        if a in row:
            ax.plot(t, row[a], "*", ms=10, mfc=agent_hex(a), mec="black", mew=0.6, zorder=4)
            ax.text(t, row[a] + 0.42, f"t{j}", fontsize=5.5, ha="center", va="bottom")
    ax.set_yticks(range(len(ids)))
    bodies = class_bodies(st.arena["roster"]) if st.arena else {}   # a team: "3 scout"
    ax.set_yticklabels([f"{i} {bodies[i][2]}" if i in bodies else str(i) for i in ids],
                       fontsize=6.5)
    for lab, i in zip(ax.get_yticklabels(), ids):
        lab.set_color(agent_hex(i))
        lab.set_fontweight("bold")
    ax.set_ylim(-0.6, len(ids) - 0.4)
    ax.invert_yaxis()
    ax.set_ylabel("agent")
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    handles = [Patch(color=c, label=p) for p, c in PHASE_COLORS.items()
               if any(ph == p for _, _, ph in st.phase_log)]
    if st.claim_log:
        handles.append(Line2D([], [], ls="", marker="|", color="0.25", label="first claim"))
    if st.board is not None and st.board.serviced:
        handles.append(Line2D([], [], ls="", marker="*", mfc="0.6", mec="black",
                              label="serviced"))
    if handles:
        ax.legend(handles=handles, fontsize=6.5, ncol=len(handles), loc="lower center",
                  bbox_to_anchor=(0.5, 1.0), frameon=False, handlelength=1.2)
    if st.flock_s is not None:
        ax.axvline(st.flock_s, color="#3182bd", lw=1.0, ls="--")


def _panel_progress(ax, tr: dict, t_end: float) -> None:
    """Truth coverage (left axis) and tasks claimed / serviced (right axis) over time."""
    st = tr["state"]
    _phase_bands(ax, st, t_end)
    handles = []
    if st.cov is not None and st.cov.series:
        s = np.asarray(st.cov.series)
        handles += ax.plot(s[:, 0], s[:, 1], color="#3182bd", lw=1.4, label="coverage")
        ax.axhline(0.95, color="#3182bd", lw=0.6, ls=":")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("coverage (truth)")
    ax.grid(alpha=0.3)
    if st.board is not None:
        n = len(st.board.tasks)
        a2 = ax.twinx()
        first = sorted({j: t for t, _, j in reversed(st.claim_log)}.values())
        done = sorted(t for _, t in st.board.serviced.values())
        for ts, c, lab in ((first, "0.45", "tasks claimed"), (done, "#e6550d", "serviced")):
            handles += a2.step([0.0, *ts, t_end], [0, *range(1, len(ts) + 1), len(ts)],
                               where="post", color=c, lw=1.4, label=lab)
        a2.set_ylim(-0.3, n + 0.5)
        a2.set_ylabel(f"tasks (of {n})")
    ax.legend(handles=handles, fontsize=6.5, loc="lower right")


def _panel_separation(ax, tr: dict, t_end: float) -> None:
    """Avoidance: the smallest gap between two agents (edge to edge) per truth tick,
    contacts, and the share of agents at their goals."""
    st, t = tr["state"], tr["t"]
    r = st.arena["radius"]                 # the panel is drawn only with an arena (_panels)
    bodies = class_bodies(st.arena["roster"])    # a team of classes: each disc its own radius
    gap = np.full(len(t), np.nan)
    goals = st.arena["goals"]
    at_goal = np.zeros(len(t))
    col_ids = np.asarray(tr["ids"])
    g = np.array([goals[i] if i < len(goals) and goals[i] else (np.nan, np.nan)
                  for i in col_ids], dtype=float).reshape(-1, 2)
    for k in range(len(t)):
        ok = np.isfinite(tr["x"][k])
        pos = np.column_stack([tr["x"][k, ok], tr["y"][k, ok]])
        if len(pos) > 1 and bodies:
            rad = np.array([bodies.get(int(i), (None, r))[1] for i in col_ids[ok]])
            pairs = cKDTree(pos).query_pairs(2 * float(rad.max()) + 3.0, output_type="ndarray")
            if len(pairs):
                d = np.hypot(*(pos[pairs[:, 0]] - pos[pairs[:, 1]]).T)
                gap[k] = float((d - rad[pairs[:, 0]] - rad[pairs[:, 1]]).min())
        elif len(pos) > 1:
            d, _ = cKDTree(pos).query(pos, k=2)
            gap[k] = float(d[:, 1].min()) - 2 * r
        if len(g):
            dist = np.hypot(tr["x"][k] - g[:, 0], tr["y"][k] - g[:, 1])
            at_goal[k] = np.mean(dist < 0.3)
    ax.plot(t, gap, color="#756bb1", lw=1.1, label="closest gap (truth ticks)")
    ax.axhline(0.0, color="#d62728", lw=0.8)
    ax.axhspan(0.0, 0.25, color="#fdd0a2", alpha=0.35, lw=0, label="near miss (< 0.25 m)")
    hit = np.flatnonzero(tr["hits"][:, 0] > 0) if len(tr["hits"]) else []
    if len(hit):
        ax.plot(t[hit], np.maximum(gap[hit], 0.0), "x", color="#d62728", ms=6,
                label=f"contact ({int(tr['hits'][:, 0].sum())} agent-agent)")
    s = st.summary or {}
    av = s.get("avoidance") or {}
    if isinstance(av.get("min_separation"), (int, float)):
        ax.axhline(av["min_separation"], color="#756bb1", lw=0.7, ls="--",
                   label=f"judge min {av['min_separation']:.3f} m")
    for ev in av.get("events") or []:
        if isinstance(ev, dict) and isinstance(ev.get("t"), (int, float)):
            ax.axvline(ev["t"], color="#d62728", lw=0.6, alpha=0.6)
    ax.set_ylabel("closest gap (m)")
    top = np.nanmax(gap) if np.isfinite(gap).any() else 1.0
    ax.set_ylim(min(-0.05, np.nanmin(gap) - 0.05) if np.isfinite(gap).any() else -0.05,
                min(top, 3.0) + 0.1)
    ax.grid(alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    if len(g) and np.isfinite(g).any():
        a2 = ax.twinx()
        handles += a2.plot(t, at_goal, color="#31a354", lw=1.2, label="share at goal")
        a2.set_ylim(-0.02, 1.02)
        a2.set_ylabel("at goal")
    ax.legend(handles=handles, fontsize=6.5, loc="upper right")


def _panel_faults(ax, tr: dict, t_end: float) -> None:
    """Chaos: each fault event on its agents' rows, when liveliness and the neighbours
    noticed (the summary's ``faults.detected``), and agents alive over time."""
    st = tr["state"]
    touched = sorted({i for _, f in st.faults for i in (f.get("agents") or [])
                      if isinstance(i, int)})
    row = {i: k for k, i in enumerate(touched)}
    for t, f in st.faults:
        kind = str(f.get("kind", "?"))
        c = FAULT_COLORS.get(kind, "#d62728")
        ags = [i for i in (f.get("agents") or []) if i in row]
        if f.get("phase") == "end":
            for i in ags:
                ax.plot(t, row[i], "|", ms=9, color=c)
            continue
        if not ags:
            ax.axvline(t, color=c, lw=0.8, ls="--")
            ax.text(t, -0.5, f" {fault_label(f)}", fontsize=6, color=c, rotation=90,
                    va="top")
        for i in ags:
            ax.plot(t, row[i], "v", ms=7, color=c)
            ax.text(t, row[i] - 0.3, f" {fault_label(f)}", fontsize=6, color=c)
    s = (st.summary or {}).get("faults") or {}
    ex = [e for e in s.get("executed") or [] if isinstance(e, dict)
          and e.get("op") in ("kill", "stop", "respawn")]
    det = [d for d in s.get("detected") or [] if isinstance(d, dict)]
    for e, d in zip(ex, det):
        t0, i = e.get("sim_t"), d.get("agent")
        if not isinstance(t0, (int, float)) or i not in row:
            continue
        for key, m, lab in (("latency_s", "o", "liveliness"), ("neighbour_latency_s", "D",
                                                                 "neighbours")):
            lat = d.get(key)
            if isinstance(lat, (int, float)):
                ax.plot([t0, t0 + lat], [row[i], row[i]], "-", color="0.5", lw=0.8)
                ax.plot(t0 + lat, row[i], m, ms=5, mfc="white", mec="0.2",
                        label=f"noticed by {lab}")
    ax.set_yticks(range(len(touched)))
    ax.set_yticklabels([str(i) for i in touched], fontsize=7)
    for lab, i in zip(ax.get_yticklabels(), touched):
        lab.set_color(agent_hex(i))
        lab.set_fontweight("bold")
    ax.set_ylim(-0.8, max(0, len(touched) - 1) + 0.8)
    ax.invert_yaxis()
    ax.set_ylabel("agent hit")
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    alive = _alive_series(st, t_end)
    if alive:
        a2 = ax.twinx()
        ts, ns = zip(*alive)
        uniq["agents alive"] = a2.step(ts, ns, where="post", color="0.3", lw=1.0,
                                       alpha=0.7)[0]
        a2.set_ylim(0, max(ns) + 1)
        a2.set_ylabel("alive")
    if uniq:
        ax.legend(list(uniq.values()), list(uniq.keys()), fontsize=6.5, loc="lower right")


def _alive_series(st: MissionState, t_end: float) -> list[tuple[float, int]]:
    alive: set = set()
    out = []
    for t, i, up in st.alive_log:
        (alive.add if up else alive.discard)(i)
        out.append((t, len(alive)))
    if out:
        out.append((t_end, len(alive)))
    return out


def _panel_order(ax, tr: dict, t_end: float, bottom: bool) -> None:
    st, t = tr["state"], tr["t"]
    _phase_bands(ax, st, t_end)
    handles = ax.plot(t, tr["order"], color="#1f77b4", lw=1.2, label="order parameter")
    honest = (st.summary or {}).get("honest_order_parameter") or {}
    ser = honest.get("series") or []
    if ser and (st.summary or {}).get("byzantine"):
        s = np.asarray(ser, dtype=float)
        handles += ax.plot(s[:, 0], s[:, 1], color="#9467bd", lw=1.1, label="honest agents")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("order parameter")
    ax.grid(alpha=0.3)
    a2 = ax.twinx()
    rr = st.arena["radio_range"] if st.arena is not None else "?"
    handles += a2.plot(t, tr["degree"], color="#2ca02c", lw=1.0, alpha=0.8,
                       label=f"mean radio degree (r={rr} m)")
    a2.set_ylim(0, float(np.nanmax(tr["degree"])) * 1.15 + 0.5
                if np.isfinite(tr["degree"]).any() else 1.0)
    a2.set_ylabel("radio degree")
    for ft, kind, phase in _fault_times(tr):
        ax.axvline(ft, color="#d62728" if phase != "end" else "#ff9896", lw=0.7, ls="--")
    ax.legend(handles=handles, fontsize=6.5, loc="lower right")


def _panels(tr: dict) -> list[str]:
    st = tr["state"]
    out = []
    if st.phase_log or st.board is not None:
        out.append("timeline")
    if st.cov is not None or st.board is not None:
        out.append("progress")
    goals = st.arena["goals"] if st.arena is not None else []
    contacts = ((st.summary or {}).get("avoidance") or {}).get("collisions") or 0
    if st.arena is not None and (any(goals) or contacts
                                 or (len(tr["hits"]) and tr["hits"][:, 0].any())):
        out.append("separation")
    if st.faults:
        out.append("faults")
    out.append("order")
    return out


def _title(tr: dict, run, n: int, sc: str) -> str:
    st, t = tr["state"], tr["t"]
    bits = [f"run {run}: {n} agents, {sc}, {t[-1]:.1f} s"]
    if st.flock_s is not None:
        svc = [x for x, _, ph in st.phase_log if ph == "service"]
        bits.append(f"consensus 0-{st.flock_s:g} s, then sweep"
                    + (f", service from {min(svc):.1f} s" if svc else ""))
    if st.board is not None:
        bits.append(f"{len(st.board.serviced)}/{len(st.board.tasks)} tasks serviced"
                    + (f" (all by {st.board.all_serviced_s:.1f} s)"
                       if st.board.all_serviced_s is not None else ""))
    if st.cov is not None:
        bits.append(f"{st.cov.fraction():.0%} covered")
    if st.faults:
        bits.append(f"{sum(1 for _, f in st.faults if f.get('phase') != 'end')} fault events")
    return "; ".join(bits)


def _draw_map(ax, tr: dict) -> None:
    st = tr["state"]
    arena = tr["arena"]
    t_end = float(tr["t"][-1])
    _draw_arena(ax, arena, tr)
    im = _coverage_image(ax, st, end=t_end)
    if im is not None:
        cb = ax.figure.colorbar(im, ax=ax, fraction=0.035, pad=0.01)
        cb.set_label("first swept at (s)", fontsize=7)
        cb.ax.tick_params(labelsize=6)
    for k, i in enumerate(tr["ids"]):
        c = agent_hex(i)
        ax.plot(tr["x"][:, k], tr["y"][:, k], "-", color=c, lw=0.9, alpha=0.75, zorder=3)
        f = np.flatnonzero(np.isfinite(tr["x"][:, k]))
        if len(f):
            ax.plot(tr["x"][f[0], k], tr["y"][f[0], k], "o", ms=3.5, mfc="white", mec=c,
                    mew=1.0, zorder=3)
    goals = (arena or {}).get("goals") or []
    for i, g in enumerate(goals):
        if g:
            ax.plot(g[0], g[1], "x", ms=6, mew=1.6, color=agent_hex(i), zorder=3)
    _draw_tasks(ax, st.task_states())
    xe, ye = _last(tr["x"]), _last(tr["y"])
    ok = np.isfinite(xe)
    col = {i: k for k, i in enumerate(tr["ids"])}
    for a, b in tr["links"]:
        ka, kb = col.get(a), col.get(b)
        if ka is not None and kb is not None and ok[ka] and ok[kb]:
            ax.plot([xe[ka], xe[kb]], [ye[ka], ye[kb]], "-", color=LINK_COLOR, lw=1.5,
                    alpha=0.75, zorder=6, path_effects=_halo(3.2))
    for k, i in enumerate(tr["ids"]):
        if ok[k]:
            ax.plot(xe[k], ye[k], "o", ms=8, mfc=agent_hex(i), mec="black", mew=0.8, zorder=7)
            ax.text(xe[k] + 0.25, ye[k] + 0.25, str(i), fontsize=8, fontweight="bold",
                    color=agent_hex(i), zorder=8, path_effects=_halo(2.5))
    t_of = tr["t"]
    for t, f in st.faults:
        if f.get("phase") == "end":
            continue
        k = min(int(np.searchsorted(t_of, t)), len(t_of) - 1)
        for i in f.get("agents") or []:
            c = col.get(i)
            if c is not None and np.isfinite(tr["x"][k, c]):
                ax.plot(tr["x"][k, c], tr["y"][k, c], "X", ms=9, color="#d62728",
                        mec="white", zorder=8)
                ax.text(tr["x"][k, c], tr["y"][k, c] - 0.6, fault_label(f), fontsize=6.5,
                        color="#d62728", ha="center", zorder=8, path_effects=_halo(2))
    what = "o start, ● end with id, black: radio links heard in the last 0.5 s"
    if st.board is not None:
        what += ", ■ task (filled: serviced by, outlined: claimed by)"
    ax.set_title(what, fontsize=7.5)


def render(path: str, out: str, gif: str | None = None, fps: float = 10.0) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = load_tracks(path)
    t = tr["t"]
    if not len(t):
        from recorder.logfile import LogError
        raise LogError(f"{path}: no world/truth messages to draw")
    cfg = tr["state"].config
    sc = cfg.scenario.name if cfg is not None else "?"
    run = cfg.run.run if cfg is not None else (tr["log"].metadata.get("recorder") or {}).get("run")
    n = len(tr["ids"])
    t_end = float(t[-1])
    panels = _panels(tr)
    heights = {"timeline": max(1.6, 0.16 * n + 0.6), "progress": 1.5, "separation": 1.6,
               "faults": max(1.3, 0.3 * len({i for _, f in tr["state"].faults
                                               for i in (f.get("agents") or [])}) + 0.7),
               "order": 1.5}
    hs = [heights[p] for p in panels]
    fig = plt.figure(figsize=(15, max(6.4, sum(hs) + 0.5 * len(hs) + 0.6)), dpi=110)
    gs = fig.add_gridspec(len(panels), 2, width_ratios=[1.1, 1], height_ratios=hs,
                          hspace=0.45, wspace=0.22)
    ax = fig.add_subplot(gs[:, 0])
    _draw_map(ax, tr)
    first = None
    for k, p in enumerate(panels):
        a = fig.add_subplot(gs[k, 1], sharex=first)
        first = first or a
        if p == "timeline":
            _panel_timeline(a, tr, t_end)
        elif p == "progress":
            _panel_progress(a, tr, t_end)
        elif p == "separation":
            _panel_separation(a, tr, t_end)
        elif p == "faults":
            _panel_faults(a, tr, t_end)
        else:
            _panel_order(a, tr, t_end, k == len(panels) - 1)
        if k < len(panels) - 1:
            a.tick_params(labelbottom=False)
    first.set_xlim(0, t_end)
    a.set_xlabel("sim time (s)")
    fig.suptitle(_title(tr, run, n, sc), fontsize=10.5, y=0.995)
    fig.text(0.99, 0.003, Path(path).name, fontsize=7, color="0.5", ha="right")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    files = [str(out)]
    if gif:
        files.append(_gif(tr, gif, fps))
    return {"files": files, "frames": len(t), "agents": n, "panels": panels}


def _gif(tr: dict, out: str, fps: float, size: float = 5.0, dpi: int = 80) -> str:
    import matplotlib.pyplot as plt
    from PIL import Image

    st, t = tr["state"], tr["t"]
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    frames = int(min(MAX_FRAMES, max(1, span * fps)))
    picks = np.unique(np.searchsorted(t, np.linspace(t[0], t[-1], frames)))
    picks = picks[picks < len(t)]
    trail = max(1, int(round(2.0 / max(1e-3, np.median(np.diff(t)) if len(t) > 1 else 1))))
    colors = [agent_hex(i) for i in tr["ids"]]
    fig = plt.figure(figsize=(size, size), dpi=dpi)
    ax = fig.add_subplot(111)
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.11, top=0.92)
    _draw_arena(ax, tr["arena"], tr)
    goals = (tr["arena"] or {}).get("goals") or []
    for i, g in enumerate(goals):
        if g:
            ax.plot(g[0], g[1], "x", ms=5, mew=1.3, color=agent_hex(i), zorder=3)
    dots = ax.scatter(np.zeros(len(colors)), np.zeros(len(colors)), s=30, c=colors,
                      edgecolors="black", linewidths=0.6, zorder=7)
    lines = [ax.plot([], [], "-", color=c, lw=1.0, alpha=0.8, zorder=3)[0] for c in colors]
    labels = [ax.text(0, 0, str(i), fontsize=7, fontweight="bold", color=agent_hex(i),
                      zorder=8, path_effects=_halo(2)) for i in tr["ids"]]
    from matplotlib.collections import LineCollection
    links = LineCollection([], colors=LINK_COLOR, linewidths=1.0, alpha=0.55, zorder=6)
    ax.add_collection(links)
    title = ax.set_title("", fontsize=9)
    col = {i: k for k, i in enumerate(tr["ids"])}
    dynamic: list = []

    def frame(k):
        nonlocal dynamic
        for a in dynamic:
            a.remove()
        dynamic = []
        now = float(t[k])
        im = _coverage_image(ax, st, upto=now, end=float(t[-1]))
        if im is not None:
            dynamic.append(im)
        dynamic += _draw_tasks(ax, _task_states_at(st, now), labels=False, ms=7)
        k0 = max(0, k - trail)
        for c, ln in enumerate(lines):
            ln.set_data(tr["x"][k0:k + 1, c], tr["y"][k0:k + 1, c])
        xy = np.column_stack([tr["x"][k], tr["y"][k]])
        okr = np.isfinite(xy).all(axis=1)
        dots.set_offsets(np.where(np.isfinite(xy), xy, -100.0))
        for c, lab in enumerate(labels):
            lab.set_visible(bool(okr[c]))
            if okr[c]:
                lab.set_position((xy[c, 0] + 0.25, xy[c, 1] + 0.25))
        segs = []
        for a, b in _links_at(tr, k):
            ka, kb = col.get(a), col.get(b)
            if ka is not None and kb is not None and okr[ka] and okr[kb]:
                segs.append([xy[ka], xy[kb]])
        links.set_segments(segs)
        bits = [f"t={now:5.1f} s"]
        if st.mode == "mission":
            ph = ("consensus" if now < (st.flock_s or 0) else
                  "service" if any(x <= now and p == "service" for x, _, p in st.phase_log)
                  else "sweep")
            bits.append(ph)
        else:
            bits.append(f"order={tr['order'][k]:.2f}")
        if st.cov is not None:
            fc = st.first_covered[st.cov.valid]
            bits.append(f"covered {np.mean(fc <= now):.0%}")
        if st.board is not None:
            done = sum(1 for _, x in st.board.serviced.values() if x <= now)
            bits.append(f"tasks {done}/{len(st.board.tasks)}")
        down = [f for x, f in st.faults if x <= now and now - x < 3.0 and f.get("phase") != "end"]
        if down:
            bits.append(fault_label(down[-1]) + " " + ",".join(map(str, down[-1].get("agents")
                                                                  or [])))
        title.set_text("  ".join(bits))
        fig.canvas.draw()
        return Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())

    # one palette for every frame, from the first, middle and last frames side by side and
    # a swatch of every agent's colour (small dots alone lose theirs to the anti-aliasing)
    probe = [frame(k) for k in (picks[0], picks[len(picks) // 2], picks[-1])]
    w, h = probe[0].size
    sheet = Image.new("RGB", (w * len(probe), h + 40), "white")
    for j, im in enumerate(probe):
        sheet.paste(im, (j * w, 0))
    for j, c in enumerate(sorted(set(colors))):
        sheet.paste(Image.new("RGB", (40, 40), c), (j * 40 % sheet.size[0], h))
    palette = sheet.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    images = [frame(k).quantize(palette=palette, dither=Image.Dither.NONE) for k in picks]
    plt.close(fig)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out, save_all=True, append_images=images[1:], loop=0,
                   duration=int(1000 / max(0.1, fps)), optimize=True)
    return str(out)
