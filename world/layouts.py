"""Start (and goal) layouts for scenarios that need more than random spawning.

A layout is a function ``(scenario, n, rng, arena) -> (starts, goals)`` where ``starts`` is a
list of n (x, y) and ``goals`` is a list of n (x, y) or None. Scenarios name one with
``layout = "NAME"``; ``random`` (the default) places agents in the spawn region.

Every layout takes any n. Up to the scenario's ``reference_agents`` it gives exactly the
layout the scenario was drawn for; beyond that it grows at the same density (a spawn region
of the same area per agent, rings at the same spacing, more columns) inside the arena. When
the arena cannot hold n at that density the layout raises SystemExit with one line that says
how many it holds and what arena n would need.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

LAYOUTS: dict[str, Callable] = {}
FULL = 1 << 30          # sub-seed index of the placement over the whole allowed region


def layout(name: str):
    def reg(fn):
        LAYOUTS[name] = fn
        return fn
    return reg


# --- geometry of regions (pure) -------------------------------------------------------------
def clip_area(poly, box) -> float:
    """Area of a convex polygon inside the box (x0, y0, x1, y1) (Sutherland-Hodgman)."""
    pts = [tuple(map(float, p)) for p in poly]
    x0, y0, x1, y1 = box
    for axis, bound, keep_below in ((0, x0, False), (0, x1, True), (1, y0, False),
                                    (1, y1, True)):
        out = []
        for k, p in enumerate(pts):
            q = pts[k - 1]
            p_in = p[axis] <= bound if keep_below else p[axis] >= bound
            q_in = q[axis] <= bound if keep_below else q[axis] >= bound
            if p_in != q_in:
                f = (bound - q[axis]) / (p[axis] - q[axis])
                out.append((q[0] + f * (p[0] - q[0]), q[1] + f * (p[1] - q[1])))
            if p_in:
                out.append(p)
        pts = out
        if not pts:
            return 0.0
    x = np.array([p[0] for p in pts])
    y = np.array([p[1] for p in pts])
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def free_area(box, obstacles) -> float:
    """Area of the box not covered by obstacles (m^2)."""
    x0, y0, x1, y1 = box
    return max(0.0, (x1 - x0) * (y1 - y0) - sum(clip_area(p, box) for p in obstacles))


def grown_box(box, lam: float, bounds):
    """``box`` scaled by ``lam`` about its centre (a degenerate box grows as a unit square),
    clipped to ``bounds``."""
    x0, y0, x1, y1 = box
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    hx, hy = (x1 - x0) / 2, (y1 - y0) / 2
    if hx <= 0 or hy <= 0:
        hx = hy = 0.5
    bx0, by0, bx1, by1 = bounds
    return (max(bx0, cx - lam * hx), max(by0, cy - lam * hy),
            min(bx1, cx + lam * hx), min(by1, cy + lam * hy))


def pack(rng: np.random.Generator, n: int | None, box, spacing: float, free_at,
         taken=()) -> list[tuple[float, float]]:
    """Seeded random sequential placement run to (near) saturation: candidates on a jittered
    grid of spacing/16 over the box, tried in a random order, kept when free and at least
    ``spacing`` from every kept point (and from ``taken``). Stops at n (None: all it holds).

    Why: drawing points until one fits (``Arena.spawn_positions``) slows to a stall as the
    region fills; this always ends, with as many as random placement can fit."""
    x0, y0, x1, y1 = box
    h = max(spacing / 16, math.sqrt(max((x1 - x0) * (y1 - y0), 1e-12) / 400000))
    nx, ny = max(1, int(math.ceil((x1 - x0) / h))), max(1, int(math.ceil((y1 - y0) / h)))
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    cx = np.minimum(x0 + (gx.ravel() + rng.uniform(0, 1, gx.size)) * h, x1)
    cy = np.minimum(y0 + (gy.ravel() + rng.uniform(0, 1, gy.size)) * h, y1)
    order = rng.permutation(gx.size)
    d2 = spacing * spacing
    cells: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for p in taken:
        cells.setdefault((int(p[0] // spacing), int(p[1] // spacing)), []).append(p)
    out: list[tuple[float, float]] = []
    for k in order.tolist():
        if n is not None and len(out) >= n:
            break
        x, y = float(cx[k]), float(cy[k])
        i, j = int(x // spacing), int(y // spacing)
        if any((x - a) ** 2 + (y - b) ** 2 < d2 for di in (-1, 0, 1) for dj in (-1, 0, 1)
               for a, b in cells.get((i + di, j + dj), ())):
            continue
        if not free_at(x, y):
            continue
        out.append((x, y))
        cells.setdefault((i, j), []).append((x, y))
    return out


def hex_sites(box, s: float, free_at) -> list[tuple[float, float]]:
    """Free sites of a hexagonal lattice of spacing s filling the box from its corner."""
    x0, y0, x1, y1 = box
    out = []
    j = 0
    while y0 + j * s * math.sqrt(3) / 2 <= y1 + 1e-9:
        y = min(y1, y0 + j * s * math.sqrt(3) / 2)
        i = 0
        while x0 + (i + 0.5 * (j % 2)) * s <= x1 + 1e-9:
            x = min(x1, x0 + (i + 0.5 * (j % 2)) * s)
            if free_at(x, y):
                out.append((x, y))
            i += 1
        j += 1
    return out


def hex_subset(rng: np.random.Generator, n: int, box, spacing: float, free_at
               ) -> list[tuple[float, float]]:
    """n points >= ``spacing`` apart past what random placement packs: n random sites of the
    widest hexagonal lattice that still has n free sites in the box, each jittered by up to
    half its slack (so every pair keeps ``spacing``). Fewer than n when none has."""
    if len(hex_sites(box, spacing, free_at)) < n:
        return []
    lo, hi = spacing, spacing * 4
    while len(hex_sites(box, hi, free_at)) >= n:
        lo, hi = hi, hi * 2
    for _ in range(30):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if len(hex_sites(box, mid, free_at)) >= n else (lo, mid)
    sites = hex_sites(box, lo, free_at)
    pick = rng.choice(len(sites), size=n, replace=False)
    slack = (lo - spacing) / 2 * (1 - 1e-9)
    x0, y0, x1, y1 = box
    out = []
    for k in pick.tolist():
        sx, sy = sites[k]
        a, rad = rng.uniform(0, 2 * math.pi), slack * math.sqrt(rng.uniform())
        x = min(x1, max(x0, sx + rad * math.cos(a)))
        y = min(y1, max(y0, sy + rad * math.sin(a)))
        out.append((x, y) if free_at(x, y) else (sx, sy))
    return out


def saturate(rng: np.random.Generator, n: int | None, box, spacing: float, free_at
             ) -> list[tuple[float, float]]:
    """n points >= ``spacing`` apart in the box: random placement, or where that cannot fit
    n, the jittered lattice (``hex_subset``). With n None: as many as either way fits."""
    pts = pack(rng, n, box, spacing, free_at)
    if n is None:
        return max(pts, hex_sites(box, spacing, free_at), key=len)
    return pts if len(pts) >= n else hex_subset(rng, n, box, spacing, free_at) or pts


def _size(w: float, h: float) -> str:
    return f"{w:.0f} x {h:.0f} m"


def place_at_density(scenario, n: int, rng, arena, box, per_agent: float, bounds,
                     what: str) -> list[tuple[float, float]]:
    """n random starts >= 4 radii apart in ``box`` grown about its centre (clipped to
    ``bounds``) until its free area gives each agent ``per_agent`` m^2, as the reference
    region does (0: as little as the spacing allows); 15 % wider at a time where random
    placement cannot fit them, at last the whole of ``bounds`` (random, else a jittered
    lattice). SystemExit (one line) when even that cannot hold n."""
    r = arena.cfg.radius
    d = 4 * r
    obst = scenario.obstacles
    free = lambda x, y: arena.free_at(x, y, 2 * r)         # noqa: E731
    base = int(rng.integers(1 << 62))
    full = tuple(bounds)
    need = n * (per_agent if per_agent > 0 else 1.5 * d * d)   # the first region to try
    lo, hi = 1.0, 1.0
    while free_area(grown_box(box, hi, bounds), obst) < need and grown_box(box, hi, bounds) != full:
        lo, hi = hi, hi * 2
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if free_area(grown_box(box, mid, bounds), obst) < need else (lo, mid)
    fits_density = per_agent <= 0 or n * per_agent <= free_area(full, obst) * (1 + 1e-12)
    lam, attempt = hi, 0
    while fits_density:
        region = grown_box(box, lam, bounds)
        last = region == full
        sub = np.random.default_rng([base, FULL if last else attempt])
        pts = saturate(sub, n, region, d, free) if last else pack(sub, n, region, d, free)
        if len(pts) == n:
            return pts
        if last:
            break
        lam, attempt = lam * 1.15, attempt + 1
    by_density = math.floor(free_area(full, obst) / per_agent) if per_agent > 0 else n
    most = by_density
    if by_density > len(hex_sites(full, d, free)):        # else the lattice holds them
        most = min(by_density, len(saturate(np.random.default_rng([base, FULL]), None, full,
                                            d, free)))
    w, h = scenario.arena
    k = math.sqrt(n / max(most, 1))
    raise SystemExit(f"{scenario.name}: {n} agents do not fit {what} in its {_size(w, h)} "
                     f"arena: it holds at most {most}; {n} need an arena of about "
                     f"{_size(math.ceil(w * k), math.ceil(h * k))}")


def _spawn_bounds(scenario, arena):
    w, h = scenario.arena
    c = 2 * arena.cfg.radius                               # Arena.free_at's clearance
    return (c, c, w - c, h - c)


@layout("random")
def random_spawn(scenario, n, rng, arena):
    """Seeded random starts in the spawn region; more than ``reference_agents`` grow it
    (by sqrt(n / reference) about its centre while nothing clips it) at the same area per
    agent."""
    ref = max(1, scenario.reference_agents)
    if n <= ref:
        return arena.spawn_positions(n, rng), None
    box = tuple(scenario.spawn)
    a = free_area(box, scenario.obstacles) / ref
    what = (f"at {a:.2g} m^2 per agent (its spawn region's density)" if a > 0 else
            f"{4 * arena.cfg.radius:g} m apart")
    return place_at_density(scenario, n, rng, arena, box, a, _spawn_bounds(scenario, arena),
                            what), None


@layout("density")
def density_spawn(scenario, n, rng, arena):
    """Random spawn in a square centred on the spawn region whose area grows with n
    (``params.m2_per_agent``), so the radio degree stays about the same as the swarm grows:
    scale benchmarks compare like with like."""
    a = float(scenario.params.get("m2_per_agent", 11.0))
    x0, y0, x1, y1 = scenario.spawn
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = math.sqrt(n * a) / 2
    if half <= min(cx - 1.0, cy - 1.0):
        return arena.spawn_positions(n, rng, box=(cx - half, cy - half, cx + half, cy + half)), None
    w, h = scenario.arena
    bounds = (max(1.0, 2 * arena.cfg.radius), max(1.0, 2 * arena.cfg.radius),
              min(w - 1.0, 2 * cx - 1.0), min(h - 1.0, 2 * cy - 1.0))
    return place_at_density(scenario, n, rng, arena, (cx, cy, cx, cy), a, bounds,
                            f"at {a:g} m^2 per agent"), None


# --- collision avoidance scenarios -----------------------------------------------------------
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


def ring_counts(R: float, spacing: float, n: int) -> list[int] | None:
    """Agents per concentric ring (radii R, R - spacing, ...) for n agents at least
    ``spacing`` apart (chords along a ring, the gap between rings), spread in proportion to
    what each ring holds, on as few rings as hold n; None when no number of rings does."""
    caps = []
    rk = R
    while rk > 1e-9:
        m = 1
        while 2 * rk * math.sin(math.pi / (m + 1)) >= spacing * (1 - 1e-9):
            m += 1
        caps.append(m)
        if sum(caps) >= n:
            break
        rk -= spacing
    if sum(caps) < n:
        return None
    share = [n * c / sum(caps) for c in caps]
    counts = [min(c, math.floor(s)) for c, s in zip(caps, share)]
    for k in sorted(range(len(caps)), key=lambda k: counts[k] - share[k]):
        if sum(counts) == n:
            break
        if counts[k] < caps[k]:
            counts[k] += 1
    while sum(counts) < n:                  # the largest remainders were full: fill inwards
        k = next(k for k in range(len(caps)) if counts[k] < caps[k])
        counts[k] += 1
    return counts


@layout("antipodal")
def antipodal(scenario, n, rng, arena):
    """n agents evenly on a circle (``params.circle_radius``, default fits the arena) around
    the arena's centre; each one's goal is the opposite point: every path crosses the centre.
    More than ``reference_agents`` keep the reference spacing on concentric rings inside it
    (each ring swaps to its own opposite points)."""
    w, h = scenario.arena
    R = float(scenario.params.get("circle_radius", 0.5 * min(w, h) - 1.5))
    cx, cy = w / 2, h / 2
    ref = max(1, scenario.reference_agents)
    if n <= ref:
        rings = [(R, n, 0.0)]
    else:
        spacing = 2 * R * math.sin(math.pi / ref) if ref > 1 else 2 * R
        counts = ring_counts(R, spacing, n)
        if counts is None:
            most = _ring_capacity(R, spacing)
            big = R
            while ring_counts(big, spacing, n) is None:
                big += 0.1 * spacing
            margin = 0.5 * min(w, h) - R
            side = math.ceil(2 * (big + margin))
            raise SystemExit(f"{scenario.name}: {n} agents {spacing:.2g} m apart (the spacing of "
                             f"{ref} on its {R:g} m circle) do not fit in its {_size(w, h)} "
                             f"arena: it holds at most {most}; {n} need an arena of about "
                             f"{_size(side, side)}")
        rings = [(R - k * spacing, m, 0.5 * k) for k, m in enumerate(counts)]
    starts, goals = [], []
    for rk, m, phase in rings:
        for i in range(m):
            a = 2 * math.pi * (i + phase) / m
            starts.append((cx + rk * math.cos(a), cy + rk * math.sin(a)))
            goals.append((cx - rk * math.cos(a), cy - rk * math.sin(a)))
    return starts, goals


def _ring_capacity(R: float, spacing: float) -> int:
    """How many agents the rings inside radius R hold at ``spacing``."""
    lo, hi = 1, 1
    while ring_counts(R, spacing, hi) is not None:
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if ring_counts(R, spacing, mid) is not None else (lo, mid)
    return lo


def _crossing_sets(w, h, n, gap, cols):
    na, nb = (n + 1) // 2, n // 2
    starts, goals = [], []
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


def _crossing_fits(w, h, starts, goals, gap, free) -> bool:
    """Inside 1 m of the walls, every start and every goal ``gap`` apart, on free ground."""
    from scipy.spatial import cKDTree
    for pts in (starts, goals):
        p = np.asarray(pts, dtype=float)
        if ((p < 1.0 - 1e-9) | (p > np.array([w, h]) - 1.0 + 1e-9)).any():
            return False
        if len(p) > 1 and cKDTree(p).query_pairs(gap * (1 - 1e-9)):
            return False
        if not all(free(x, y) for x, y in pts):
            return False
    return True


def _crossing(w, h, n, gap, columns, free):
    for cols in range(columns, max(columns, (n + 1) // 2) + 1):
        starts, goals = _crossing_sets(w, h, n, gap, cols)
        if _crossing_fits(w, h, starts, goals, gap, free):
            return starts, goals
    return None


@layout("crossing")
def crossing(scenario, n, rng, arena):
    """Two groups cross at right angles: the first half starts in a column on the west side
    and goes east, the second in a row on the south side and goes north (``params.gap``
    spacing in m, ``params.columns`` columns; more columns where that many would not fit)."""
    w, h = scenario.arena
    gap = float(scenario.params.get("gap", 1.0))
    cols = max(1, int(scenario.params.get("columns", 2)))
    free = lambda x, y: arena.free_at(x, y, 2 * arena.cfg.radius)     # noqa: E731
    got = _crossing(w, h, n, gap, cols, free)
    if got is None:
        most = 1
        while _crossing(w, h, most + 1, gap, cols, free) is not None:
            most += 1
        k = math.sqrt(n / most)
        raise SystemExit(f"{scenario.name}: {n} agents {gap:g} m apart do not fit as two "
                         f"crossing groups in its {_size(w, h)} arena: it holds at most "
                         f"{most}; {n} need an arena of about "
                         f"{_size(math.ceil(w * k), math.ceil(h * k))}")
    return got


@layout("dense")
def dense(scenario, n, rng, arena):
    """Seeded random starts and random goals over the whole arena (1 m from the walls), each
    set at least ``params.min_spacing`` (default 4 radii) apart: the packing density is
    n / area, stated in the summary. The arena stays: more than ``reference_agents`` are
    placed at random while that fits, then on a jittered lattice, up to what the arena
    holds at that spacing."""
    w, h = scenario.arena
    r = arena.cfg.radius
    d = float(scenario.params.get("min_spacing", 4 * r))
    box = (1.0, 1.0, w - 1.0, h - 1.0)
    if n <= max(1, scenario.reference_agents):
        starts = _spaced(rng, n, box, d)
        goals = _spaced(rng, n, box, d)
        return starts, goals
    base = int(rng.integers(1 << 62))
    free = lambda x, y: arena.free_at(x, y, 2 * r)         # noqa: E731
    sets = [saturate(np.random.default_rng([base, k]), n, box, d, free) for k in (0, 1)]
    if min(len(s) for s in sets) < n:
        most = len(saturate(np.random.default_rng([base, 0]), None, box, d, free))
        ref = max(1, scenario.reference_agents)
        side = math.ceil(math.sqrt(n * w * h / ref))
        raise SystemExit(f"{scenario.name}: {n} agents {d:g} m apart do not fit in its "
                         f"{_size(w, h)} arena: it holds at most {most}; at its reference "
                         f"density ({ref} agents) {n} need an arena of about {_size(side, side)}")
    return sets[0], sets[1]


@layout("lattice")
def lattice(scenario, n, rng, arena):
    """Agents on a near-square grid of ``lattice_spacing`` metres (scenario params) centred in
    the spawn region, jittered by up to 10 % of the spacing: a connected multi-hop radio graph
    whose hop diameter grows with n (stage 2 measures CBBA rounds against it). A grid point
    on an obstacle moves to a free spot in the spawn region, 4 radii from the others."""
    s = float(scenario.params.get("lattice_spacing", 4.0))
    x0, y0, x1, y1 = scenario.spawn
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    w, h = scenario.arena
    c = 2 * arena.cfg.radius

    def fits(m):
        cols = max(1, math.ceil(math.sqrt(m)))
        rows = math.ceil(m / cols)
        ex, ey = (cols - 1) / 2 * s + 0.1 * s, (rows - 1) / 2 * s + 0.1 * s
        return cx - ex >= c and cx + ex <= w - c and cy - ey >= c and cy + ey <= h - c
    if not fits(n):
        most = 0
        while fits(most + 1):
            most += 1
        cols = max(1, math.ceil(math.sqrt(n)))
        rows = math.ceil(n / cols)
        need_w = max(w, 2 * max(cx, w - cx) + ((cols - 1) * s + 0.2 * s + 2 * c - w))
        need_h = max(h, 2 * max(cy, h - cy) + ((rows - 1) * s + 0.2 * s + 2 * c - h))
        raise SystemExit(f"{scenario.name}: {n} agents on a {cols} x {rows} lattice at {s:g} m "
                         f"do not fit in its {_size(w, h)} arena: it holds at most {most}; "
                         f"{n} need an arena of about {_size(math.ceil(need_w), math.ceil(need_h))}")
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    out: list[tuple[float, float]] = []
    for k in range(n):
        r, c_ = divmod(k, cols)
        x = cx + (c_ - (cols - 1) / 2) * s + rng.uniform(-0.1, 0.1) * s
        y = cy + (r - (rows - 1) / 2) * s + rng.uniform(-0.1, 0.1) * s
        if not arena.free_at(x, y, 2 * arena.cfg.radius):
            x, y = arena.spawn_positions(1, rng, taken=out)[0]
        out.append((float(x), float(y)))
    return out, None
