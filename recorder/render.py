"""``render FILE -o OUT.png [--gif OUT.gif]``: the picture of a run, from its recording alone.

Left: the arena (walls, obstacles) with every agent's true trajectory, its start and its end
pose with heading, and the radio links that carried packets in the run's last half second
(from the broker's delivery log). Right: the order parameter and the mean
radio degree over sim time (from ``world/truth``, with the same ``mesh.metrics`` formulas the
world uses), with injected faults marked. The GIF replays the positions with short trails.
Matplotlib with the Agg backend: no display needed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from mesh.metrics import mean_degree, order_parameter
from recorder.logfile import Log
from recorder.scene import heard_pairs

MAX_FRAMES = 300
LINKS_NS = 500_000_000       # the radio log's last half second draws the links


def load_tracks(path: str) -> dict:
    """Truth as arrays: times, per-agent positions/velocities (NaN when absent), arena."""
    log = Log(path)
    arena = None
    times, rows = [], []
    ids_seen: dict[int, int] = {}
    faults = []
    order, degree = [], []
    links: list[tuple[int, list, list]] = []        # the radio log's last LINKS_NS
    for e in log.messages({"/world/truth", "/world/arena", "/faults/event", "/radio/log"}):
        d = json.loads(e.data)
        if e.topic == "/radio/log":
            links.append((e.log_time, d.get("src") or [], d.get("dst") or []))
            while links and links[0][0] < e.log_time - LINKS_NS:
                links.pop(0)
        elif e.topic == "/world/truth":
            times.append(d["sim_t"])
            rows.append(d)
            for i in d["ids"]:
                ids_seen.setdefault(i, len(ids_seen))
            vel = np.column_stack([d["vx"], d["vy"]]) if d["ids"] else np.zeros((0, 2))
            pos = np.column_stack([d["x"], d["y"]]) if d["ids"] else np.zeros((0, 2))
            order.append(order_parameter(vel))
            degree.append(mean_degree(pos, arena["radio_range"]) if arena else math.nan)
        elif e.topic == "/world/arena" and arena is None:
            arena = {"size": d["size"], "obstacles": d["obstacles"],
                     "radio_range": d["radio_range"], "radius": d["radius"],
                     "config": d.get("config", {})}
        elif e.topic == "/faults/event":
            faults.append(d)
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
    return {"log": log, "arena": arena, "t": np.asarray(times), "wall_t": wall_t, "ids": ids,
            "x": x, "y": y, "vx": vx, "vy": vy, "order": np.asarray(order),
            "degree": np.asarray(degree), "faults": faults,
            "links": heard_pairs([x for _, x, _ in links], [y for _, _, y in links])}


def _fault_times(tr: dict) -> list[tuple[float, str, str]]:
    """(sim time, kind, phase) of each fault event, mapped through the truth wall clock."""
    out = []
    if not len(tr["t"]):
        return out
    for f in tr["faults"]:
        k = int(np.searchsorted(tr["wall_t"], f.get("t", 0.0)))
        k = min(max(k, 0), len(tr["t"]) - 1)
        out.append((float(tr["t"][k]), f.get("kind", "?"), f.get("phase", "")))
    return out


def _draw_arena(ax, arena: dict | None, tr: dict) -> None:
    from matplotlib.patches import Polygon, Rectangle
    if arena is not None:
        w, h = arena["size"]
        ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=2.0, ec="0.25"))
        for poly in arena["obstacles"]:
            ax.add_patch(Polygon(poly, closed=True, fc="#b8a48c", ec="#6b5a45", lw=1.0))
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


def render(path: str, out: str, gif: str | None = None, fps: float = 10.0) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = load_tracks(path)
    arena, t = tr["arena"], tr["t"]
    if not len(t):
        from recorder.logfile import LogError
        raise LogError(f"{path}: no world/truth messages to draw")
    cfg = (arena or {}).get("config", {})
    sc = (cfg.get("scenario") or {}).get("name", "?")
    run = (cfg.get("run") or {}).get("run", tr["log"].metadata.get("recorder", {}).get("run"))
    n = len(tr["ids"])
    cmap = plt.get_cmap("tab20" if n > 10 else "tab10")
    colors = [cmap(k % cmap.N) for k in range(n)]

    fig = plt.figure(figsize=(13, 6.2), dpi=110)
    gs = fig.add_gridspec(2, 2, width_ratios=[1.15, 1], hspace=0.32, wspace=0.22)
    ax = fig.add_subplot(gs[:, 0])
    _draw_arena(ax, arena, tr)
    for k in range(n):
        ax.plot(tr["x"][:, k], tr["y"][:, k], "-", color=colors[k], lw=1.0, alpha=0.85)
        f = np.flatnonzero(np.isfinite(tr["x"][:, k]))
        if len(f):
            ax.plot(tr["x"][f[0], k], tr["y"][f[0], k], "o", ms=3, color=colors[k], alpha=0.6)
    xe, ye, vxe, vye = (_last(tr[a]) for a in ("x", "y", "vx", "vy"))
    ok = np.isfinite(xe)
    col = {i: k for k, i in enumerate(tr["ids"])}
    for a, b in tr["links"]:
        ka, kb = col.get(a), col.get(b)
        if ka is not None and kb is not None and ok[ka] and ok[kb]:
            ax.plot([xe[ka], xe[kb]], [ye[ka], ye[kb]], "-", color="#2ca02c", lw=1.1, alpha=0.8)
    sp = np.hypot(vxe, vye)
    sp[sp < 1e-9] = 1.0
    ax.quiver(xe[ok], ye[ok], (vxe / sp)[ok], (vye / sp)[ok], color=[c for c, o in
              zip(colors, ok) if o], angles="xy", scale_units="xy", scale=0.9, width=0.004)
    ax.set_title(f"run {run}: {n} agents, {sc}, {t[-1]:.1f} s  (o start, arrow end heading, "
                 f"green: radio links heard at the end)", fontsize=10)

    faults = _fault_times(tr)
    a1 = fig.add_subplot(gs[0, 1])
    a1.plot(t, tr["order"], color="#1f77b4", lw=1.2)
    a1.set_ylim(-0.02, 1.02)
    a1.set_ylabel("order parameter")
    a1.grid(alpha=0.3)
    a2 = fig.add_subplot(gs[1, 1], sharex=a1)
    a2.plot(t, tr["degree"], color="#2ca02c", lw=1.2)
    a2.set_ylabel(f"mean radio degree (r={arena['radio_range'] if arena else '?'} m)")
    a2.set_ylim(0, float(np.nanmax(tr["degree"])) * 1.15 + 0.5 if np.isfinite(tr["degree"]).any()
                else 1.0)
    a2.set_xlabel("sim time (s)")
    a2.grid(alpha=0.3)
    for ft, kind, phase in faults:
        for a in (a1, a2):
            a.axvline(ft, color="#d62728" if phase != "end" else "#ff9896", lw=0.8, ls="--")
        a1.text(ft, 1.0, f" {kind}", color="#d62728", fontsize=7, va="top", rotation=90)
    fig.suptitle(f"{Path(path).name}", fontsize=9, color="0.4", y=0.995)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    files = [str(out)]
    if gif:
        files.append(_gif(tr, gif, fps, colors))
    return {"files": files, "frames": len(t), "agents": n}


def _gif(tr: dict, out: str, fps: float, colors) -> str:
    import matplotlib.pyplot as plt
    from PIL import Image

    t = tr["t"]
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    frames = int(min(MAX_FRAMES, max(1, span * fps)))
    picks = np.unique(np.searchsorted(t, np.linspace(t[0], t[-1], frames)))
    trail = max(1, int(round(2.0 / max(1e-3, np.median(np.diff(t)) if len(t) > 1 else 1))))
    fig = plt.figure(figsize=(5, 5), dpi=80)
    ax = fig.add_subplot(111)
    _draw_arena(ax, tr["arena"], tr)
    dots = ax.scatter(np.zeros(len(colors)), np.zeros(len(colors)), s=18, c=colors, zorder=3)
    lines = [ax.plot([], [], "-", color=c, lw=1.0, alpha=0.7)[0] for c in colors]
    title = ax.set_title("")
    images = []
    for k in picks:
        k0 = max(0, k - trail)
        for c, ln in enumerate(lines):
            ln.set_data(tr["x"][k0:k + 1, c], tr["y"][k0:k + 1, c])
        xy = np.column_stack([tr["x"][k], tr["y"][k]])
        dots.set_offsets(np.where(np.isfinite(xy), xy, -100.0))
        title.set_text(f"t={t[k]:5.1f} s  order={tr['order'][k]:.2f}")
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())
        images.append(Image.fromarray(rgba[..., :3].copy()).convert("P",
                                                                     palette=Image.ADAPTIVE))
    plt.close(fig)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out, save_all=True, append_images=images[1:], loop=0,
                   duration=int(1000 / max(0.1, fps)), optimize=False)
    return str(out)
