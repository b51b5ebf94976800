"""Coordination behaviours (stages 2-4): task allocation (CBBA), coverage, map fusion, and the
combined mission. Each is a thin shell over pure mechanisms (``agent/cbba.py``,
``agent/coverage.py``, ``agent/fusion.py``): it reads the agent's local view (own sensors,
what neighbours broadcast), steps the mechanism, and returns a velocity plus the radio payload
for this tick. Nothing here sees ground truth.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from agent import cbba
from agent.avoidance import OrcaMode, class_bodies
from agent.behaviour import Behaviour, Decision, View
from agent.claim_guard import ClaimGuard, GuardParams
from agent.coverage import CoverageGrid, choose_target, sector_of
from agent.detour import OCCUPIED_L, Detour
from agent.failure_detector import DetectorParams, SilenceDetector
from agent.flocking import Flock
from agent.fusion import MapFusion
from agent.neighbours import NeighbourTable
from agent.parking import park_spot
from agent.position_check import out_of_reach, scan_verdict
from agent.robust_fusion import RobustParams
from agent.steering import clamp_speed, scan_repulsion
from mesh.geometry import extrapolate
from mesh.params import (AllocateParams, CoverParams, FlockParams, MapParams, MissionParams,
                         OrcaParams)

SAFE = 0.8            # m, scan distance that pushes an agent off walls and others
PUSH = 1.2


def drive_to(v, tx: float, ty: float, speed: float, slow_within: float = 0.0):
    """Velocity towards (tx, ty) with reactive scan repulsion; slows down on arrival."""
    dx, dy = tx - v.x, ty - v.y
    d = math.hypot(dx, dy)
    if d < 0.03:
        return 0.0, 0.0, math.atan2(v.vy, v.vx) if (v.vx or v.vy) else 0.0
    s = speed if d > slow_within else max(0.15, speed * d / max(slow_within, 1e-6))
    ux, uy = dx / d, dy / d
    rx, ry = scan_repulsion(v.scan, SAFE)
    if d > 0.6 and (rx or ry):
        ux, uy = ux + PUSH * rx, uy + PUSH * ry
        n = math.hypot(ux, uy) or 1.0
        ux, uy = ux / n, uy / n
    vx, vy = clamp_speed(s * ux, s * uy, v.mission.vmax)
    return vx, vy, math.atan2(uy, ux)


def keep_right(vx: float, vy: float, side: float, vmax: float) -> tuple[float, float]:
    """``side`` m/s to the right of the direction of flight (a right-hand rule: two drones
    meeting head on both turn right, so symmetric approaches do not lock), at most ``vmax``."""
    s = math.hypot(vx, vy)
    if s < 0.3 or side <= 0:
        return vx, vy
    return clamp_speed(vx + side * vy / s, vy - side * vx / s, vmax)


def way_of(detour) -> list:
    """The waypoints a detour still has to fly before its goal (none without a plan)."""
    if detour is None or detour.path is None:
        return []
    return [tuple(q) for q in detour.path[detour.k:-1]]


def standing(v, radius_of, slow: float = 0.2) -> list[tuple[float, float, float]]:
    """(x, y, radius) of the neighbours heard standing still (parked, or stuck)."""
    return [(n.x, n.y, radius_of(n.id)) for n in v.neighbours.values()
            if math.hypot(n.vx, n.vy) < slow]


def _new_heard(last_seq: dict, v, key: str):
    """(neighbour, payload) for neighbours whose newest packet we have not used yet."""
    out = []
    for n in v.neighbours.values():
        if last_seq.get(n.id) == n.seq:
            continue
        last_seq[n.id] = n.seq
        if key in n.ext:
            out.append((n, n.ext[key]))
    return out


class Allocate(Behaviour):
    """CBBA over the radio, then drive the agreed path and service each task.

    Tasks are learned from the own task sensor (``View.sensed["tasks"]``) and from neighbours'
    CBBA messages. The agent moves once its winners and bundle have been stable for
    ``settle_s`` (a local notion of convergence); it keeps bidding while it moves, so late
    news still re-allocates.

    Hardened (any ``guard_*`` param), a ``ClaimGuard`` filters what was heard before CBBA
    sees it, and "stable" means the own bundle and path only (``settle_on_bundle``, also a
    switch of its own: a liar can keep the winner table changing for ever); and to fly and
    service, only the first task still to do must have stayed first for ``settle_s``: a liar
    who keeps winning and dropping the task in a later slot of the bundle would otherwise
    hold an agent that sits on its first task from ever servicing it.

    Failures: a winner nobody has news of for ``lease_s``, or a neighbour silent for
    ``silence_s`` where it must be within radio range (``agent/failure_detector.py``), is
    declared gone and its claims are re-auctioned (``agent/cbba.py``); with
    ``open_capacity`` an agent that has serviced its tasks takes those nobody holds."""

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.st: cbba.CbbaState | None = None
        self.guard: ClaimGuard | None = None
        self.pos = (0.0, 0.0)
        self.now = 0.0
        self.last_seq: dict[int, int] = {}
        self.stable_since: float | None = None
        self.first: int | None = None          # the first task of its path still to do ...
        self.first_since: float | None = None  # ... first since (the hardened settle rule)
        self.at_task_since: float | None = None
        self.bad = 0
        self.ticks = 0
        self.tasks_until = 0      # send the task list on every tick up to this one
        self.orca: OrcaMode | None = None     # with avoid_service
        self.detector: SilenceDetector | None = None
        self.reach = None                     # sender -> radio range (position checks)
        self.own_filter = None                # its own filtered pose (agent/estimator.py)
        self.flying = False                   # on its way to its first task (on the wire)
        self.waypoints: list = []             # its detour's waypoints before that task
        self.ways: dict[int, tuple] = {}      # neighbour -> (its position, its next task)
        self.park_at: tuple | None = None     # where it waits with nothing to do
        self.park_t = -math.inf
        self.parks = 0
        self.detour: Detour | None = None     # allocate with avoid_service: round drones
        self._bodies_src, self._bodies = None, {}

    TASKS_EVERY = 10              # ticks between task-list refreshes once nothing is new

    def _start(self, v: View) -> None:
        p = self.params(v.mission, AllocateParams)
        gp = GuardParams(progress=p.guard_progress, damping=p.guard_damping,
                         plausible=p.guard_plausible, settle_s=p.settle_s,
                         bound_s=p.guard_bound_s, lease_s=p.guard_lease_s, ban_s=p.guard_ban_s,
                         min_progress_m=p.guard_min_progress_m,
                         half_life_s=p.guard_half_life_s)
        # a team of classes: bid only on what the own class can do, with its own speed
        ro = self.roster(v.mission)
        own = ro.by_agent().get(self.id)
        mine = cbba.class_of(own[1], own[0]) if own is not None else None
        self.st = cbba.CbbaState(self.id, cbba.CbbaParams(
            capacity=p.capacity, speed=p.speed, reward=p.reward, discount=p.discount,
            capabilities=mine.capabilities if mine else None,
            payload=mine.payload if mine else math.inf,
            settle_on_bundle=gp.on or p.settle_on_bundle,
            lease_s=p.lease_s if p.lease_s > 0 else math.inf,
            grace_s=max(p.silence_s, 0.5), open_capacity=p.open_capacity))
        if p.silence_s > 0:
            self.detector = self._detector(v, p)
        if gp.on:
            t = v.sensed.get("mission_t") if isinstance(v.sensed, dict) else None
            t0 = v.now - t if isinstance(t, (int, float)) and math.isfinite(t) else v.now
            # the roster bounds each neighbour by its class's top speed; without one every
            # agent flies at most the mission's top speed
            roster = cbba.team_classes(ro)
            top = cbba.AgentClass(speed=max([p.speed, v.mission.vmax]
                                            + [c.speed for c in roster.values()]))
            self.guard = ClaimGuard(self.id, dataclasses.replace(gp, t_start=t0),
                                    self.st.params, classes=roster, default_class=top)

    def _links(self, v: View):
        """(range_of, speed_of): each sender's radio range and top speed (its class's from
        the roster, else the run's: ``Mission.radio_range``, ``Mission.max_speed``); None
        where the mission does not say how far the radio reaches."""
        m = v.mission
        reach, top = float(getattr(m, "radio_range", 0.0)), float(getattr(m, "max_speed", 0.0))
        if not (reach > 0 and top > 0):
            return None
        by = self.roster(m).by_agent()
        ranges = {a: c.radio_range for a, (_, c) in by.items() if c.radio_range > 0}
        tops = {a: c.max_speed for a, (_, c) in by.items()}
        top = max([top, m.vmax] + list(tops.values()))
        return (lambda k: ranges.get(k, reach)), (lambda k: tops.get(k, top))

    def _detector(self, v: View, p: AllocateParams) -> SilenceDetector | None:
        """The silence detector, bounded by each sender's radio range and top speed."""
        links = self._links(v)
        if links is None:
            return None
        return SilenceDetector(self.id, *links, DetectorParams(silence_s=p.silence_s))

    def _position_ok(self, v: View, n, msg) -> bool:
        """Is neighbour ``n``'s heard position possible (``agent/position_check.py``)? The
        radio's reach always; the own scan for a sender on its way to a task (its heartbeat
        carries its filtered estimate) when this agent keeps one of its own. The verdicts
        go to the claim checks (it takes several to catch a sender)."""
        if self.reach is None:
            links = self._links(v)
            self.reach = links[0] if links is not None else (lambda k: math.inf)
        x, y = extrapolate(n.x, n.y, n.vx, n.vy, v.now - n.sent_t, 0.5)
        if out_of_reach((v.x, v.y), (x, y), self.reach(n.id)):
            self.guard.position_lie(n.id, v.now)
            return False
        f = self.own_filter
        scan = getattr(v, "scan", None)
        if msg.flying and scan and f is not None and f.state is not None:
            ex, ey, evx, evy = f.state
            dt = min(0.5, max(0.0, v.now - f.t))
            verdict = scan_verdict((ex + evx * dt, ey + evy * dt), scan, v.scan_range, (x, y),
                                   self.radius_of(v, n.id), v.mission.radius)
            if verdict is not None:
                self.guard.position_lie(n.id, v.now, scan=verdict)
                return not verdict
        return True

    def guard_from(self, t: float) -> None:
        """Claims must be earned by motion from wall time ``t`` on (the service phase)."""
        if self.guard is not None and self.guard.params.active_from == -math.inf:
            self.guard.params = dataclasses.replace(self.guard.params, active_from=t)

    def cbba_tick(self, v: View) -> bool:
        if self.st is None:
            self._start(v)
        st = self.st
        self.pos, self.now = (v.x, v.y), v.now
        sensed = v.sensed.get("tasks") if isinstance(v.sensed, dict) else None
        if isinstance(sensed, list) and sensed:
            got = cbba.decode_msg(self.id, {"ids": [], "y": [], "z": [], "sa": [], "st": [],
                                            "tasks": sensed})
            if got is None:
                self.bad += 1              # malformed sensor reading: counted, ignored
            else:
                st.learn(got.tasks)
        msgs = []
        for n, payload in _new_heard(self.last_seq, v, "cbba"):
            msg = cbba.decode_msg(n.id, payload) if isinstance(payload, dict) else None
            if msg is None:
                self.bad += 1
                continue
            msgs.append(msg)
            nxt = next((j for j in msg.path if j in st.tasks and j not in st.done
                        and st.y.get(j, 0.0) < cbba.LOCKED - cbba.EPS), None)
            self.ways[n.id] = ((n.x, n.y), (st.tasks[nxt].x, st.tasks[nxt].y)) \
                if nxt is not None else None
            if self.guard is not None and (not self.guard.params.plausible
                                           or self._position_ok(v, n, msg)):
                self.guard.observe(n.id, n.x, n.y, v.now)
            if self.detector is not None:
                self.detector.heard(n.id, n.x, n.y, v.now)
        if self.detector is not None:
            for k in self.detector.tick(v.now, v.x, v.y):
                cbba.declare_gone(st, k)
        if self.guard is not None:
            msgs = self.guard.check(st, msgs, v.now)
        if st.replan:                 # news: gossip the task list on the next ticks
            self.tasks_until = self.ticks + 3
        t_m = v.sensed.get("mission_t") if isinstance(v.sensed, dict) else None
        t_m = float(t_m) if isinstance(t_m, (int, float)) and math.isfinite(t_m) else None
        changed = cbba.step(st, (v.x, v.y), msgs, v.now, t_m)
        self.ticks += 1
        if changed or self.stable_since is None:
            self.stable_since = v.now
        first = next((j for j in st.path if j not in st.done), None)
        if first != self.first or self.first_since is None:
            self.first, self.first_since = first, v.now
        return changed

    def allocation_ext(self) -> dict:
        """Full winner/bid state every tick; the task list (most of the bytes) only right
        after something new was learned and then every ``TASKS_EVERY`` ticks, which is
        enough for late or lossy neighbours to learn every task."""
        st = self.st
        if self.adversary is not None:
            d = self.adversary.cbba_ext(st, self.pos, self.now)
        else:
            d = cbba.encode_msg(cbba.make_msg(st), st.path, st.done)
            if self.guard is not None:    # the claim checks are the only reader of the way
                d = cbba.with_way(d, self.flying, self.waypoints)
        if self.ticks > self.tasks_until and self.ticks % self.TASKS_EVERY != self.id % self.TASKS_EVERY:
            d["tasks"] = []
        return d

    def drive(self, v: View, speed: float, via=None):
        """Visit the path in order; service each task by staying on it for its service time.
        ``via(v, task) -> (x, y)``: where to steer on the way (default: the task itself)."""
        st = self.st
        if self.adversary is not None and not self.adversary.services:
            return None                    # an allocation liar never services
        p = self.params(v.mission, AllocateParams)
        settle, tol = p.settle_s, p.service_tol
        todo = [j for j in st.path if j not in st.done]
        since = self.stable_since if self.guard is None else self.first_since
        if not todo or v.now - since < settle:
            self.at_task_since = None
            return None
        t = st.tasks[todo[0]]
        d = math.hypot(t.x - v.x, t.y - v.y)
        if d < tol * 0.6:
            if self.at_task_since is None:
                self.at_task_since = v.now
            if v.now - self.at_task_since >= t.service + 0.3:
                cbba.mark_done(st, t.id)
                self.at_task_since = None
        elif d > tol:
            self.at_task_since = None
        tx, ty = (t.x, t.y) if via is None else via(v, t)
        return drive_to(v, tx, ty, speed, slow_within=1.0 if (tx, ty) == (t.x, t.y) else 0.0)

    def trusted_view(self, v: View) -> View:
        """The view without the neighbours caught lying about their position, for flying:
        ORCA and the detour would give way to a phantom where the liar says it is (a ghost
        dwelling on the task it claims kept every honest agent 0.6-1 m off that task). Its
        real body is still in the own scan, avoided as a surface."""
        liars = self.guard.liars if self.guard is not None else ()
        table = getattr(v.neighbours, "table", None)
        if not liars or table is None or not any(k in liars for k in table):
            return v
        nt = NeighbourTable(v.neighbours.own, v.neighbours.timeout)
        nt.table = {k: n for k, n in table.items() if k not in liars}
        return dataclasses.replace(v, neighbours=nt)

    def disguise(self, v: View, d: Decision) -> Decision:
        """Chaos: a liar about its own position (``ghost``) puts its false pose into the
        heartbeat instead of its estimate."""
        a = self.adversary
        if a is None or not a.fakes_position or self.st is None:
            return d
        return dataclasses.replace(d, est=a.pose(self.st, (v.x, v.y), v.now))

    def idle(self) -> bool:
        """Nothing left to do: no task of its own that is not serviced."""
        st = self.st
        return st is not None and not any(j not in st.done for j in st.path)

    def radius_of(self, v: View, k: int) -> float:
        m = v.mission
        if m is not self._bodies_src:
            self._bodies_src, self._bodies = m, class_bodies(self.roster(m))
        return self._bodies.get(k, (m.radius, 0.0))[0]

    def park(self, v: View, speed: float, free=None):
        """Idle: fly to a parking spot (``agent/parking.py``) and wait there; None while it
        is not idle, parking is off, or no spot qualifies (it holds still). ``free()``
        gives the own map's ``free(x, y)`` (None: an open arena), asked only when a spot is
        chosen."""
        p = self.params(v.mission, AllocateParams)
        arena = getattr(v.mission, "arena", None)
        if not p.park or not arena or not self.idle() or (self.adversary is not None
                                                          and not self.adversary.services):
            self.park_at = None
            return None
        st = self.st
        open_xy, done_xy = [], []
        for j, t in st.tasks.items():
            done = j in st.done or st.y.get(j, 0.0) >= cbba.LOCKED - cbba.EPS
            (done_xy if done else open_xy).append((t.x, t.y))
        others = [(n.x, n.y) for n in v.neighbours.values()]
        ways = [w for k, w in self.ways.items() if w is not None and k in v.neighbours.table]
        if self.park_at is None or v.now - self.park_t >= 1.0:
            self.park_t = v.now
            spot = park_spot(self.id, (v.x, v.y), tuple(arena), open_xy,
                             others=[o for o in others
                                     if self.park_at is None
                                     or math.dist(o, self.park_at) > 0.3],
                             ways=ways, free=free() if free is not None else None,
                             done_tasks=done_xy)
            keep = self.park_at is not None and spot is not None and \
                math.dist(spot, self.park_at) < 0.3
            if spot is not None and not keep:
                if self.park_at is None or math.dist(spot, (v.x, v.y)) > 0.05:
                    self.parks += 1
                self.park_at = spot
            elif spot is None:
                self.park_at = None
        if self.park_at is None:
            return None
        return drive_to(v, *self.park_at, speed, slow_within=1.0)

    def _via_agents(self, v: View, task) -> tuple[float, float]:
        """Round the drones standing in the way (no map: an open arena)."""
        if self.detour is None:
            self.detour = Detour()
        m = v.mission
        arena = tuple(m.arena)
        shape = (int(math.ceil(arena[1] / 0.5)), int(math.ceil(arena[0] / 0.5)))
        return self.detour.target(v.now, v.x, v.y, (task.x, task.y),
                                  lambda: np.zeros(shape), 0.5, m.radius,
                                  standing(v, lambda k: self.radius_of(v, k)))

    def step(self, v: View) -> Decision:
        self.cbba_tick(v)
        v = self.trusted_view(v)
        p = self.params(v.mission, AllocateParams)
        via = self._via_agents if p.avoid_service and p.detour_agents else None
        cmd = self.drive(v, p.speed, via=via)
        self.flying, self.waypoints = cmd is not None, way_of(self.detour)
        if cmd is None:
            cmd = self.park(v, p.speed)
        elif p.avoid_service and p.keep_right:
            side = self.params(v.mission, OrcaParams).orca_bias
            vx, vy = keep_right(cmd[0], cmd[1], side, v.mission.vmax)
            cmd = (vx, vy, cmd[2])
        ext = {"cbba": self.allocation_ext()}
        vx, vy = 0.0, 0.0
        if cmd is not None:
            vx, vy, self.heading = cmd
        if p.avoid_service:
            # the drive (or holding still) is the preference; ORCA keeps the bodies apart,
            # each neighbour at its own class's size in a team of classes
            if self.orca is None:
                self.orca = OrcaMode(self.id)
                self.own_filter = self.orca.filter
            vx, vy, est = self.orca.guard_velocity(v, vx, vy)
            return self.disguise(v, Decision(vx, vy, self.heading, ext, est=est))
        return self.disguise(v, Decision(vx, vy, self.heading, ext))

    def report(self) -> dict:
        out = {"cbba_bad": self.bad}
        if self.st is not None and (self.st.gone or self.st.released):
            out["gone"] = {"agents": sorted(self.st.gone), "released": self.st.released}
        if self.guard is not None:
            out.update(self.guard.report())
        if self.orca is not None:
            out.update(self.orca.report())
        if self.parks:
            out["parks"] = self.parks
        if self.detour is not None:
            out.update(self.detour.report())
        return out


