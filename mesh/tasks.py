"""Tasks in the arena: placement, the agents' task sensor, the truth judge of service, and
the allocation score.

Why: stage 2 needs work that no scheduler hands out. The world only places tasks and says
what each agent's sensor sees (tasks within radius r of its true position); whether a task was
*serviced* is judged here from truth (an agent stayed within ``tol`` of it for its service
time), never from what agents claim. The allocation scorer compares the agents' broadcast
claims (read off the radio, ``BroadcastTally``) with the centralized optimum (Hungarian,
``scipy.optimize.linear_sum_assignment``): the optimum lives in the world/bench only.
It lives in ``mesh`` because two processes score with it: the world live, and
``python -m recorder metrics`` again from a recording (same code, same numbers).
"""

from __future__ import annotations

import math

import msgpack
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path
from scipy.spatial import cKDTree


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


def per_agent(classes, entry) -> dict:
    """Agent id -> ``entry(name, class dict)`` from the world's class table as its summary
    and ArenaInfo config carry it (``{name: {"agents": [...], "radius": m, "colour": ...,
    "capabilities": [...] | None, "payload": w | None}}``); empty without classes or where
    the table is malformed (``entry`` may raise KeyError, TypeError, ValueError)."""
    out: dict = {}
    if not isinstance(classes, dict):
        return out
    try:
        for name, c in classes.items():
            e = entry(str(name), c)
            for a in c["agents"]:
                out[int(a)] = e
    except (AttributeError, KeyError, TypeError, ValueError, IndexError):
        return {}
    return out


def able_from(classes) -> "callable | None":
    """``able(agent, task)`` from the world's class table (``per_agent``); None without
    classes or where the table is malformed."""
    def kit(name, c):
        caps = c.get("capabilities")
        return (None if caps is None else frozenset(str(x) for x in caps),
                math.inf if c.get("payload") is None else float(c["payload"]))
    kits = per_agent(classes, kit)
    if not kits:
        return None
    return lambda a, t: can_service(*kits.get(a, (None, math.inf)), t)


class TaskBoard:
    """The tasks and their truth state. ``sensed`` is O(log m + k) per agent (KD-tree).

    In a team of classes ``able(agent, task) -> bool`` says who may service what: an agent
    that dwells its service time on a task it may not do does not service it, and counts one
    capability violation (the issue's rule: a failure, never a success)."""

    def __init__(self, tasks: list[tuple], sense_r: float, tol: float, able=None):
        self.tasks = tasks
        self.xy = np.array([t[:2] for t in tasks], dtype=float).reshape(-1, 2)
        self.tree = cKDTree(self.xy) if tasks else None
        self.sense_r = sense_r
        self.tol = tol
        self.able = able
        self.dwell: dict[tuple[int, int], float] = {}      # (task, agent) -> s within tol
        self.serviced: dict[int, tuple[int, float]] = {}   # task -> (agent, sim time)
        self.done_by: dict[int, set[int]] = {}             # task -> every agent that dwelt
        self.violations: set[tuple[int, int]] = set()      # (task, agent) without capability
        self.all_serviced_s: float | None = None           # when the last one was serviced

    def sensed(self, pos, r: float | None = None) -> list[list]:
        """What a task sensor of radius ``r`` (the board's own by default) at ``pos`` sees:
        ``[id, x, y, service]``, plus ``cap, weight`` for a task that has them."""
        if self.tree is None:
            return []
        out = []
        for j in sorted(self.tree.query_ball_point(pos, self.sense_r if r is None else r)):
            t = self.tasks[j]
            out.append([int(j), t[0], t[1], t[2], *t[3:5]])
        return out

    def judge(self, snap, dt: float, now: float) -> None:
        """Advance dwell times from truth; a task is serviced once an agent that may do it
        has stayed within ``tol`` for its service time (the first agent to do so gets it)."""
        if snap.tree is None or self.tree is None:
            return
        near = snap.tree.query_ball_point(self.xy, self.tol)
        for j, ks in enumerate(near):
            present = {snap.ids[k] for k in ks}
            for key in [key for key in self.dwell if key[0] == j and key[1] not in present]:
                del self.dwell[key]
            for a in present:
                d = self.dwell.get((j, a), 0.0) + dt
                self.dwell[(j, a)] = d
                if d >= self.tasks[j][2]:
                    if self.able is not None and not self.able(a, self.tasks[j]):
                        self.violations.add((j, a))
                        continue
                    self.done_by.setdefault(j, set()).add(a)
                    if j not in self.serviced:
                        self.serviced[j] = (a, round(now, 3))
        if self.all_serviced_s is None and self.tasks and len(self.serviced) == len(self.tasks):
            self.all_serviced_s = round(now, 3)

    def double_serviced(self) -> int:
        """Tasks that more than one agent physically serviced (truth's double assignment)."""
        return sum(1 for a in self.done_by.values() if len(a) > 1)


def hop_diameter(pos: np.ndarray, radio_range: float) -> int | None:
    """Longest shortest path (in hops) of the disc graph; None if it is disconnected."""
    n = len(pos)
    if n < 2:
        return 0
    pairs = np.array(sorted(cKDTree(pos).query_pairs(radio_range)), dtype=int).reshape(-1, 2)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    d = shortest_path(g, directed=False, unweighted=True)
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
        "winner_lists_agree": len(set(winners.values())) == 1 and len(winners) == n,
        "converged_s": round(tally.last_change, 3) if tally.last_change else None,
        "network_diameter": diameter,
        "capacity": capacity,
        "cbba_bytes_per_agent_s": round(tally.bytes_cbba / n / tally.duration(end), 1),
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
