"""Start (and goal) layouts for scenarios that need more than random spawning.

A layout is a function ``(scenario, n, rng, arena) -> (starts, goals)`` where ``starts`` is a
list of n (x, y) and ``goals`` is a list of n (x, y) or None. Scenarios name one with
``layout = "NAME"``; ``random`` (the default) places agents in the spawn region.
"""

from __future__ import annotations

from typing import Callable

LAYOUTS: dict[str, Callable] = {}


def layout(name: str):
    def reg(fn):
        LAYOUTS[name] = fn
        return fn
    return reg


@layout("random")
def random_spawn(scenario, n, rng, arena):
    return arena.spawn_positions(n, rng), None


@layout("density")
def density_spawn(scenario, n, rng, arena):
    """Random spawn in a square centred on the spawn region whose area grows with n
    (``params.m2_per_agent``), so the radio degree stays about the same as the swarm grows:
    scale benchmarks compare like with like."""
    import math
    a = float(scenario.params.get("m2_per_agent", 11.0))
    x0, y0, x1, y1 = scenario.spawn
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = min(math.sqrt(n * a) / 2, cx - 1.0, cy - 1.0)
    return arena.spawn_positions(n, rng, box=(cx - half, cy - half, cx + half, cy + half)), None


# --- collision avoidance scenarios (issue 7) ----------------------------------------------
def _spaced(rng, n, box, min_d, taken=(), tries=200000):
    """n seeded points in box (x0, y0, x1, y1), pairwise >= min_d apart and from ``taken``."""
    x0, y0, x1, y1 = box
    out: list[tuple[float, float]] = []
    for _ in range(tries):
        if len(out) == n:
            return out
        x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        if all((x - a) ** 2 + (y - b) ** 2 >= min_d * min_d for a, b in (*out, *taken)):
            out.append((x, y))
    raise SystemExit(f"cannot place {n} points {min_d} m apart in {box}")


@layout("antipodal")
def antipodal(scenario, n, rng, arena):
    """n agents evenly on a circle (``params.circle_radius``, default fits the arena) around
    the arena's centre; each one's goal is the opposite point: every path crosses the centre."""
    import math
    w, h = scenario.arena
    R = float(scenario.params.get("circle_radius", 0.5 * min(w, h) - 1.5))
    cx, cy = w / 2, h / 2
    starts, goals = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        starts.append((cx + R * math.cos(a), cy + R * math.sin(a)))
        goals.append((cx - R * math.cos(a), cy - R * math.sin(a)))
    return starts, goals


@layout("crossing")
def crossing(scenario, n, rng, arena):
    """Two groups cross at right angles: the first half starts in a column on the west side
    and goes east, the second in a row on the south side and goes north (``params.gap``
    spacing in m)."""
    w, h = scenario.arena
    gap = float(scenario.params.get("gap", 1.0))
    na, nb = (n + 1) // 2, n // 2
    starts, goals = [], []
    cols = max(1, int(scenario.params.get("columns", 2)))
    for k in range(na):
        c, r = divmod(k, -(-na // cols))
        y = h / 2 + (r - (-(-na // cols) - 1) / 2) * gap
        starts.append((1.0 + c * gap, y))
        goals.append((w - 1.0 - c * gap, y))
    for k in range(nb):
        c, r = divmod(k, -(-nb // cols))
        x = w / 2 + (r - (-(-nb // cols) - 1) / 2) * gap
        starts.append((x, 1.0 + c * gap))
        goals.append((x, h - 1.0 - c * gap))
    return starts, goals


@layout("dense")
def dense(scenario, n, rng, arena):
    """Seeded random starts and random goals over the whole arena (1 m from the walls), each
    set at least ``params.min_spacing`` (default 4 radii) apart: the packing density is
    n / area, stated in the summary."""
    w, h = scenario.arena
    r = arena.cfg.radius
    d = float(scenario.params.get("min_spacing", 4 * r))
    box = (1.0, 1.0, w - 1.0, h - 1.0)
    starts = _spaced(rng, n, box, d)
    goals = _spaced(rng, n, box, d)
    return starts, goals


@layout("lattice")
def lattice(scenario, n, rng, arena):
    """Agents on a near-square grid of ``lattice_spacing`` metres (scenario params) centred in
    the spawn region, jittered by up to 10 % of the spacing: a connected multi-hop radio graph
    whose hop diameter grows with n (stage 2 measures CBBA rounds against it)."""
    import math
    s = float(scenario.params.get("lattice_spacing", 4.0))
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    x0, y0, x1, y1 = scenario.spawn
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    out = []
    for k in range(n):
        r, c = divmod(k, cols)
        x = cx + (c - (cols - 1) / 2) * s + rng.uniform(-0.1, 0.1) * s
        y = cy + (r - (rows - 1) / 2) * s + rng.uniform(-0.1, 0.1) * s
        if not arena.free_at(x, y, 2 * arena.cfg.radius):
            x, y = arena.spawn_positions(1, rng)[0]
        out.append((float(x), float(y)))
    return out, None
