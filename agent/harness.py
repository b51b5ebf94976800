"""A pure, seeded stand-in for the world, to measure the allocation and map kernels against
the adversaries without processes.

Why: the capability-aware CBBA, the liars (``agent/adversary.py``), the claim checks
(``agent/claim_guard.py``) and robust fusion (``agent/robust_fusion.py``) have to be measured
against each other over many seeds, k and strategies; real runs take a minute each. Here n
agents step in synchronous rounds over a range-limited lossy radio (each packet lost with
probability ``loss``, seeded), move in straight lines at their class's speed, and a truth judge
(like ``world/tasks.py``: serviced = an agent stayed within ``tol`` for the service time)
scores them. Each agent sees only what a real one would: its own position, the tasks within
its sensor radius, and its neighbours' reported positions and payloads. Truth lives here and
nowhere in the kernels. Not modelled: collisions, obstacles in the allocation runs, delay
(a message sent in a round is heard in that round).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from agent import cbba
from agent.adversary import Adversary
from agent.cbba import AgentClass, CbbaState, Task, can_do, params_for
from agent.claim_guard import ClaimGuard, GuardParams
from agent.fusion import MapFusion
from agent.robust_fusion import RobustParams
from mesh.rng import stream


# -- shared pieces --------------------------------------------------------------------------

def lattice(n: int, spacing: float, jitter: float, rng, origin=(2.0, 2.0)) -> np.ndarray:
    """n starts on a jittered square grid (connected at radio range > spacing)."""
    cols = int(math.ceil(math.sqrt(n)))
    pts = [(origin[0] + spacing * (i % cols), origin[1] + spacing * (i // cols)) for i in range(n)]
    return np.array(pts, dtype=float) + rng.uniform(-jitter, jitter, (n, 2))


def links(pos: np.ndarray, radio_range: float, loss: float, rng) -> list[list[int]]:
    """For each receiver, the senders it hears this round: within range, not lost."""
    d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    keep = (d <= radio_range) & (rng.random(d.shape) >= loss)
    np.fill_diagonal(keep, False)
    return [list(np.nonzero(keep[i])[0]) for i in range(len(pos))]


def pick(n: int, k: int, seed: int) -> list[int]:
    """k distinct agent ids, seeded."""
    return sorted(int(i) for i in stream(seed, "harness", "adversaries").permutation(n)[:k])


def place_tasks(starts: np.ndarray, m: int, near: float, rng, kinds=(("", 0.0, 1.0),),
                spread: float = 0.0) -> list[Task]:
    """m tasks, each within ``near`` of a random start (or up to ``spread`` m from the team's
    centre, for far tasks), at least 1 m apart and 0.6 m from any start. ``kinds`` cycles
    (capability, weight, service[, spread]) over them; a kind's own spread overrides."""
    out: list[Task] = []
    centre = starts.mean(axis=0)
    while len(out) < m:
        cap, weight, service, *own = kinds[len(out) % len(kinds)]
        far = own[0] if own else spread
        base = centre if far else starts[int(rng.integers(len(starts)))]
        r = (far or near) * math.sqrt(rng.uniform(0.05, 1.0))
        a = rng.uniform(-math.pi, math.pi)
        x, y = base[0] + r * math.cos(a), base[1] + r * math.sin(a)
        if any(math.dist((x, y), (t.x, t.y)) < 1.0 for t in out):
            continue
        if np.min(np.hypot(starts[:, 0] - x, starts[:, 1] - y)) < 0.6:
            continue
        out.append(Task(len(out), float(x), float(y), float(service), cap, float(weight)))
    return out


# -- allocation -----------------------------------------------------------------------------

