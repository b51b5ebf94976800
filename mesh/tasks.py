"""Tasks in the arena: placement, the agents' task sensor, the truth judge of service, and
the allocation score.

Why: stage 2 needs work that no scheduler hands out. The world only places tasks and says
what each agent's sensor sees (tasks within radius r of its true position); whether a task was
*serviced* is judged here from truth (an agent stayed within ``tol`` of it for its service
time), never from what agents claim. The allocation scorer compares the agents' broadcast
claims (read off the radio, ``BroadcastTally``) with the centralized optimum (Hungarian,
``scipy.optimize.linear_sum_assignment``): the optimum lives in the world/bench only.
It lives in ``mesh`` because two processes score with it: the world live, and
``python -m recorder metrics`` again from a recording (same code, same numbers); the twin
(learn/twin.py) compiles the judge's per-element rules (``@elementwise`` below) with numba.

Tasks may arrive over the run (``arrival_times``: a seeded Poisson process) and expire at a
deadline: a task is *open* from its arrival until it expires; only open tasks are sensed and
serviced, and the ``tasks`` summary scores service in time against arrivals.
"""

from __future__ import annotations

import math

import msgpack
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from mesh.geometry import batched, elementwise, prange, scalar, select
from mesh.messages import LOCKED_BID as LOCKED
from mesh.search import hops


def place_tasks(spawn, n_tasks: int, near: float, service: float, free_at, rng, arena,
                clearance: float = 0.4, anywhere: bool = False, taken=(), kind=()
                ) -> list[tuple]:
    """n tasks, each within ``near`` of a random agent's start (so some agent can sense it)
    or, with ``anywhere``, uniformly over the arena (found while exploring); on free ground,
    at least 1 m from each other (and from the tasks ``taken``) and 0.6 m from every start.
    A task is ``(x, y, service)``, or ``(x, y, service, cap, weight)`` with ``kind = (cap,
    weight)``: the capability an agent needs for it and the payload it takes."""
    out: list[tuple] = []
    w, h = arena
    for _ in range(100000):
        if len(out) == n_tasks:
            break
        if anywhere:
            x, y = rng.uniform(0, w), rng.uniform(0, h)
        else:
            sx, sy = spawn[int(rng.integers(len(spawn)))]
            a, r = rng.uniform(-math.pi, math.pi), near * math.sqrt(rng.uniform(0.05, 1.0))
            x, y = sx + r * math.cos(a), sy + r * math.sin(a)
        if not (clearance <= x <= w - clearance and clearance <= y <= h - clearance):
            continue
        if not free_at(x, y, clearance):
            continue
        if any(math.dist((x, y), t[:2]) < 1.0 for t in (*taken, *out)):
            continue
        if any(math.dist((x, y), s) < 0.6 for s in spawn):
            continue
        out.append((float(x), float(y), float(service), *kind))
    if len(out) < n_tasks:
        raise SystemExit(f"cannot place {n_tasks} tasks")
    return out


def arrival_times(rate: float, until: float, seed: int, most: int = 4096) -> np.ndarray:
    """When tasks arrive (s, increasing): a Poisson process of ``rate`` tasks/s over
    [0, ``until``), from its own seeded stream (at most ``most`` of them)."""
    if rate <= 0 or until <= 0:
        return np.zeros(0)
    from mesh.rng import stream
    rng = stream(seed, "world", "arrivals")
    out, t = [], 0.0
    while len(out) < most:
        t += float(rng.exponential(1.0 / rate))
        if t >= until:
            break
        out.append(round(t, 3))
    return np.asarray(out, dtype=float)


# the service judge's rules, per element (TaskBoard here, the twin's kernel compiled)
@elementwise
def task_open(arrive, expire, now):
    """A task exists from its arrival until it expires (static tasks: 0 to inf)."""
    return (arrive <= now) & (now < expire)


@elementwise
def within(dx, dy, r):
    """Is a point (dx, dy) from a task within r of it (sensor range, service tolerance)?"""
    return dx * dx + dy * dy <= r * r


@elementwise
def dwell_after(dwell, on, dt):
    """Time an agent has stayed on a task: grows while it is on the open task, else 0."""
    return select(on, dwell + dt, 0.0)