class Cover(Behaviour):
    """Sweep the arena: go to the nearest cell not yet known to be covered inside the own
    Voronoi region (closer to us than to any neighbour we hear). Covered cells are learned
    from the own sensor footprint, from every neighbour's heard position, and from the
    coverage bitmaps neighbours broadcast (OR-merge: idempotent)."""

    SHARE_EVERY = 10      # ticks between coverage bitmap broadcasts
    SHARE_WINDOW_S = 2.0  # persistent coverage: a broadcast names the cells swept this recently
    RETARGET_S = 0.5
    KEEPS_TIMES = False   # keep when each cell was swept even without revisits (revisit_s 0)

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.rng = rng
        self.grid: CoverageGrid | None = None
        self.target = None
        self.target_t = -1e9
        self.ticks = 0
        self.last_seq: dict[int, int] = {}
        self.heading = float(rng.uniform(-math.pi, math.pi))
        self.bad = 0
        self.pin = None           # (target, best distance, since): a target it cannot reach
        self.given_up = 0
        self.home: np.ndarray | None = None   # coverage cells of the own home sector
        self.marked: dict[int, tuple] = {}     # neighbour -> the report its disc was marked at

    def cover_mark(self, v: View) -> dict:
        """Update the coverage knowledge from the own sensor, heard positions and heard
        bitmaps; the bitmap to broadcast this tick, if any (``{"cov": ...}``)."""
        m = v.mission
        p = self.params(m, CoverParams)
        if self.grid is None:
            self.grid = CoverageGrid(tuple(m.arena), p.cell)
        g = self.grid
        r = p.sensor_r
        timed = bool(p.revisit_s) or self.KEEPS_TIMES
        g.mark_disc(v.x, v.y, r, v.now if timed else None)
        marked, xs, ys, ts = self.marked, [], [], []
        for n in v.neighbours.values():
            # a report is marked once: marking the same disc again changes nothing (the
            # grid only ever gains cells and later sweep times)
            rep = (n.x, n.y, n.sent_t, r, timed)
            if marked.get(n.id) != rep:
                marked[n.id] = rep
                xs.append(n.x), ys.append(n.y), ts.append(n.sent_t)
        g.mark_discs(xs, ys, r, ts if timed else None)
        for n, payload in _new_heard(self.last_seq, v, "cov"):
            at = n.sent_t - self.SHARE_WINDOW_S if timed else None
            if not (isinstance(payload, bytes) and g.merge_bits(payload, at)):
                self.bad += 1
        self.ticks += 1
        ext = {}
        if self.ticks % self.SHARE_EVERY == (self.id % self.SHARE_EVERY):
            ext["cov"] = g.recent_bits(v.now, self.SHARE_WINDOW_S) if timed else g.to_bits()
        return ext

    def cover_tick(self, v: View):
        ext = self.cover_mark(v)
        p = self.params(v.mission, CoverParams)
        g, revisit = self.grid, p.revisit_s
        if self.target is not None and p.give_up_s > 0 and self._pinned(v, p.give_up_s):
            # a target it cannot get to (inside an obstacle, behind a wall): given up as if
            # swept, else it pins the drone against the wall for good
            g.mark_disc(*self.target, 0.75 * g.cell, v.now if revisit else None)
            self.given_up += 1
            self.target = None
        if (self.target is None or not g.is_due_point(*self.target, v.now, revisit)
                or v.now - self.target_t > self.RETARGET_S):
            others = [(n.x, n.y) for n in v.neighbours.values()]
            todo = g.due(v.now, revisit) if revisit else None
            walls = self.unreachable(g) if p.skip_occupied else None
            if walls is not None:        # cells seen occupied: nobody can sweep them
                todo = (g.due(v.now, revisit) if todo is None else todo) & ~walls
            if p.home_sectors > 0:       # the own home sector first, while it has work
                if self.home is None:
                    self.home = sector_of(g.cx, g.cy, tuple(v.mission.arena),
                                          p.home_sectors) == self.id % p.home_sectors
                base = ~g.covered if todo is None else todo
                if (base & self.home).any():
                    todo, others = base & self.home, []
            if revisit:
                age = np.minimum(v.now - g.seen, 3.0 * revisit)
                self.target = choose_target(g, (v.x, v.y), others, self.heading,
                                            todo=todo, age=age, stale_weight=p.stale_weight)
            else:
                self.target = choose_target(g, (v.x, v.y), others, self.heading, todo=todo)
            self.target_t = v.now
        speed = p.speed
        if self.target is None:
            return (0.0, 0.0, self.heading), ext
        vx, vy, h = drive_to(v, *self.target, speed)
        self.heading = h
        return (vx, vy, h), ext

    def unreachable(self, g: CoverageGrid):
        """Coverage cells no drone can get into (None: nothing known); ``MapBuild`` knows."""
        return None

    PIN_M = 0.3           # m closer to the sweep target that counts as getting there

    def _pinned(self, v: View, give_up_s: float) -> bool:
        """Has the drone got no ``PIN_M`` closer to its sweep target for ``give_up_s``?"""
        d = math.dist((v.x, v.y), self.target)
        if self.pin is None or self.pin[0] != self.target or d < self.pin[1] - self.PIN_M:
            self.pin = (self.target, d, v.now)
            return False
        return v.now - self.pin[2] > give_up_s

    def step(self, v: View) -> Decision:
        (vx, vy, h), ext = self.cover_tick(v)
        return Decision(vx, vy, h, ext)

    def report(self) -> dict:
        return {"cov_known": round(self.grid.fraction(), 4) if self.grid else 0.0,
                "cov_bad": self.bad}