@dataclass
class AllocConfig:
    n: int = 12
    seed: int = 0
    team: list[AgentClass] | None = None     # None: n generalists at 1 m/s
    tasks: list[Task] | None = None          # None: n_tasks placed by place_tasks
    n_tasks: int | None = None               # None: one per agent
    task_kinds: tuple = (("", 0.0, 1.0),)    # (capability, weight, service[, spread]), cycled
    task_spread: float = 0.0                 # m from the team's centre; 0: near the starts
    spacing: float = 4.0
    jitter: float = 0.5
    radio_range: float = 5.0
    loss: float = 0.1
    pos_noise: float = 0.05                  # m, std of the reported positions
    dt: float = 0.1
    duration: float = 60.0
    task_near: float = 3.0
    task_sense_r: float = 3.0
    tol: float = 0.3
    settle_s: float = 1.0
    settle_on_bundle: bool = False           # CbbaParams.settle_on_bundle (hardened shells)
    capacity: int = 1
    reward: float = 100.0
    discount: float = 0.95
    k: int = 0                               # adversaries
    strategy: str = "grab"
    bid: str = "max"
    guard: GuardParams = field(default_factory=GuardParams)
    fly: bool = True                         # False: CBBA consensus only, nobody moves


@dataclass
class AllocResult:
    honest_tasks: int             # tasks some honest agent can do
    honest_serviced: int          # of those, serviced (truth) by an honest agent
    double_serviced: int          # tasks more than one agent serviced (truth)
    double_assigned: int          # tasks in more than one honest agent's final bundle
    capability_violations: int    # services (truth) by an agent whose class cannot do the task
    completion_s: float | None    # every honest task serviced at this time
    last_change_s: float          # the honest agents' CBBA states last changed here
    agreement: float              # share of honest agents holding the most common winner list
    false_bans: int               # times an honest agent released an honest claimant
    adversaries: list[int]
    by_class: dict
    guard: dict
    final: dict = field(default_factory=dict, repr=False)   # end state, for diagnosis

    @property
    def serviced_fraction(self) -> float:
        return self.honest_serviced / self.honest_tasks if self.honest_tasks else 1.0


class _Pilot:
    """An honest agent's motion, as ``agent/missions.py: Allocate.drive`` flies it: once its
    CBBA state has been stable for ``settle_s``, fly the path in order and service each task
    by staying on it for its service time (+0.3 s), then lock it."""

    def __init__(self):
        self.stable_since = 0.0
        self.at_since: float | None = None

    def step(self, st: CbbaState, pos: np.ndarray, speed: float, now: float, changed: bool,
             cfg: AllocConfig) -> None:
        if changed:
            self.stable_since = now
        todo = [j for j in st.path if j not in st.done]
        if not todo or now - self.stable_since < cfg.settle_s:
            self.at_since = None
            return
        t = st.tasks[todo[0]]
        d = math.hypot(t.x - pos[0], t.y - pos[1])
        if d < cfg.tol * 0.6:
            self.at_since = now if self.at_since is None else self.at_since
            if now - self.at_since >= t.service + 0.3:
                cbba.mark_done(st, t.id)
                self.at_since = None
            return
        self.at_since = None
        step = min(d, speed * cfg.dt)
        pos += (t.x - pos[0]) / d * step, (t.y - pos[1]) / d * step