@elementwise
def dwelt(dwell, service):
    """Has it stayed its service time?"""
    return dwell >= service


def task_kind(task) -> tuple[str, float]:
    """(capability needed, weight) of a placed task ("", 0.0 for a plain one)."""
    return (str(task[3]), float(task[4])) if len(task) >= 5 else ("", 0.0)


def can_service(caps, payload: float, task) -> bool:
    """May an agent with ``caps`` (None: every capability) and ``payload`` service ``task``?
    The same rule as CBBA's ``can_do``, judged here on the placed tasks."""
    cap, weight = task_kind(task)
    if weight > payload:
        return False
    return not cap or caps is None or cap in caps


def with_kinds(tasks, kinds) -> list[tuple]:
    """Placed tasks ``(x, y, service)`` joined with their ``[capability, weight]`` (the two
    lists of a recording's world/arena) into the board's own shape."""
    if not kinds or len(kinds) != len(tasks):
        return [tuple(t[:3]) for t in tasks]
    return [(*t[:3], str(k[0]), float(k[1])) if k[0] or k[1] else tuple(t[:3])
            for t, k in zip(tasks, kinds)]


def able_from(roster) -> "callable | None":
    """``able(agent, task)`` from the team roster (``mesh.roster.Roster``, as ArenaInfo's
    config and the summary carry it); None without a team of classes."""
    if not roster:
        return None
    kits = {a: (None if c.capabilities is None else frozenset(c.capabilities), c.payload_limit)
            for _, c in roster.classes for a in c.agents}
    return lambda a, t: can_service(*kits.get(a, (None, math.inf)), t)


_open1, _within1 = scalar(task_open), scalar(within)        # one task, Python floats
_dwell1, _dwelt1 = scalar(dwell_after), scalar(dwelt)


class TaskBoard:
    """The tasks and their truth state. ``sensed`` is O(log m + k) per agent (KD-tree).

    In a team of classes ``able(agent, task) -> bool`` says who may service what: an agent
    that dwells its service time on a task it may not do does not service it, and counts one
    capability violation (the issue's rule: a failure, never a success)."""

    def __init__(self, tasks: list[tuple], sense_r: float, tol: float, able=None,
                 arrive=None, expire=None):
        self.tasks = tasks
        self.xy = np.array([t[:2] for t in tasks], dtype=float).reshape(-1, 2)
        self.tree = cKDTree(self.xy) if tasks else None
        self.sense_r = sense_r
        self.tol = tol
        self.able = able
        m = len(tasks)
        self.arrive = np.zeros(m) if arrive is None else np.asarray(arrive, dtype=float)
        self.expire = np.full(m, math.inf) if expire is None else np.asarray(expire, dtype=float)
        self.timed = bool(m) and (self.arrive.any() or np.isfinite(self.expire).any())
        self.dwell: dict[tuple[int, int], float] = {}      # (task, agent) -> s within tol
        self.serviced: dict[int, tuple[int, float]] = {}   # task -> (agent, sim time)
        self.done_by: dict[int, set[int]] = {}             # task -> every agent that dwelt
        self.done_at: dict[tuple[int, int], float] = {}    # (task, agent) -> when it had dwelt
        self.violations: set[tuple[int, int]] = set()      # (task, agent) without capability
        self.all_serviced_s: float | None = None           # when the last one was serviced

    def open_at(self, now: float) -> np.ndarray:
        """Which tasks exist at ``now`` (arrived, not expired)."""
        return task_open(self.arrive, self.expire, now)

    def sensed(self, pos, r: float | None = None, now: float | None = None) -> list[list]:
        """What a task sensor of radius ``r`` (the board's own by default) at ``pos`` sees
        (at run time ``now``: only the tasks open then): ``[id, x, y, service]``, plus
        ``cap, weight`` for a task that has them, plus ``due`` (when it expires, on the
        mission clock) for a task that expires."""
        if self.tree is None:
            return []
        r = self.sense_r if r is None else r
        out = []
        for j in sorted(self.tree.query_ball_point(pos, _ball(r))):
            t = self.tasks[j]
            if not _within1(t[0] - pos[0], t[1] - pos[1], r):
                continue
            if now is not None and self.timed and not _open1(self.arrive[j], self.expire[j], now):
                continue
            due = self.expire[j] if self.timed else math.inf
            if math.isfinite(due):         # it expires: the sensor says when (mission clock)
                out.append([int(j), t[0], t[1], t[2], *(t[3:5] if len(t) >= 5 else ("", 0.0)),
                            float(due)])
            else:
                out.append([int(j), t[0], t[1], t[2], *t[3:5]])
        return out

    def judge(self, snap, dt: float, now: float) -> None:
        """Advance dwell times from truth (``snap``: its ``ids`` and their KD-tree); a task is serviced once an agent that may do it
        has stayed within ``tol`` of it for its service time while it was open (the first
        agent to do so gets it; agents in id order)."""
        if snap.tree is None or self.tree is None:
            return
        near = snap.tree.query_ball_point(self.xy, _ball(self.tol))
        pts = snap.tree.data                    # the snapshot's positions (ids' order)
        live = self.open_at(now) if self.timed else None
        for j, ks in enumerate(near):
            tx, ty = self.xy[j]
            present = sorted(snap.ids[k] for k in ks
                             if _within1(tx - pts[k, 0], ty - pts[k, 1], self.tol)) \
                if live is None or live[j] else []
            for key in [key for key in self.dwell if key[0] == j and key[1] not in present]:
                del self.dwell[key]
            for a in present:
                d = _dwell1(self.dwell.get((j, a), 0.0), True, dt)
                self.dwell[(j, a)] = d
                if _dwelt1(d, self.tasks[j][2]):
                    if self.able is not None and not self.able(a, self.tasks[j]):
                        self.violations.add((j, a))
                        continue
                    self.done_by.setdefault(j, set()).add(a)
                    self.done_at.setdefault((j, a), round(now, 3))
                    if j not in self.serviced:
                        self.serviced[j] = (a, round(now, 3))
        if self.all_serviced_s is None and self.tasks and len(self.serviced) == len(self.tasks):
            self.all_serviced_s = round(now, 3)

    def expired(self, now: float) -> int:
        """Tasks whose deadline passed before anyone serviced them."""
        return sum(1 for j in range(len(self.tasks))
                   if self.expire[j] <= now and j not in self.serviced)

    def double_serviced(self) -> int:
        """Tasks that more than one agent physically serviced (truth's double assignment)."""
        return sum(1 for a in self.done_by.values() if len(a) > 1)