class MapBuild(Cover):
    """Explore like ``Cover`` while building a log-odds occupancy grid from the own range
    scans and fusing neighbours' per-source map tiles (``agent/fusion.py``). The fused map is
    reported in ``Status.ext`` so the world can score it against truth."""

    MOVER_SLACK = 0.25      # m beyond a drone's radius: its position noise, age and lag

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.fusion: MapFusion | None = None
        self.map_seq: dict[int, int] = {}

    def map_tick(self, v: View) -> dict:
        m = v.mission
        p = self.params(m, MapParams)
        if self.fusion is None:
            self.fusion = MapFusion(self.id, tuple(m.arena), p.map_cell,
                                    budget_bytes=p.map_budget,
                                    robust=RobustParams() if p.map_robust else None)
        f = self.fusion
        movers = [extrapolate(n.x, n.y, n.vx, n.vy, v.now - n.sent_t, 0.5)   # the drones
                  for n in v.neighbours.values()]                             # heard, now
        f.integrate_scan(v.x, v.y, v.scan, v.scan_range, m.radius, v.now, movers,
                         m.radius + self.MOVER_SLACK)
        for n, payload in _new_heard(self.map_seq, v, "map"):
            if not f.receive(payload):
                self.bad += 1
        every = p.map_every
        if self.ticks % every == self.id % every:
            out = (f.outgoing(v.now) if self.adversary is None
                   else self.adversary.map_payload(f, v.now))
            if out:
                return {"map": out}
        return {}

    def unreachable(self, g: CoverageGrid):
        """The coverage cells whose centre lies in a cell of the own fused map seen occupied:
        a sweep target inside an obstacle pins a drone against its wall for good (it sat
        0.1 m from a task next to one, and serviced it by accident)."""
        f = self.fusion
        if f is None:
            return None
        occ = f.fused() > OCCUPIED_L
        c = f.own.cell
        ny, nx = occ.shape
        ix = np.minimum(nx - 1, (g.cx / c).astype(int))
        iy = np.minimum(ny - 1, (g.cy / c).astype(int))
        return occ[iy, ix]

    def step(self, v: View) -> Decision:
        (vx, vy, h), ext = self.cover_tick(v)
        ext.update(self.map_tick(v))
        return Decision(vx, vy, h, ext)

    def report(self) -> dict:
        out = super().report()
        if self.fusion is not None:
            rep = self.fusion.report()
            w = rep["map"].get("source_weights")
            if w is not None:        # the wire allows string keys only: pairs instead
                rep["map"]["source_weights"] = [[k, min(1.0, max(0.0, x))]
                                                for k, x in sorted(w.items())]
            out.update(rep)
        return out