def run_allocation(cfg: AllocConfig) -> AllocResult:
    rng = stream(cfg.seed, "harness", "allocation")
    pos = lattice(cfg.n, cfg.spacing, cfg.jitter, rng)
    team = cfg.team or [AgentClass()] * cfg.n
    tasks = cfg.tasks if cfg.tasks is not None else place_tasks(
        pos, cfg.n if cfg.n_tasks is None else cfg.n_tasks, cfg.task_near, rng, cfg.task_kinds,
        cfg.task_spread)
    liars = {i: Adversary(cfg.strategy, cfg.seed, i, bid=cfg.bid)
             for i in pick(cfg.n, cfg.k, cfg.seed)}
    honest = [i for i in range(cfg.n) if i not in liars]
    sts = [CbbaState(i, params_for(team[i], capacity=cfg.capacity, reward=cfg.reward,
                                   discount=cfg.discount, settle_on_bundle=cfg.settle_on_bundle))
           for i in range(cfg.n)]
    roster = dict(enumerate(team))
    gp = replace(cfg.guard, settle_s=cfg.settle_s)
    guards = {i: ClaimGuard(i, gp, sts[i].params, roster) for i in honest}
    pilots = {i: _Pilot() for i in honest}
    txy = np.array([(t.x, t.y) for t in tasks]).reshape(-1, 2)
    dwell: dict[tuple[int, int], float] = {}
    serviced: dict[int, set[int]] = {}           # task -> agents that dwelt its service time
    first: dict[int, int] = {}
    serviceable = {t.id for t in tasks if any(can_do(team[i].capabilities, team[i].payload, t)
                                              for i in honest)}
    completion, last_change = None, 0.0
    rounds = int(round(cfg.duration / cfg.dt))
    for r in range(1, rounds + 1):
        now = r * cfg.dt
        for i in range(cfg.n):                   # task sensor
            near = np.hypot(txy[:, 0] - pos[i, 0], txy[:, 1] - pos[i, 1]) <= cfg.task_sense_r
            sts[i].learn([tasks[j] for j in np.nonzero(near)[0]])
        reported = pos + rng.normal(0.0, cfg.pos_noise, pos.shape)
        out = [liars[i].cbba_msg(sts[i], tuple(pos[i]), now) if i in liars
               else cbba.make_msg(sts[i]) for i in range(cfg.n)]
        heard = links(pos, cfg.radio_range, cfg.loss, rng)
        for i in range(cfg.n):
            msgs = [out[k] for k in heard[i]]
            if i in guards:
                for k in heard[i]:
                    guards[i].observe(k, reported[k, 0], reported[k, 1], now)
                msgs = guards[i].check(sts[i], msgs, now)
            changed = cbba.step(sts[i], tuple(pos[i]), msgs, now)
            if i in pilots:
                if changed:
                    last_change = now
                if cfg.fly:
                    pilots[i].step(sts[i], pos[i], team[i].speed, now, changed, cfg)
        for j, t in enumerate(tasks):            # truth judge
            for i in np.nonzero(np.hypot(pos[:, 0] - t.x, pos[:, 1] - t.y) <= cfg.tol)[0]:
                key = (j, int(i))
                dwell[key] = dwell.get(key, 0.0) + cfg.dt
                if dwell[key] >= t.service - 1e-9:
                    serviced.setdefault(j, set()).add(int(i))
                    first.setdefault(j, int(i))
        if completion is None and all(j in first and first[j] not in liars for j in serviceable):
            completion = now
            break
    owners: dict[int, list[int]] = {}
    for i in honest:
        for j in sts[i].bundle:
            owners.setdefault(j, []).append(i)
    by_class: dict[str, dict[str, int]] = {}
    for i in range(cfg.n):
        c = by_class.setdefault(team[i].name, {"agents": 0, "claimed": 0, "serviced": 0})
        c["agents"] += 1
        c["claimed"] += len(sts[i].bundle) if i not in liars else 0
    for j, i in first.items():
        by_class[team[i].name]["serviced"] += 1
    views = [tuple(sorted(sts[i].winners().items())) for i in honest]
    agreement = max(views.count(v) for v in views) / len(views) if views else 1.0
    guard_total: dict[str, int] = {}
    for g in guards.values():
        for key, v in g.counts.items():
            guard_total[key] = guard_total.get(key, 0) + v
    return AllocResult(
        honest_tasks=len(serviceable),
        honest_serviced=sum(1 for j in serviceable if j in first and first[j] not in liars),
        double_serviced=sum(1 for ks in serviced.values() if len(ks) > 1),
        double_assigned=sum(1 for o in owners.values() if len(o) > 1),
        capability_violations=sum(1 for j, ks in serviced.items() for i in ks
                                  if not can_do(team[i].capabilities, team[i].payload, tasks[j])),
        completion_s=completion, last_change_s=last_change, agreement=agreement,
        false_bans=sum(n for g in guards.values() for k, n in g.strikes.items()
                       if k not in liars),
        adversaries=sorted(liars),
        by_class=by_class, guard=guard_total,
        final={"unserviced": sorted(j for j in serviceable if j not in first or first[j] in liars),
               "winners": {i: dict(sts[i].z) for i in honest},
               "bids": {i: dict(sts[i].y) for i in honest},
               "bundles": {i: list(sts[i].bundle) for i in range(cfg.n)},
               "done": {i: sorted(sts[i].done) for i in range(cfg.n)},
               "pos": pos.round(2).tolist(), "tasks": tasks, "team": team,
               "banned": {i: sorted(k for k, t in g.ban_until.items() if t > now)
                          for i, g in guards.items()}})