def unknowable_doubles(board: TaskBoard, tally: BroadcastTally) -> tuple[int, int]:
    """Of the tasks serviced twice, those the later servicers could not have known were done:
    ``untold``, by the time a later one began its dwell no packet showing an earlier
    servicer's lock on it (its own ``done``, or a relay of its locked bid) had been delivered
    to it by the radio (the servicer was killed before anyone heard, or it hovered there by
    chance and never knew, or the news stood on the far side of a partition); ``presumed_gone``,
    it had heard, but had declared every earlier servicer it heard of gone (its lease lapsed
    across a partition longer than the lease). A task serviced twice in neither class is a
    protocol defect."""
    untold = gone = 0
    for j, by in board.done_by.items():
        if len(by) < 2:
            continue
        order = sorted(by, key=lambda a: board.done_at[(j, a)])
        service = float(board.tasks[j][2])
        knew = []                         # per later servicer: the earlier ones it heard of
        for m, b in enumerate(order):
            if m:
                began = board.done_at[(j, b)] - service
                knew.append((b, [a for a in order[:m]
                                 if tally.heard_lock.get((b, j, a), math.inf) <= began]))
        if not any(k for _, k in knew):
            untold += 1
        elif all(set(k) <= tally.gone_at(b, board.done_at[(j, b)]) for b, k in knew):
            gone += 1
    return untold, gone


def _ball(r: float) -> float:
    """A KD-tree ball a hair wider than r: it only finds candidates, ``within`` decides."""
    return r * (1.0 + 1e-9) + 1e-12