class MissionMode(MapBuild):
    """The combined mission: align headings first (Vicsek consensus, ``flock_s`` seconds of
    the mission clock at ``flock_speed``), then sweep and map while allocating the tasks found
    on the way with CBBA, then service the own tasks once the own coverage knowledge reaches
    ``service_at_known`` (or nothing is left it knows of, or at ``service_after`` s); with no
    task to service it keeps sweeping. In the sweep and service phases the velocity goes
    through ORCA (``agent/avoidance.py``, params ``avoid = false`` to switch it off)."""

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.flock = Flock(agent_id, rng)
        self.alloc = Allocate(agent_id, rng)
        self.phase = "flock"
        self.guard = OrcaMode(agent_id)       # ORCA under the sweep and service phases
        self.alloc.own_filter = self.guard.filter
        self.detour = Detour()                # round obstacles when an approach stalls

    def compromise(self, adversary) -> None:
        super().compromise(adversary)
        self.alloc.compromise(adversary)

    def step(self, v: View) -> Decision:
        p = self.params(v.mission, MissionParams)
        t = v.sensed.get("mission_t", 0.0) if isinstance(v.sensed, dict) else 0.0
        t = t if isinstance(t, (int, float)) else 0.0
        ext = self.map_tick(v)
        # every claim must move from the service phase on (before, only those whose
        # claimants say they are on their way): the wall time the mission clock reaches it
        self.alloc.guard_from(v.now + max(0.0, p.service_after - t))
        self.alloc.cbba_tick(v)
        ext["cbba"] = self.alloc.allocation_ext()
        v = self.alloc.trusted_view(v)
        if t < p.flock_s:
            self.phase = "flock"
            fp = self.flock.params(v.mission, FlockParams)
            d = self.flock.fly(v, dataclasses.replace(fp, speed=p.flock_speed))
            _, cext = self.cover_tick(v)          # keep marking what the sensor sweeps
            self.heading = d.heading
            self.guard.estimate(v)                # keep the own-state filter warm
            self.guard.command = (d.vx, d.vy)
            return self.alloc.disguise(v, Decision(d.vx, d.vy, d.heading, {**ext, **cext}))
        (vx, vy, h), cext = self.cover_tick(v)
        ext.update(cext)
        known = self.grid.fraction()
        if (self.target is None or t >= p.service_after or known >= p.service_at_known):
            speed = self.params(v.mission, AllocateParams).speed
            cmd = self.alloc.drive(v, speed, via=self._via if p.detour else None)
            self.phase = "service" if cmd is not None else "sweep"
            self.alloc.flying, self.alloc.waypoints = cmd is not None, way_of(self.detour)
            if cmd is not None:            # nothing to service (yet): keep sweeping
                vx, vy, h = cmd
                if p.avoid and self.params(v.mission, AllocateParams).keep_right:
                    vx, vy = keep_right(vx, vy, self.params(v.mission, OrcaParams).orca_bias,
                                        v.mission.vmax)
            elif self.target is None:      # nothing to sweep either: out of the way
                park = self.alloc.park(v, speed, free=self._free)
                if park is not None:
                    vx, vy, h = park
                    self.phase = "park"
        else:
            self.phase = "sweep"
        if p.avoid:
            # the sweep and service targets are the preference; ORCA keeps the drones off each
            # other and off what the scan sees (the reactive scan push alone let them graze)
            vx, vy, est = self.guard.guard_velocity(v, vx, vy)
            return self.alloc.disguise(v, Decision(vx, vy, h, ext, est=est))
        return self.alloc.disguise(v, Decision(vx, vy, h, ext))

    def _via(self, v: View, task) -> tuple[float, float]:
        f = self.fusion
        others = standing(v, lambda k: self.alloc.radius_of(v, k)) \
            if self.params(v.mission, AllocateParams).detour_agents else ()
        return self.detour.target(v.now, v.x, v.y, (task.x, task.y), f.fused, f.own.cell,
                                  v.mission.radius, others)

    def _free(self):
        """``free(x, y)``: nothing seen occupied within 0.6 m of (x, y) on the own fused map
        (read once per call of this)."""
        f = self.fusion
        occ, cell, r = f.fused() > OCCUPIED_L, f.own.cell, 0.6
        ny, nx = occ.shape

        def free(x: float, y: float) -> bool:
            i0, i1 = max(0, int((x - r) / cell)), min(nx, int((x + r) / cell) + 1)
            j0, j1 = max(0, int((y - r) / cell)), min(ny, int((y + r) / cell) + 1)
            return not occ[j0:j1, i0:i1].any()
        return free

    def report(self) -> dict:
        return {**super().report(), **self.alloc.report(), "phase": self.phase,
                **self.guard.report(), **self.detour.report()}


COORDINATION_MODES = {"allocate": Allocate, "cover": Cover, "map": MapBuild,
                      "mission": MissionMode}