# -- maps -----------------------------------------------------------------------------------

@dataclass
class MapConfig:
    n: int = 12
    seed: int = 0
    arena: tuple[float, float] = (16.0, 16.0)
    cell: float = 0.5
    obstacles: int = 5                      # random axis-aligned blocks, 1-2.5 m a side
    spawn: tuple[float, float, float, float] = (5.0, 5.0, 11.0, 11.0)
    speed: float = 1.0
    radius: float = 0.25
    scan_rays: int = 16
    scan_range: float = 3.0
    scan_noise: float = 0.05                # m, std of each range reading
    radio_range: float = 6.0
    loss: float = 0.1
    budget: int = 240                       # bytes per map broadcast
    every: int = 2                          # rounds between map broadcasts
    dt: float = 0.1
    duration: float = 40.0
    k: int = 0
    strategy: str = "invert"
    robust: RobustParams = field(default_factory=RobustParams)


@dataclass
class MapResult:
    error_plain: float            # mean over honest agents of their fused map's error
    error_plain_max: float
    error_robust: float           # the same agents, same tiles, robust fusion
    error_robust_max: float
    observed_plain: float         # mean observed fraction of the scored cells
    observed_robust: float
    liar_weight: float | None     # mean weight honest agents gave the liars (robust)
    honest_weight: float | None   # ... and other honest sources
    adversaries: list[int]


def occupancy(cfg: MapConfig, rng) -> np.ndarray:
    """Truth grid (ny, nx), True = occupied: cfg.obstacles blocks clear of the spawn box."""
    nx, ny = int(math.ceil(cfg.arena[0] / cfg.cell)), int(math.ceil(cfg.arena[1] / cfg.cell))
    occ = np.zeros((ny, nx), dtype=bool)
    sx0, sy0, sx1, sy1 = cfg.spawn
    placed = 0
    while placed < cfg.obstacles:
        w, h = (int(rng.integers(2, 6)) for _ in range(2))
        c, r = int(rng.integers(1, nx - w - 1)), int(rng.integers(1, ny - h - 1))
        x0, y0, x1, y1 = c * cfg.cell, r * cfg.cell, (c + w) * cfg.cell, (r + h) * cfg.cell
        if x1 > sx0 - 0.5 and x0 < sx1 + 0.5 and y1 > sy0 - 0.5 and y0 < sy1 + 0.5:
            continue
        occ[r:r + h, c:c + w] = True
        placed += 1
    return occ


def scan(occ: np.ndarray, cfg: MapConfig, x: float, y: float, rng) -> list[float]:
    """Free distance from the body's edge along each ray to the first occupied cell or the
    arena's edge (``scan_range`` if none), as the world's range scan reports it, with
    Gaussian range noise on the hits."""
    out, step = [], cfg.cell / 8
    ny, nx = occ.shape
    for k in range(cfg.scan_rays):
        a = 2 * math.pi * k / cfg.scan_rays
        ux, uy = math.cos(a), math.sin(a)
        t, free = cfg.radius, cfg.scan_range
        while t <= cfg.scan_range + cfg.radius:
            px, py = x + ux * t, y + uy * t
            c, r = int(math.floor(px / cfg.cell)), int(math.floor(py / cfg.cell))
            if not (0 <= c < nx and 0 <= r < ny) or occ[r, c]:
                free = t - cfg.radius
                break
            t += step
        if free < cfg.scan_range:
            free = max(0.0, free + rng.normal(0.0, cfg.scan_noise))
        out.append(min(free, cfg.scan_range))
    return out