def tasks_summary(board: TaskBoard, end: float) -> dict:
    """The ``tasks`` summary: service in time against the tasks that arrived by ``end``
    (static tasks arrive at 0 and never expire); wait = service time less arrival."""
    arrived = [j for j in range(len(board.tasks)) if board.arrive[j] <= end]
    served = [j for j in arrived if j in board.serviced]
    waits = np.array([board.serviced[j][1] - board.arrive[j] for j in served], dtype=float)

    def pct(q):
        return round(float(np.percentile(waits, q)), 3) if len(waits) else None
    return {"arrived": len(arrived), "arriving": int(np.count_nonzero(board.arrive[arrived] > 0)),
            "serviced_in_time": len(served), "expired": board.expired(end),
            "open_at_end": len(arrived) - len(served) - board.expired(end),
            "completion": round(len(served) / len(arrived), 4) if arrived else None,
            "wait_p50_s": pct(50), "wait_p90_s": pct(90),
            "wait_mean_s": round(float(waits.mean()), 3) if len(waits) else None}


def hop_diameter(pos: np.ndarray, radio_range: float) -> int | None:
    """Longest shortest path (in hops) of the disc graph; None if it is disconnected."""
    n = len(pos)
    if n < 2:
        return 0
    pairs = np.array(sorted(cKDTree(pos).query_pairs(radio_range)), dtype=int).reshape(-1, 2)
    d = hops(pairs, n)
    if not np.isfinite(d).all():
        return None
    return int(d.max())


def path_cost(start, path_xy) -> float:
    total, p = 0.0, start
    for q in path_xy:
        total += math.dist(p, q)
        p = q
    return total


def optimal_cost(starts, tasks_xy, capacity: int = 1) -> float:
    """Centralized reference: minimum total start-to-task distance with each agent taking at
    most ``capacity`` tasks (Hungarian on agents replicated ``capacity`` times). Exact for
    capacity 1; for larger capacity it ignores task-to-task legs."""
    if not len(tasks_xy) or not len(starts):
        return 0.0
    s = np.repeat(np.asarray(starts, dtype=float), capacity, axis=0)
    t = np.asarray(tasks_xy, dtype=float)
    c = np.hypot(s[:, None, 0] - t[None, :, 0], s[:, None, 1] - t[None, :, 1])
    r, k = linear_sum_assignment(c)
    return float(c[r, k].sum())


def greedy_cost(starts, tasks_xy, capacity: int = 1) -> float:
    """Centralized sequential greedy (globally cheapest agent-task pair first): what CBBA
    with capacity 1 reproduces at convergence; the gap to it isolates the decentralization."""
    s = np.repeat(np.asarray(starts, dtype=float), capacity, axis=0)
    t = np.asarray(tasks_xy, dtype=float)
    if not len(s) or not len(t):
        return 0.0
    c = np.hypot(s[:, None, 0] - t[None, :, 0], s[:, None, 1] - t[None, :, 1])
    total = 0.0
    for _ in range(min(len(s), len(t))):
        i, j = np.unravel_index(int(np.argmin(c)), c.shape)
        total += float(c[i, j])
        c[i, :] = np.inf
        c[:, j] = np.inf
    return total


