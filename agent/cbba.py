"""Consensus-based bundle algorithm (CBBA; Choi, Brunet & How, IEEE T-RO 2009).

Why: tasks must be shared out with no scheduler. Each agent greedily builds a bundle of tasks
from its own bids (phase 1), then agrees with its radio neighbours on one winner per task
from the full winner/bid state they broadcast, using the paper's receive-decision table with
information timestamps (phase 2). Ties are broken by the lower agent id. With a
diminishing-marginal-gain score (here: time-discounted reward, bids warped so that a later bid
never exceeds an earlier one in the bundle) the assignment is conflict-free at convergence.

Heterogeneous teams: a task may require a capability and carry a weight; an agent bids only on
tasks its class can do (``can_do``: the capability is one of its own and the weight within its
payload), and it turns distance into time with its own speed, so a fast agent outbids a slow
one on far tasks and only a capable one bids at all on special tasks. A task with no
requirement and an agent with no capability list (the defaults) are today's plain CBBA.

Failures: a winner that crashed never gives its claims back. Every agent keeps, per agent,
the time of the newest information about it (``s``: direct contact, or a relay of newer
news); a winner nobody has newer news of than ``lease_s`` is declared gone, and a shell's
failure detector may declare one gone sooner (``declare_gone``: agent/failure_detector.py).
A declaration is news like any other: it travels in the message (``gone``: agent -> the
information time it was declared at) and is taken only by a receiver whose own newest news
of that agent is as old (within ``grace_s``), and refuted by newer news of it (SWIM's
suspicion refuted by a later incarnation, Das et al. 2002, with CBBA's information times as
incarnations). The claims of a gone agent are reset, so the next rounds re-auction them
(the reset rules of Choi et al. for outbid tasks serve dead winners too). With
``open_capacity`` a serviced task no longer fills a bundle slot: an agent that has done its
work may take more, but only tasks nobody holds (it never outbids a live claimant that is
already on its way).

Everything here is a pure function of the agent's local state and what it heard: no clocks,
no sockets. The caller passes ``now`` (a timestamp) and the decoded neighbour messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from mesh.codec import CodecError
from mesh.messages import LOCKED_BID, MAX_WP, CbbaPayload
from mesh.roster import Roster, TeamClass

NONE = -1           # "no winner"
EPS = 1e-9
LOCKED = LOCKED_BID  # the bid of a task its winner has serviced: nobody outbids it
MAX_CAP_LEN = 32    # characters of a capability name on the wire


@dataclass
class Task:
    id: int
    x: float
    y: float
    service: float = 0.0      # s spent at the task
    cap: str = ""             # capability an agent needs to service it ("": any agent)
    weight: float = 0.0       # payload it takes (an agent's payload capacity must cover it)
    due: float = math.inf     # mission clock (s) by which it must be serviced, or it expires

    def wire(self) -> list:
        """``[id, x, y, service]``, plus ``cap, weight`` only where the task has either, plus
        ``due`` after them where it has a deadline."""
        base = [self.id, self.x, self.y, self.service]
        if math.isfinite(self.due):
            return base + [self.cap, self.weight, self.due]
        return base + [self.cap, self.weight] if (self.cap or self.weight) else base

    @classmethod
    def of(cls, t) -> "Task":
        """From the wire form (``[id, x, y, service(, cap, weight(, due))]``)."""
        return cls(int(t[0]), float(t[1]), float(t[2]), float(t[3]),
                   *((str(t[4]), float(t[5])) if len(t) >= 6 else ()),
                   *((float(t[6]),) if len(t) >= 7 else ()))


@dataclass(frozen=True)
class AgentClass:
    """What an agent's body can do, as allocation needs it: top speed (m/s), the capabilities
    it has (None: every capability, the single generalist class) and its payload capacity."""
    name: str = "generalist"
    speed: float = 1.0
    capabilities: frozenset[str] | None = None
    payload: float = math.inf


@dataclass
class CbbaParams:
    capacity: int = 1         # bundle length L_t
    speed: float = 1.0        # m/s used to turn distance into time (the agent's own speed)
    reward: float = 100.0     # R of a task
    discount: float = 0.95    # lambda per second of arrival time
    capabilities: frozenset[str] | None = None    # None: can do every task
    payload: float = math.inf                      # heaviest task weight it can take
    settle_on_bundle: bool = False    # step's "changed" = own bundle or path only (see step)
    lease_s: float = math.inf         # s: a winner nobody has newer news of is declared gone
    grace_s: float = 2.0              # s: a gone declaration holds against news this much newer
    open_capacity: bool = False       # serviced tasks do not fill the bundle (see above)


def class_of(entry: TeamClass, name: str, top_speed: bool = False) -> AgentClass:
    """An agent's class as allocation needs it, from its roster entry (``mesh.roster``, the
    struct the Mission carries): its cruise speed (what it bids with; with ``top_speed`` its
    motor's top speed, what a plausibility bound needs), capabilities and payload."""
    return AgentClass(name=name, speed=entry.max_speed if top_speed else entry.speed,
                      capabilities=None if entry.capabilities is None
                      else frozenset(entry.capabilities),
                      payload=entry.payload_limit)


def team_classes(roster: Roster, top_speed: bool = True) -> dict[int, AgentClass]:
    """The roster as id -> AgentClass (empty without a team of classes); with ``top_speed``
    each class's speed is its motor's top speed."""
    return {a: class_of(c, n, top_speed) for n, c in roster.classes for a in c.agents}


def params_for(cls: AgentClass, **kw) -> CbbaParams:
    """CBBA parameters of an agent of class ``cls`` (its speed, capabilities, payload)."""
    return CbbaParams(speed=cls.speed, capabilities=cls.capabilities, payload=cls.payload, **kw)


def can_do(capabilities: frozenset[str] | None, payload: float, task: Task) -> bool:
    """May an agent with these capabilities and payload capacity service ``task``?"""
    if task.weight > payload:
        return False
    return not task.cap or capabilities is None or task.cap in capabilities


@dataclass
class CbbaState:
    """One agent's CBBA state. ``y``: winning bid per task, ``z``: winner per task, ``s``:
    timestamp of the newest information we have from each agent, ``bundle`` in the order tasks
    were added, ``path`` in the order they will be visited."""
    me: int
    params: CbbaParams = field(default_factory=CbbaParams)
    tasks: dict[int, Task] = field(default_factory=dict)
    y: dict[int, float] = field(default_factory=dict)
    z: dict[int, int] = field(default_factory=dict)
    s: dict[int, float] = field(default_factory=dict)
    bundle: list[int] = field(default_factory=list)
    path: list[int] = field(default_factory=list)
    done: set[int] = field(default_factory=set)     # tasks this agent has serviced
    replan: bool = False      # a new task was learned: rebuild the bundle from scratch
    now_m: float = -math.inf  # mission clock (s) of the latest step: deadlines count from it
    expired: set[int] = field(default_factory=set)  # tasks past their deadline: gone for good
    gone: dict[int, float] = field(default_factory=dict)   # agent -> declared gone at (info t)
    released: int = 0         # claims of gone agents this agent reset (a count for reports)

    # -- tasks ---------------------------------------------------------------------------
    def learn(self, tasks) -> bool:
        """Add tasks (``Task`` or its wire form); True if any is new. A task past its
        deadline is never (re-)learned: neighbours may still gossip it."""
        new = False
        for t in tasks:
            known = t.id if isinstance(t, Task) else t[0]
            if known in self.tasks or known in self.expired:
                continue              # (what a neighbour repeats every beat: nothing new)
            if not isinstance(t, Task):
                t = Task.of(t)
            if t.id in self.expired or t.due < self.now_m:
                continue
            if t.id not in self.tasks:
                self.tasks[t.id] = t
                new = True
        self.replan |= new
        return new

    def winners(self) -> dict[int, int]:
        return {j: self.z.get(j, NONE) for j in sorted(self.tasks)}

    def can_do(self, j: int) -> bool:
        return can_do(self.params.capabilities, self.params.payload, self.tasks[j])


def path_score(p: CbbaParams, pos: tuple[float, float], path: list[Task],
               now_m: float = -math.inf) -> float:
    """Time-discounted reward of visiting ``path`` in order from ``pos``. From mission time
    ``now_m`` on, a task whose service would end after its deadline earns nothing (it still
    costs the time to fly there, so it is never worth adding)."""
    t = 0.0
    x, y = pos
    total = 0.0
    for task in path:
        t += math.hypot(task.x - x, task.y - y) / max(p.speed, EPS)
        if now_m + t + task.service <= task.due:
            total += p.reward * p.discount ** t
        t += task.service
        x, y = task.x, task.y
    return total


def best_insertion(st: CbbaState, pos, j: int) -> tuple[float, int]:
    """Marginal score of inserting task ``j`` into the path at its best place: (gain, index
    into ``st.path``). With ``open_capacity`` the path scored is the part still to fly (the
    serviced tasks are behind the agent)."""
    keep = [n for n, k in enumerate(st.path)
            if not (st.params.open_capacity and k in st.done)]
    tasks = [st.tasks[st.path[n]] for n in keep]
    base = path_score(st.params, pos, tasks, st.now_m)
    best, at = -math.inf, 0
    for n in range(len(tasks) + 1):
        cand = tasks[:n] + [st.tasks[j]] + tasks[n:]
        gain = path_score(st.params, pos, cand, st.now_m) - base
        if gain > best + EPS:
            best, at = gain, n
    at = keep[at] if at < len(keep) else len(st.path)
    return best, at


def outbids(y_new: float, z_new: int, y_old: float, z_old: int) -> bool:
    """Does bid (y_new by z_new) beat (y_old by z_old)? Higher bid wins; ties go to the lower
    agent id; any bid beats "no winner"."""
    if z_old == NONE:
        return z_new != NONE
    if y_new > y_old + EPS:
        return True
    if abs(y_new - y_old) <= EPS:
        return z_new != NONE and z_new < z_old
    return False


def build_bundle(st: CbbaState, pos: tuple[float, float]) -> bool:
    """Phase 1: add the best-scoring task we can win until the bundle is full.

    Bids are warped (never above the previous bid in the bundle) so the marginal gains are
    diminishing, which CBBA's convergence proof needs. Returns True if the bundle changed."""
    changed = False
    p = st.params

    def room():
        if not p.open_capacity:
            return len(st.bundle) < p.capacity
        return sum(1 for k in st.bundle if k not in st.done) < p.capacity

    while room():
        best_j, best_c, best_at = None, -math.inf, 0
        cap = min((st.y[k] for k in st.bundle if k not in st.done), default=math.inf)
        for j in sorted(st.tasks):
            if j in st.bundle or not st.can_do(j) or j in st.done:
                continue
            if p.open_capacity and st.done and st.z.get(j, NONE) not in (NONE, st.me):
                continue          # done its work: only what nobody holds
            c, at = best_insertion(st, pos, j)
            c = min(c, cap)
            if c <= EPS:
                continue
            if not outbids(c, st.me, st.y.get(j, 0.0), st.z.get(j, NONE)):
                continue
            if c > best_c + EPS:
                best_j, best_c, best_at = j, c, at
        if best_j is None:
            break
        st.bundle.append(best_j)
        st.path.insert(best_at, best_j)
        st.y[best_j] = best_c
        st.z[best_j] = st.me
        changed = True
    return changed


@dataclass
class CbbaMsg:
    """What an agent broadcasts: full winner/bid state plus its timestamps and tasks, and
    (on the wire) the path it says it will fly, which claim checks watch."""
    sender: int
    y: dict[int, float]
    z: dict[int, int]
    s: dict[int, float]
    tasks: list = field(default_factory=list)
    path: list[int] = field(default_factory=list)
    gone: dict[int, float] = field(default_factory=dict)   # agent -> declared gone at
    flying: bool | None = None    # on its way to its first task (None: it does not say)
    wp: list = field(default_factory=list)   # its waypoints before that task [(x, y), ...]


def make_msg(st: CbbaState) -> CbbaMsg:
    return CbbaMsg(st.me, dict(st.y), dict(st.z), dict(st.s),
                   [t.wire() for t in st.tasks.values()], list(st.path), dict(st.gone))


def _update(st: CbbaState, j: int, m: CbbaMsg) -> None:
    st.y[j] = m.y.get(j, 0.0)
    st.z[j] = m.z.get(j, NONE)


def _reset(st: CbbaState, j: int) -> None:
    st.y[j] = 0.0
    st.z[j] = NONE


def receive(st: CbbaState, m: CbbaMsg, now: float) -> None:
    """Phase 2 for one neighbour message: Choi et al. 2009 Table 1 (update / reset / leave)
    per task, then refresh the information timestamps."""
    i, k = st.me, m.sender
    if k == i:
        return
    st.learn(m.tasks)
    st.gone.pop(k, None)            # it speaks: alive after all
    take_gone(st, m, now)
    if st.gone:                     # a gone agent's claims, as the sender relays them: none
        dead = [j for j, w in m.z.items() if w in st.gone and w != k
                and m.y.get(j, 0.0) < LOCKED - EPS
                and m.s.get(w, -math.inf) <= st.gone[w] + st.params.grace_s]
        if dead:
            y, z = dict(m.y), dict(m.z)
            for j in dead:
                y[j], z[j] = 0.0, NONE
            m = replace(m, y=y, z=z)
    def newer(a):          # sender's information about agent a is newer than ours
        return m.s.get(a, -math.inf) > st.s.get(a, -math.inf)

    for j in set(m.z) | set(st.z):
        if j not in st.tasks:
            continue
        zk, yk = m.z.get(j, NONE), m.y.get(j, 0.0)
        zi, yi = st.z.get(j, NONE), st.y.get(j, 0.0)
        if zk == zi and yk == yi:
            continue        # we agree: every rule of the table below leaves it as it is
        if zk == k:
            if zi == i:
                if outbids(yk, zk, yi, zi):
                    _update(st, j, m)
            elif zi == k:
                _update(st, j, m)
            elif zi == NONE:
                _update(st, j, m)
            else:           # zi = m, someone else
                if newer(zi) or outbids(yk, zk, yi, zi):
                    _update(st, j, m)
        elif zk == i:
            if zi == i:
                pass
            elif zi == k:
                _reset(st, j)
            elif zi == NONE:
                pass
            else:
                if newer(zi):
                    _reset(st, j)
        elif zk != NONE:    # sender thinks a third agent m wins
            mm = zk
            if zi == i:
                if newer(mm) and outbids(yk, zk, yi, zi):
                    _update(st, j, m)
            elif zi == k:
                if newer(mm):
                    _update(st, j, m)
                else:
                    _reset(st, j)
            elif zi == mm:
                if newer(mm):
                    _update(st, j, m)
            elif zi == NONE:
                if newer(mm):
                    _update(st, j, m)
            else:           # zi = n, a fourth agent
                if newer(mm) and newer(zi):
                    _update(st, j, m)
                elif newer(mm) and outbids(yk, zk, yi, zi):
                    _update(st, j, m)
                elif newer(zi) and not newer(mm) and st.s.get(mm, -math.inf) > m.s.get(mm, -math.inf):
                    _reset(st, j)
        else:               # sender thinks nobody wins
            if zi == i:
                pass
            elif zi == k:
                _update(st, j, m)
            elif zi != NONE and newer(zi):
                _update(st, j, m)
    # timestamps: direct contact now, the sender's view of everyone else if newer
    st.s[k] = max(st.s.get(k, -math.inf), now)
    for a, t in m.s.items():
        if a != i and t > st.s.get(a, -math.inf):
            st.s[a] = t
    refute_gone(st)
    release_outbid(st)


# -- failures: gone winners ------------------------------------------------------------------

def declare_gone(st: CbbaState, k: int, at: float | None = None) -> bool:
    """Declare agent ``k`` gone as of information time ``at`` (default: our newest news of
    it) and reset its claims that are not serviced; True if it was not gone already."""
    if k == st.me or k in st.gone:
        return False
    st.gone[k] = st.s.get(k, -math.inf) if at is None else at
    _release_gone(st, k)
    return True


def _release_gone(st: CbbaState, k: int) -> None:
    for j, w in list(st.z.items()):
        if w == k and st.y.get(j, 0.0) < LOCKED - EPS:
            _reset(st, j)
            st.released += 1


def take_gone(st: CbbaState, m: CbbaMsg, now: float) -> None:
    """Declarations the sender relays: taken where our own newest news of the agent is no
    newer than the declaration allows and at least ``grace_s`` old (an agent we heard of a
    moment ago is not gone, whoever says so)."""
    g = st.params.grace_s
    for a, t in m.gone.items():
        if a == st.me or a == m.sender or a in st.gone:
            continue
        mine = st.s.get(a, -math.inf)
        if mine <= t + g and now - mine >= g:
            declare_gone(st, a, t)


def refute_gone(st: CbbaState) -> list[int]:
    """Agents declared gone of whom newer news has arrived since: alive after all."""
    back = [a for a, t in st.gone.items() if st.s.get(a, -math.inf) > t + st.params.grace_s]
    for a in back:
        del st.gone[a]
    return back


def lapse(st: CbbaState, now: float) -> list[int]:
    """The lease: winners nobody has newer news of than ``lease_s`` are declared gone."""
    if not math.isfinite(st.params.lease_s):
        return []
    out = []
    for w in {w for j, w in st.z.items() if w not in (NONE, st.me)
              and st.y.get(j, 0.0) < LOCKED - EPS}:
        if w not in st.gone and now - st.s.get(w, -math.inf) > st.params.lease_s:
            declare_gone(st, w)
            out.append(w)
    return out


def release_outbid(st: CbbaState) -> bool:
    """Drop from the bundle the first task we no longer win and every task added after it
    (their bids assumed it); reset those later tasks so they are re-auctioned."""
    for n, j in enumerate(st.bundle):
        if st.z.get(j) != st.me:
            later = st.bundle[n + 1:]
            for k in later:
                if st.z.get(k) == st.me:
                    _reset(st, k)
            dropped = set(st.bundle[n:])
            st.bundle = st.bundle[:n]
            st.path = [k for k in st.path if k not in dropped]
            return True
    return False


def mark_done(st: CbbaState, j: int) -> None:
    """We serviced task ``j``: lock our bid so the task is never re-auctioned (a later,
    closer bidder would otherwise outbid us and service it a second time)."""
    st.done.add(j)
    if st.z.get(j) == st.me:
        st.y[j] = LOCKED


def release_all(st: CbbaState) -> None:
    """Give up the whole bundle (bids reset) so it is rebuilt over every task known now.

    Why: a bundle only grows in CBBA, so a task learned late (multi-hop gossip, a sensor
    reading) could never displace an earlier, worse pick; the resulting assignment was up to
    50 % costlier than sequential greedy on line graphs. Tasks already serviced stay ours."""
    keep = [j for j in st.bundle if j in st.done]
    for j in st.bundle:
        if j not in keep and st.z.get(j) == st.me:
            _reset(st, j)
    st.bundle = keep
    st.path = [j for j in st.path if j in keep]
    st.replan = False


def expire(st: CbbaState, now_m: float) -> bool:
    """Forget every task past its deadline (mission clock ``now_m``): it leaves the table,
    the bundle and the path, with every bundle task added after it (their bids assumed it),
    and is never re-learned. True if the own bundle changed."""
    gone = [j for j, t in st.tasks.items() if t.due < now_m]
    if not gone:
        return False
    changed = False
    for j in gone:
        if j in st.bundle:
            n = st.bundle.index(j)
            later = [k for k in st.bundle[n + 1:] if k not in st.done]
            for k in later:
                if st.z.get(k) == st.me:
                    _reset(st, k)
            st.bundle = st.bundle[:n] + [k for k in st.bundle[n + 1:] if k in st.done]
            st.path = [k for k in st.path if k != j and k not in later]
            changed = True
        for d in (st.tasks, st.y, st.z):
            d.pop(j, None)
        st.expired.add(j)
    return changed


def step(st: CbbaState, pos: tuple[float, float], msgs: list[CbbaMsg], now: float,
         now_m: float | None = None) -> bool:
    """One CBBA iteration: consensus over the messages heard, then rebuild the bundle.
    Returns True if our winners or bundle changed (the shell flies once nothing changed for
    a while). With ``params.settle_on_bundle`` only a change of the own bundle or path
    counts: a liar whose claims lose can keep the others' winner entries changing for ever
    (CBBA lets a claimant with newer information about the winner unseat it), so under
    attack "nothing changed" never comes."""
    def state():
        if st.params.settle_on_bundle:
            return tuple(st.bundle), tuple(st.path)
        return tuple(st.bundle), tuple(sorted(st.z.items()))
    before = state()
    if now_m is not None:          # the mission clock: deadlines count from it
        st.now_m = now_m
        expire(st, now_m)
    for m in msgs:
        receive(st, m, now)
    lapse(st, now)
    if st.replan:
        release_all(st)
    build_bundle(st, pos)
    st.s[st.me] = now
    return before != state()


# -- wire form (inside Heartbeat.ext["cbba"]) ------------------------------------------------

def encode_msg(m: CbbaMsg, bundle: list[int] | None = None, done=()) -> dict:
    """Compact wire form: task ids sorted, bids/winners aligned with them; the agents
    declared gone (``ga``, ``gt``) only when there are any."""
    ids = sorted(m.z)
    out = {"ids": ids, "y": [round(m.y.get(j, 0.0), 6) for j in ids],
           "z": [m.z.get(j, NONE) for j in ids],
           "sa": sorted(m.s), "st": [m.s[a] for a in sorted(m.s)],
           "tasks": m.tasks, "b": list(bundle or []), "done": sorted(done)}
    if m.gone:
        out["ga"] = sorted(m.gone)
        out["gt"] = [m.gone[a] for a in out["ga"]]
    return out


def with_way(d: dict, flying: bool, wp=()) -> dict:
    """The wire form ``d`` with the sender's phase (``ph``: 1 = on its way to its first
    task, 0 = holding claims it does not fly to yet) and its waypoints before that task
    (``wp``: x0, y0, x1, y1, ..., what the claim checks measure its progress along)."""
    d["ph"] = 1 if flying else 0
    if wp:
        d["wp"] = [round(float(c), 3) for p in list(wp)[:MAX_WP] for c in p]
    return d


def decode_msg(sender: int, d) -> CbbaMsg | None:
    """The wire form from a neighbour as a ``CbbaMsg``; None if it is malformed (the caller
    counts it). A payload the codec checked (``CbbaPayload``, what ``Heartbeat.ext["cbba"]``
    holds) is taken as it is; any other map is checked against the same declaration
    (mesh/messages.py ``CbbaWire``: one check per payload, whichever way it came)."""
    if not isinstance(d, CbbaPayload):
        try:
            d = CbbaPayload.validate(d)
        except CodecError:
            return None
    ids = d["ids"]
    out_y = dict(zip(ids, d["y"]))      # (checked: floats already, an int read as a float)
    out_z = dict(zip(ids, d["z"]))
    out_s = dict(zip(d["sa"], d["st"]))
    clean = []
    for t in d.get("tasks", ()):
        task = [t[0], float(t[1]), float(t[2]), float(t[3])]
        if len(t) >= 6:
            task += [t[4], float(t[5])]
        if len(t) == 7:
            task.append(float(t[6]))
        clean.append(task)
    gone = dict(zip(d.get("ga", ()), map(float, d.get("gt", ()))))
    ph, wp = d.get("ph"), d.get("wp", ())
    return CbbaMsg(sender, out_y, out_z, out_s, clean, list(d.get("b", ())), gone,
                   None if ph is None else bool(ph),
                   [(float(wp[n]), float(wp[n + 1])) for n in range(0, len(wp) - 1, 2)])