def map_error(fused: np.ndarray, occ: np.ndarray, seen: float = 0.3) -> tuple[float, float]:
    """(misclassified / observed, observed / all cells), observed = |log-odds| > seen."""
    observed = np.abs(fused) > seen
    n = int(observed.sum())
    wrong = int((observed & ((fused > 0) != occ)).sum())
    return (wrong / n if n else 0.0), n / occ.size


def run_mapping(cfg: MapConfig) -> MapResult:
    """Agents fly random waypoints over free ground, scan, and gossip map tiles; the liars
    fly the same but send their own tiles inverted. Plain and robust fusion are scored on the
    same run: they differ only in how a receiver combines the tiles it holds."""
    rng = stream(cfg.seed, "harness", "mapping")
    occ = occupancy(cfg, rng)
    ny, nx = occ.shape
    sx0, sy0, sx1, sy1 = cfg.spawn
    pos = np.column_stack([rng.uniform(sx0, sx1, cfg.n), rng.uniform(sy0, sy1, cfg.n)])
    goal = pos.copy()
    liars = {i: Adversary(cfg.strategy, cfg.seed, i) for i in pick(cfg.n, cfg.k, cfg.seed)}
    maps = [MapFusion(i, cfg.arena, cfg.cell, budget_bytes=cfg.budget) for i in range(cfg.n)]

    def free(x, y):
        c, r = int(math.floor(x / cfg.cell)), int(math.floor(y / cfg.cell))
        return 0 <= c < nx and 0 <= r < ny and not occ[r, c]

    rounds = int(round(cfg.duration / cfg.dt))
    for r in range(1, rounds + 1):
        now = r * cfg.dt
        for i in range(cfg.n):
            d = math.dist(pos[i], goal[i])
            if d < 0.1:
                while True:
                    g = rng.uniform(0.5, cfg.arena[0] - 0.5), rng.uniform(0.5, cfg.arena[1] - 0.5)
                    if free(*g):
                        goal[i] = g
                        break
                continue
            nxt = pos[i] + (goal[i] - pos[i]) / d * min(d, cfg.speed * cfg.dt)
            if free(*nxt):
                pos[i] = nxt
            else:
                goal[i] = pos[i]          # blocked: pick another waypoint next round
            maps[i].integrate_scan(pos[i, 0], pos[i, 1], scan(occ, cfg, *pos[i], rng),
                                   cfg.scan_range, cfg.radius, now)
        if r % cfg.every:
            continue
        out = [liars[i].map_payload(maps[i], now) if i in liars else maps[i].outgoing(now)
               for i in range(cfg.n)]
        for i, senders in enumerate(links(pos, cfg.radio_range, cfg.loss, rng)):
            for k in senders:
                if out[k]:
                    maps[i].receive(out[k])
    honest = [i for i in range(cfg.n) if i not in liars]
    plain, robust, lw, hw = [], [], [], []
    for i in honest:
        plain.append(map_error(maps[i].fused(), occ))
        maps[i].robust = cfg.robust
        fused, weights = maps[i].robust_fused()
        robust.append(map_error(fused, occ))
        lw += [w for s, w in weights.items() if s in liars]
        hw += [w for s, w in weights.items() if s not in liars]
    return MapResult(
        error_plain=float(np.mean([e for e, _ in plain])),
        error_plain_max=float(max(e for e, _ in plain)),
        error_robust=float(np.mean([e for e, _ in robust])),
        error_robust_max=float(max(e for e, _ in robust)),
        observed_plain=float(np.mean([o for _, o in plain])),
        observed_robust=float(np.mean([o for _, o in robust])),
        liar_weight=float(np.mean(lw)) if lw else None,
        honest_weight=float(np.mean(hw)) if hw else None,
        adversaries=sorted(liars))