def _is_id(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


def _path(c) -> list[int] | None:
    """The task ids of a CBBA payload's path (``b``), or None if it is malformed."""
    if isinstance(c, dict) and isinstance(c.get("b"), list):
        return [j for j in c["b"] if isinstance(j, int) and not isinstance(j, bool)]
    return None


def claims_from_packets(packets) -> dict[int, list[int]]:
    """The last broadcast CBBA path of each agent from ``(agent id, Heartbeat.ext)`` in the
    order they crossed the bus (live radio tap or a recording); malformed payloads skipped."""
    claims: dict[int, list[int]] = {}
    for agent, ext in packets:
        path = _path(ext.get("cbba") if isinstance(ext, dict) else None)
        if path is not None:
            claims[agent] = path
    return claims


class BroadcastTally:
    """What the agents' broadcasts carried, packet by packet in the order they crossed the
    bus: each agent's last CBBA path (its claims) and winner vector, when bidding began and
    when any winner vector last changed (``now``: run seconds at which the packet was
    read), packets and bytes (all, map payloads, CBBA payloads), and the last sequence
    number taken per agent (``upto``: where the tally ends)."""

    def __init__(self):
        self.claims: dict[int, list[int]] = {}
        self.winners: dict[int, tuple] = {}
        self.last_change: float | None = None
        self.first_bid: float | None = None
        self.t0: float | None = None
        self.packets = 0
        self.bytes_total = 0
        self.bytes_map = 0
        self.bytes_cbba = 0
        self.upto: dict[int, int] = {}
        # what each agent's packets said was serviced, (task, servicer) pairs (its own done
        # list, and every bid of LOCKED it relays), as change points (seq, pairs) per agent
        self.locks: dict[int, list[tuple[int, frozenset]]] = {}
        # (receiver, task, servicer) -> when the radio first delivered it such a packet
        self.heard_lock: dict[tuple[int, int, int], float] = {}
        self._credited: dict[tuple[int, int], int] = {}   # (sender, receiver) -> change point
        self.gone: dict[int, list[tuple[float, frozenset]]] = {}  # agent -> (t, declared gone)

    def take(self, agent: int, seq: int, ext: dict, nbytes: int, now: float) -> None:
        if self.t0 is None:
            self.t0 = now
        self.packets += 1
        self.bytes_total += nbytes
        if seq > self.upto.get(agent, -1):
            self.upto[agent] = seq
        m = ext.get("map")
        if isinstance(m, bytes):
            self.bytes_map += len(m)
        c = ext.get("cbba")
        if isinstance(c, dict):
            self.bytes_cbba += len(msgpack.packb(c, use_bin_type=True))
            ids, z, path = c.get("ids"), c.get("z"), c.get("b")
            if isinstance(ids, list) and isinstance(z, list) and isinstance(path, list):
                vec = tuple(zip(ids, z))
                if any(isinstance(x, int) and x >= 0 for x in z) and self.first_bid is None:
                    self.first_bid = now
                if self.winners.get(agent) != vec:
                    self.winners[agent] = vec
                    self.last_change = now
                self.claims[agent] = _path(c)
            self._lock_points(agent, seq, c)
            ga = c.get("ga")
            ga = frozenset(a for a in ga if isinstance(a, int)) if isinstance(ga, list) \
                else frozenset()
            seen = self.gone.setdefault(agent, [])
            if (seen[-1][1] if seen else frozenset()) != ga:
                seen.append((now, ga))

    def _lock_points(self, agent: int, seq: int, c: dict) -> None:
        pairs = set()
        done = c.get("done")
        if isinstance(done, list):
            pairs.update((j, agent) for j in done if _is_id(j))
        ids, y, z = c.get("ids"), c.get("y"), c.get("z")
        if isinstance(ids, list) and isinstance(y, list) and isinstance(z, list):
            pairs.update((j, w) for j, b, w in zip(ids, y, z)
                         if _is_id(j) and _is_id(w) and isinstance(b, (int, float))
                         and not isinstance(b, bool) and b >= LOCKED - 1e-6)
        cps = self.locks.setdefault(agent, [])
        if cps and seq < cps[-1][0]:           # a new incarnation counts from 0 again
            cps.clear()
            for key in [key for key in self._credited if key[0] == agent]:
                del self._credited[key]
        if (cps[-1][1] if cps else frozenset()) != pairs and (not cps or seq > cps[-1][0]):
            cps.append((seq, frozenset(pairs)))

    def delivered(self, src, sseq, dst, now: float) -> None:
        """Deliveries off the broker's ``radio/log`` (entry k: packet ``sseq[k]`` of ``src[k]``
        reached ``dst[k]``), read at run time ``now``: who has been told of which lock."""
        src, sseq, dst = (np.asarray(a, dtype=np.int64) for a in (src, sseq, dst))
        if not len(src) or not self.locks:
            return
        for s in np.unique(src).tolist():
            cps = self.locks.get(s)
            if not cps:
                continue
            sel = src == s
            k = np.searchsorted(np.array([q for q, _ in cps]), sseq[sel], side="right") - 1
            to = dst[sel]
            best = np.full(int(to.max()) + 1, -1, dtype=np.int64)   # newest point per receiver
            np.maximum.at(best, to, k)
            for d in np.flatnonzero(best >= 0).tolist():
                i = int(best[d])
                had = self._credited.get((s, d), -1)
                if i <= had:
                    continue
                self._credited[(s, d)] = i
                old = cps[had][1] if had >= 0 else frozenset()
                for j, w in cps[i][1] - old:
                    self.heard_lock.setdefault((d, j, w), now)

    def gone_at(self, agent: int, t: float) -> frozenset:
        """Whom ``agent``'s last broadcast by ``t`` declared gone."""
        out = frozenset()
        for at, ga in self.gone.get(agent, ()):
            if at > t:
                break
            out = ga
        return out

    def duration(self, end: float) -> float:
        """Run seconds the tally covers (from its first packet to ``end``)."""
        return max(1e-9, end - (self.t0 or 0.0))


def score_claims(tasks, starts: dict, claims: dict, capacity: int) -> dict:
    """From the agents' last broadcast paths (``claims[agent] = [task ids in visit order]``):
    tasks claimed, double assignments, and the travel cost of the claimed paths."""
    owners: dict[int, list[int]] = {}
    for a, path in claims.items():
        for j in path:
            if 0 <= j < len(tasks):
                owners.setdefault(j, []).append(a)
    cost = 0.0
    for a, path in claims.items():
        if a in starts:
            cost += path_cost(starts[a], [tasks[j][:2] for j in path if 0 <= j < len(tasks)])
    return {"claimed": len(owners),
            "double_assigned": sum(1 for o in owners.values() if len(o) > 1),
            "cost": round(cost, 3),
            "optimal_cost": round(optimal_cost(list(starts.values()),
                                               [t[:2] for t in tasks], capacity), 3),
            "greedy_cost": round(greedy_cost(list(starts.values()),
                                             [t[:2] for t in tasks], capacity), 3)}


def allocation_summary(board: TaskBoard, starts: list, tally: BroadcastTally, n: int,
                       capacity: int, rate: float, end: float, diameter: int | None,
                       all_serviced_s: float | None, alive=None) -> dict:
    """The ``allocation`` summary: claims (from the broadcasts) against the optimum, service
    (from truth), convergence of the winner lists. With ``alive`` (the agents alive at the
    end) the claims and winner lists are those of the living: a crashed agent's last
    broadcast claims nothing any more."""
    claims, winners = tally.claims, tally.winners
    if alive is not None:
        claims = {a: p for a, p in claims.items() if a in alive}
        winners = {a: w for a, w in winners.items() if a in alive}
        n = len(alive)
    s = score_claims(board.tasks, {i: tuple(p) for i, p in enumerate(starts)}, claims,
                     capacity)
    rounds = None
    if tally.first_bid is not None and tally.last_change is not None:
        rounds = int(round((tally.last_change - tally.first_bid) * rate))
    return {
        "tasks": len(board.tasks), "claimed": s["claimed"],
        "double_assigned": s["double_assigned"], "rounds": rounds,
        "cost": s["cost"], "optimal_cost": s["optimal_cost"],
        "cost_gap": round(s["cost"] / s["optimal_cost"] - 1, 4) if s["optimal_cost"] else None,
        "greedy_cost": s["greedy_cost"],
        "double_serviced": board.double_serviced(),
        "serviced": len(board.serviced),
        "serviced_by_claimant": sum(1 for j, (a, _) in board.serviced.items()
                                    if j in tally.claims.get(a, [])),
        "all_serviced_s": all_serviced_s,
        "service_times_s": sorted(t for _, t in board.serviced.values()),
        "serviced_by": [[j, a, t] for j, (a, t) in sorted(board.serviced.items())],
        # every dwell on a task serviced twice: who, and when (the first is the service)
        "doubles": [[j, a, t] for (j, a), t in sorted(board.done_at.items(),
                                                     key=lambda kv: (kv[0][0], kv[1]))
                    if len(board.done_by.get(j, ())) > 1],
        **dict(zip(("doubles_untold", "doubles_presumed_gone"),
                   unknowable_doubles(board, tally))),
        "winner_lists_agree": len(set(winners.values())) == 1 and len(winners) == n,
        "converged_s": round(tally.last_change, 3) if tally.last_change else None,
        "network_diameter": diameter,
        "capacity": capacity,
        "cbba_bytes_per_agent_s": round(tally.bytes_cbba / max(1, n) / tally.duration(end), 1),
        "task_xy": [[round(t[0], 3), round(t[1], 3)] for t in board.tasks],
        "starts": [[round(x, 3), round(y, 3)] for x, y in starts],
    }


def honest_service(board: TaskBoard, adversaries, agents=None) -> dict:
    """Service as the honest agents achieved it, judged from truth: the tasks some honest
    agent may do (every task in a team without classes) and how many of them an honest agent
    physically serviced (a liar that happens to hover over a task does not count); and the
    capability violations: (task, agent) pairs where an agent without the task's capability
    or payload dwelt its service time on it."""
    bad = set(adversaries)
    honest = [a for a in (agents or ()) if a not in bad]
    able = board.able
    doable = [j for j, t in enumerate(board.tasks)
              if able is None or agents is None or any(able(a, t) for a in honest)]
    return {"honest_tasks": len(doable),
            "honest_serviced": sum(1 for j in doable if board.done_by.get(j, set()) - bad),
            "capability_violations": len(board.violations)}


def by_class(board: TaskBoard, claims: dict, class_of, names) -> dict:
    """Per class (``class_of[agent]`` indexes ``names``): its agents, the tasks its agents
    last claimed on the radio, those it serviced (judged from truth), and its agents'
    claims of tasks the class may not do (CBBA must never bid on them)."""
    out = {name: {"agents": 0, "claimed": 0, "serviced": 0, "claimed_unable": 0}
           for name in names}
    for a, k in enumerate(class_of):
        out[names[k]]["agents"] += 1
    for a, path in claims.items():
        if not 0 <= a < len(class_of):
            continue
        row = out[names[class_of[a]]]
        for j in path:
            if 0 <= j < len(board.tasks):
                row["claimed"] += 1
                if board.able is not None and not board.able(a, board.tasks[j]):
                    row["claimed_unable"] += 1
    for j, (a, _) in board.serviced.items():
        if 0 <= a < len(class_of):
            out[names[class_of[a]]]["serviced"] += 1
    return out


# the judge and the task sensor over E envs at once (the twin compiles these; plain Python
# on small inputs they are the reference): the same rules as TaskBoard, agents in id order
@batched
def sense_envs(now_e, alive, pos, task_xy, arrive, expire, n_tasks, sense_r, out):
    """``out[e, i, m]``: agent i's task sensor (radius ``sense_r[i]``, true position) sees
    open task m of env e at ``now_e[e]``."""
    for e in prange(alive.shape[0]):
        now = now_e[e]
        for i in range(alive.shape[1]):
            for m in range(n_tasks):
                out[e, i, m] = False
                if alive[e, i] and task_open(arrive[e, m], expire[e, m], now) and \
                        within(task_xy[e, m, 0] - pos[e, i, 0], task_xy[e, m, 1] - pos[e, i, 1],
                               sense_r[i]):
                    out[e, i, m] = True


@batched
def judge_envs(now_e, dt, alive, pos, task_xy, arrive, expire, service, able, n_tasks, tol,
               dwell, serviced_t, serviced_by, new_serviced, serv_i, violated):
    """``TaskBoard.judge`` for E envs: per (task, agent) the time on the open task; the first
    agent (in id order) that may do it (``able[e, m, i]``) and dwelt its service time
    services it (``serviced_t``, ``serviced_by``; ``new_serviced[e]``, ``serv_i[e, i]`` count
    this call's); one that may not is marked in ``violated[e, m, i]``."""
    for e in prange(alive.shape[0]):
        now = now_e[e]
        new_serviced[e] = 0
        for i in range(alive.shape[1]):
            serv_i[e, i] = 0
        for m in range(n_tasks):
            live = task_open(arrive[e, m], expire[e, m], now)
            for i in range(alive.shape[1]):
                on = live and alive[e, i] and within(task_xy[e, m, 0] - pos[e, i, 0],
                                                     task_xy[e, m, 1] - pos[e, i, 1], tol)
                dwell[e, m, i] = dwell_after(dwell[e, m, i], on, dt)
                if on and dwelt(dwell[e, m, i], service[e, m]):
                    if not able[e, m, i]:
                        violated[e, m, i] = True
                    elif serviced_t[e, m] < 0:
                        serviced_t[e, m] = now
                        serviced_by[e, m] = i
                        new_serviced[e] += 1
                        serv_i[e, i] += 1
