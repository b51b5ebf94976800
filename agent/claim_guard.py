"""Checks a CBBA claim must pass before a receiver believes it: claims earned by motion, and
bids within physics.

Why: CBBA's receive table (Choi, Brunet & How 2009) trusts every bid, winner and timestamp it
hears, so one liar that outbids everything, flips its bids or claims it already serviced
every task owns or stalls the whole allocation (``agent/adversary.py``). Three switchable
mechanisms sit between the radio and ``cbba.step``, each a filter on what the agent heard:

- ``progress`` (a watchdog in the sense of Marti et al., MobiCom 2000, "Mitigating routing
  misbehavior in mobile ad hoc networks": neighbours watch that a node does what it claims
  and stop trusting one that does not): once a claimant heard first-hand is due to fly (it
  says it is on its way, ``CbbaMsg.flying``, or the service phase has begun for everyone,
  ``active_from``) and has held the same claims for ``settle_s``, it must get
  ``min_progress_m`` closer to the task it claims (the first of its stated path it still
  claims) within ``bound_s`` plus that task's service time, measured along the waypoints it
  states (``CbbaMsg.wp``: its detour round an obstacle or a parked drone; a stated way
  longer than ``detour_ratio`` times the straight line counts as the straight line), and
  closer in a straight line within ``3 bound_s``; the reference distance starts afresh when
  it becomes due and when it states a new way (the clock does not). A switch of target
  while the old one is still claimed counts only towards a nearer task (a task put in
  front on the way); a claimant touring its claims without servicing any keeps being
  measured against the first. And the target must be serviced by a deadline set when it
  becomes the target: ``pace`` x its stated way at top speed, plus the service time and
  ``bound_s`` (``overdue``). Putting a nearer task first or letting a claim go does not
  move it; a service, or the loss of the target to a better bid, starts a new flight (a
  liar sweeping past task after task, claiming the nearest, always gets closer to what it
  claims). Otherwise the receiver releases its claims and ignores it for ``ban_s``
  (doubled at every repeat). Claims of an agent that nobody has newer
  information about than ``lease_s`` lapse (a crashed one never gives its claims back;
  CBBA's own lease and the failure detector, agent/cbba.py, do this for every shell). The
  honest shell must settle on its own bundle (``CbbaParams.settle_on_bundle``): a liar whose
  claims lose can keep the winner table changing for ever, and an honest agent that waits
  for a still table never flies.
- ``damping`` (route flap damping, RFC 2439): a message in which a claimant flaps its claims
  adds 1 to a penalty that halves every ``half_life_s``; at ``suppress`` it is released and
  ignored as above. An honest agent loses a claim only to a better bid that was not there
  when it claimed, and takes a task from a better bid only once that bidder let it go; a
  claim given up otherwise, or taken under a bid that its holder (heard first-hand, or the
  receiver itself) has held unbroken, is a flap; judged on the head of its path only (now,
  and as of its last message: an honest bundle's later slots churn with every liar's claim
  its owner hears, and each receiver hears a different subset of them). A bidder that
  flips its claims to stall convergence never holds them still long enough for the
  watchdog and is caught here.
- ``plausible`` (physical plausibility checks, as vehicular networks check beacons, e.g.
  Leinmueller et al. 2006, "Position verification approaches for vehicular ad hoc networks"):
  no bid better than the claimant could make flying its class's top speed from the nearest
  it has been to the task, ``y <= R * lambda ** (max(0, d - slack) / v_top)`` with ``d``
  over its heard track (any bid, relayed ones too, at most ``R``); a "serviced" lock only
  where its heard track leaves room for it to have stayed at the task for the service time;
  no claim on a task its class cannot do; no more undone claims of its own in one message
  than the bundle holds (``CbbaParams.capacity``: an honest bundle never does, so a sender
  that claims more is caught at once, ``over_capacity``); no information time from the
  future (Lamport's clock condition: nothing is received before it was sent), clamped to
  ``now + skew_s``. A sender whose own claims fail is caught lying about itself and
  ignored as above. Heard
  positions are checked by the shell against what the receiver can tell itself
  (``agent/position_check.py``: a packet heard first-hand comes from within the sender's
  radio range; a ray of the own scan that passed freely through where the sender says it
  is saw nobody there); ``lie_n`` contradictions within ``lie_window_s`` (``position_lie``)
  catch it for good: its track is dropped and it is never heard again as a claimant.

An entry that fails is replaced by the receiver's own view of that task, which the receive
table leaves as it is; an ignored sender's message keeps only its direct-contact time, so a
release spreads through the swarm as newer news about the claimant. With any mechanism on, a
neighbour whose information about a winner is exactly as new as ours and says the task is
free or a third agent's releases it (CBBA would keep it: a second liar relaying the first
one's claims to agents that cannot watch it would hold them against every release), unless
the receiver hears that winner itself (``hear_s``); a "serviced" lock is never released so. A
banned winner's lock still stands where the receiver's track of it allows the service
(``_lock_stands``). With every switch off ``check`` returns the messages as they are
(today's CBBA).

Positions come from ``observe`` (what the claimant reports in its heartbeats, or what the
receiver senses of it), after the shell's cross-check (``position_lie`` for one that failed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from agent.cbba import (EPS, LOCKED, NONE, AgentClass, CbbaMsg, CbbaParams, CbbaState, can_do,
                        outbids)


@dataclass(frozen=True)
class GuardParams:
    progress: bool = False
    damping: bool = False
    plausible: bool = False
    settle_s: float = 1.0         # s an honest agent holds still claims before it flies
    bound_s: float = 8.0          # s of flying time without progress before a release
    hear_s: float = 2.0           # s: a claimant heard first-hand this recently is ours to judge
    pace: float = 3.0             # x the way at top speed: the flight time a target allows
    min_progress_m: float = 0.5   # m closer to the claimed task that counts as progress
    gap_s: float = 1.0            # s at most counted between two heard messages
    ban_s: float = 30.0           # s a released claimant's claims are ignored (doubling)
    lease_s: float = 10.0         # s without newer information after which claims lapse
    active_from: float = -math.inf   # every claim needs motion from this time (service phase)
    detour_ratio: float = 3.0     # a stated way longer than this x the straight line: ignored
    lie_n: int = 2                # radio contradictions of a heard position that catch ...
    lie_window_s: float = 5.0     # ... within this window
    scan_n: int = 3               # scan misses with no hit between them that catch it
    half_life_s: float = 4.0      # damping: the flap penalty halves in this time
    # damping: penalty at which a claimant is released. Honest CBBA churn over a contended
    # task reached 6.36 (hardened mission, seeds 1-5, no ban); a flipper that flaps every
    # 0.6 s or faster passes 10 (a slower one is not caught: the price of no false bans)
    suppress: float = 10.0
    excuse_s: float = 1.0         # damping: no flap against a holder this long without progress
    slack_m: float = 0.5          # m of position noise and lag a bid bound allows
    reach_m: float = 0.5          # m: how near a task a claimant must have been to lock it
    skew_s: float = 0.25          # s an information time may lie ahead of the receiver's
    t_start: float = 0.0          # mission start: no task was serviced before it
    track_every_s: float = 0.5    # s between kept track points of a claimant
    track_len: int = 600          # track points kept per claimant

    @property
    def on(self) -> bool:
        return self.progress or self.damping or self.plausible


@dataclass
class Watch:
    """A claimant's record as one receiver sees it from its own messages."""
    claims: dict = field(default_factory=dict)   # its undone claims (task: bid), last message
    held: dict = field(default_factory=dict)     # task: time since it claims it unbroken
    table: dict = field(default_factory=dict)    # its (winner, bid) per task, last message
    since: float = 0.0                    # its claim set unchanged since
    last_t: float | None = None           # time of its last message
    target: int | None = None
    ref_d: float = math.inf               # along its stated way
    ref_line: float = math.inf            # in a straight line
    way: tuple = ()                       # the way it stated last
    head: int | None = None               # the first of its path it claimed, last message
    deadline: float = math.inf            # when its target must be serviced by (see _watch)
    clock: float = 0.0                    # flying time without progress along its way
    long_clock: float = 0.0               # flying time without straight-line progress
    penalty: float = 0.0                  # damping, as of penalty_t
    penalty_t: float = 0.0


@dataclass
class ClaimGuard:
    """One receiver's checks. ``classes`` maps agent ids to their class (the team roster,
    public); ids it lacks have ``default_class``."""
    me: int
    params: GuardParams = field(default_factory=GuardParams)
    cbba: CbbaParams = field(default_factory=CbbaParams)
    classes: dict[int, AgentClass] = field(default_factory=dict)
    default_class: AgentClass = field(default_factory=AgentClass)
    last: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    track: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)
    track_n: dict[int, int] = field(default_factory=dict)      # points ever added per agent
    near: dict[tuple[int, int], tuple[int, float]] = field(default_factory=dict)
    watch: dict[int, Watch] = field(default_factory=dict)
    ban_until: dict[int, float] = field(default_factory=dict)
    strikes: dict[int, int] = field(default_factory=dict)
    own_held: dict[int, float] = field(default_factory=dict)   # own claims: held since
    reached: set[tuple[int, int]] = field(default_factory=set)
    banned_n: dict[int, int] = field(default_factory=dict)    # bans given per claimant
    lies: dict[int, list[float]] = field(default_factory=dict)   # radio contradictions
    misses: dict[int, list[float]] = field(default_factory=dict)  # scan misses
    scan_hits: dict[int, float] = field(default_factory=dict)     # last scan hit
    liars: set[int] = field(default_factory=set)    # caught lying about their position
    counts: dict[str, int] = field(default_factory=lambda: {
        "bans": 0, "damped": 0, "caught": 0, "released": 0, "lapsed": 0, "implausible_bid": 0,
        "implausible_lock": 0, "capability": 0, "future_stamp": 0, "position_lie": 0,
        "over_capacity": 0, "overdue": 0})

    def cls(self, k: int) -> AgentClass:
        return self.classes.get(k, self.default_class)

    # -- what the receiver knows of the claimant's motion ------------------------------------
    def observe(self, k: int, x: float, y: float, t: float) -> None:
        """A position of agent ``k`` at time ``t`` (its heartbeat, or what we sense of it)."""
        if k == self.me or k in self.liars or not (math.isfinite(x) and math.isfinite(y)):
            return
        self.last[k] = (t, x, y)
        tr = self.track.setdefault(k, [])
        if not tr or t - tr[-1][0] >= self.params.track_every_s:
            tr.append((t, x, y))
            self.track_n[k] = self.track_n.get(k, 0) + 1
            if len(tr) > self.params.track_len:
                del tr[0]

    def banned(self, k: int, now: float) -> bool:
        return self.ban_until.get(k, -math.inf) > now

    def position_lie(self, k: int, now: float, scan: bool | None = None) -> bool:
        """The shell's cross-check of ``k``'s heard position: ``scan`` None = the radio's
        reach contradicts it (``lie_n`` within ``lie_window_s`` catch it), True = a ray of
        the own scan ran freely through it, False = a ray hit it there (``scan_n`` misses
        with no hit within ``2 lie_window_s`` catch it). Caught, it is banned for good and
        its track dropped. True when this call caught it."""
        p = self.params
        if k == self.me or k in self.liars:
            return False
        if scan is False:
            self.scan_hits[k] = now
            return False
        self.counts["position_lie"] += 1
        if scan is None:
            ts = [t for t in self.lies.get(k, []) if now - t <= p.lie_window_s] + [now]
            self.lies[k] = ts
            caught = len(ts) >= p.lie_n
        else:
            hit = self.scan_hits.get(k, -math.inf)
            ts = [t for t in self.misses.get(k, []) if now - t <= 2 * p.lie_window_s
                  and t > hit] + [now]
            self.misses[k] = ts
            caught = len(ts) >= p.scan_n
        if not caught:
            return False
        self.liars.add(k)
        self.track.pop(k, None)
        self.last.pop(k, None)
        w = self.watch.get(k)
        self._ban(k, now, list(w.claims) if w else [], "caught")
        self.ban_until[k] = math.inf
        return True

    def _could_have_serviced(self, k: int, task, now: float, strict: bool) -> bool:
        """Could ``k`` have stayed within ``reach_m`` of ``task`` for its service time, given
        its heard track and top speed? A kept track point near the task, or a stretch
        without one long enough to fly there, service it and come back. Before the track
        starts only a relay can vouch: a lock ``k`` itself tells us needs the evidence in our
        track (else a liar first met late could lock anything); unknown track: yes."""
        key = (k, task.id)
        if k in self.liars:
            return False
        if key in self.reached:
            return True
        tr = self.track.get(k)
        if not tr:
            return True
        v, r = self.cls(k).speed, self.params.reach_m
        tr = tr + [self.last[k]]
        dist = [math.hypot(task.x - x, task.y - y) for _, x, y in tr]

        def away(dt):           # metres it can fly in dt besides the service
            return v * max(0.0, dt - task.service)

        before = 0.0 if strict else away(tr[0][0] - self.params.t_start)
        ok = (min(dist) <= r or dist[0] <= before + r
              or dist[-1] <= away(now - tr[-1][0]) + r
              or any(dist[n] + dist[n + 1] <= away(tr[n + 1][0] - tr[n][0]) + 2 * r
                     for n in range(len(tr) - 1)))
        if ok:
            self.reached.add(key)
        return ok

    def _closest(self, k: int, task, now: float) -> float:
        """The nearest ``k`` can have been to ``task`` when it made its bid: over its heard
        track (a bid is kept while the path changes, so an honest agent may fly away from a
        task it bid on), between two heard points (out of earshot for ``dt`` it may have
        flown towards the task and back: ``(d_a + d_b - v dt) / 2``), before the track
        began (at top speed since the mission start) and since it was last heard."""
        v = self.cls(k).speed
        tr, n = self.track[k], self.track_n[k]
        done, dmin = self.near.get((k, task.id), (0, math.inf))

        def d(pt):
            return math.hypot(task.x - pt[1], task.y - pt[2])

        def between(a, b):
            return 0.5 * (d(a) + d(b) - v * max(0.0, b[0] - a[0]))

        for m in range(max(0, len(tr) - (n - done)), len(tr)):
            dmin = min(dmin, d(tr[m]))
            if m > 0:
                dmin = min(dmin, between(tr[m - 1], tr[m]))
        self.near[(k, task.id)] = (n, dmin)
        t0 = tr[0][0]
        last = self.last[k]
        return min(dmin, d(tr[0]) - v * max(0.0, t0 - self.params.t_start),
                   between(tr[-1], last) if last[0] > tr[-1][0] else math.inf,
                   d(last) - v * max(0.0, now - last[0]))

    # -- plausibility ------------------------------------------------------------------------
    def plausible(self, st: CbbaState, j: int, winner: int, bid: float, now: float,
                  strict: bool = False) -> bool:
        """Is "``winner`` bids ``bid`` on task ``j``" physically possible? (Counts why not.)
        ``strict``: the winner itself says so, so a lock needs evidence in our own track;
        else what happened before our track starts gets the benefit of the doubt."""
        if winner == NONE or winner == self.me or j not in st.tasks:
            return True
        task, c = st.tasks[j], self.cls(winner)
        if not can_do(c.capabilities, c.payload, task):
            self.counts["capability"] += 1
            return False
        if bid >= LOCKED - EPS:
            held = st.z.get(j) == winner and st.y.get(j, 0.0) >= LOCKED - EPS
            if held or self._could_have_serviced(winner, task, now, strict):
                return True
            self.counts["implausible_lock"] += 1
            return False
        bound = self.cbba.reward
        if winner in self.last:
            d = self._closest(winner, task, now) - self.params.slack_m
            bound *= self.cbba.discount ** (max(0.0, d) / max(c.speed, EPS))
        if bid <= bound + EPS:
            return True
        self.counts["implausible_bid"] += 1
        return False

    # -- progress and damping --------------------------------------------------------------
    def _ban(self, k: int, now: float, claims, why: str) -> None:
        """Release ``k``'s claims and ignore them for ``ban_s``, doubled at every repeat
        (a liar let back in would take the tasks again)."""
        n = self.strikes[k] = self.strikes.get(k, 0) + 1
        self.banned_n[k] = n
        self.ban_until[k] = now + self.params.ban_s * 2 ** (n - 1)
        self.counts[why] += 1
        self.counts["released"] += len(claims)
        self.watch[k] = Watch()

    def _watch(self, st: CbbaState, m: CbbaMsg, now: float) -> None:
        """Update the sender's record from its own message: damping first, then the
        watchdog's flying-time count (kept for damping too); ban on either."""
        p, k = self.params, m.sender
        claims = {j: m.y.get(j, 0.0) for j, w in m.z.items() if w == k and j in st.tasks
                  and m.y.get(j, 0.0) < LOCKED - EPS and st.y.get(j, 0.0) < LOCKED - EPS}
        w = self.watch.setdefault(k, Watch(since=now))
        prev_t, w.last_t = w.last_t, now
        dt = 0.0 if prev_t is None else min(now - prev_t, p.gap_s)
        lost = {j: y for j, y in w.claims.items() if j not in claims}
        if claims.keys() != w.claims.keys():
            w.since = now
        w.claims = claims
        prev_held, w.held = w.held, {j: w.held.get(j, now) for j in claims}
        # damping judges the head of its path (the task it flies to, now and as of its last
        # message): an honest agent's later slots churn with every liar's claim it hears (and
        # each receiver hears another subset of them), while a flipper flips its head too
        head = next((j for j in m.path if j in claims), None)
        heads = {j for j in (head, w.head) if j is not None} if m.path or w.head else None
        w.head = head
        if heads is not None:
            claims_h = {j: y for j, y in claims.items() if j in heads}
            lost_h = {j: y for j, y in lost.items() if j in heads}
        else:
            claims_h, lost_h = claims, lost
        if p.damping and prev_t is not None and self._flapped(m, k, w, claims_h, lost_h,
                                                              prev_t, prev_held):
            w.penalty = w.penalty * 0.5 ** ((now - w.penalty_t) / p.half_life_s) + 1.0
            w.penalty_t = now
            if w.penalty >= p.suppress:
                self._ban(k, now, lost or claims, "damped")
                return
        w.table = {j: (m.z.get(j, NONE), m.y.get(j, 0.0)) for j in m.z}
        due = now >= p.active_from or m.flying is True
        if not (claims and k in self.last and due):
            w.clock, w.long_clock, w.target, w.deadline = 0.0, 0.0, None, math.inf
            return
        _, x, y = self.last[k]

        def line(j):
            return math.hypot(st.tasks[j].x - x, st.tasks[j].y - y)
        target = next((j for j in m.path if j in claims), None)
        if target is None:
            target = min(claims, key=lambda j: (line(j), j))
        if (w.target is not None and target != w.target and w.target in claims
                and line(target) > line(w.target) + p.slack_m):
            target = w.target             # touring its claims: still measured on the first
        d_line = line(target)
        way = tuple(m.wp) if m.path and m.path[0] == target else ()
        d = self._along(st.tasks[target], x, y, way, d_line)
        service = st.tasks[target].service
        due_by = now + p.pace * d / max(self.cls(k).speed, EPS) + service + p.bound_s
        if w.target is None or target == w.target and w.deadline == math.inf:
            w.deadline = due_by
        elif target != w.target:
            old = w.target
            done = max(m.y.get(old, 0.0), st.y.get(old, 0.0)) >= LOCKED - EPS
            z_old = m.z.get(old, NONE)
            beaten = (old in lost and z_old not in (NONE, k)
                      and outbids(m.y.get(old, 0.0), z_old, lost[old], k))
            # a new target after a service or a loss to a better bid: a new flight; else
            # (a nearer task put first, a claim let go for another) the old time still holds
            w.deadline = due_by if done or beaten else min(w.deadline, due_by)
        if p.progress and now > w.deadline:
            self.counts["overdue"] += 1
            self._ban(k, now, claims, "bans")
            return
        if target != w.target:
            w.target, w.ref_d, w.ref_line, w.way = target, d, d_line, way
        else:
            if way != w.way:              # a new way: progress is along it from here
                w.way, w.ref_d = way, d
            if d_line <= w.ref_line - p.min_progress_m:
                w.ref_line, w.long_clock = d_line, 0.0
            if d <= w.ref_d - p.min_progress_m:
                w.ref_d, w.clock = d, 0.0
                return
        if now - w.since >= p.settle_s:       # it has held its claims: it should be flying
            w.clock += dt
            w.long_clock += dt
        if p.progress and (w.clock > p.bound_s + service
                           or w.long_clock > 3 * p.bound_s + service):
            self._ban(k, now, claims, "bans")

    def _along(self, task, x: float, y: float, way: tuple, d_line: float) -> float:
        """The length of the claimant's stated way from (x, y) through its waypoints to the
        task; the straight line when it states none or one longer than ``detour_ratio``
        times it (a way round anything honest is not that long)."""
        if not way:
            return d_line
        d, px, py = 0.0, x, y
        for qx, qy in way:
            d += math.hypot(qx - px, qy - py)
            px, py = qx, qy
        d += math.hypot(task.x - px, task.y - py)
        return d if d <= self.params.detour_ratio * d_line + 2 * self.params.slack_m else d_line

    def _held_since(self, a: int, j: int) -> float:
        """Since when ``a`` (heard first-hand, or we ourselves) has claimed ``j`` unbroken;
        inf if it does not, we cannot tell, or it has been flying ``excuse_s`` without
        progress (the churn a sitting grabber causes makes honest agents retake its tasks)."""
        if a == self.me:
            return self.own_held.get(j, math.inf)
        w = self.watch.get(a)
        if w is None or w.clock >= self.params.excuse_s:
            return math.inf
        return w.held.get(j, math.inf)

    def _flapped(self, m: CbbaMsg, k: int, w: Watch, claims: dict, lost: dict,
                 prev_t: float, prev_held: dict) -> bool:
        """Did this message of ``k`` flap its claims? An honest agent loses a claim only to a
        better bid that was not there when it claimed (dropping the claims it added after
        it), and takes a task from a better bid only once that bidder has let it go. A flap:
        a claim given up with none lost to a better bid; a claim "lost" to a holder we know
        (first-hand, or ourselves) held it unbroken since before the claim was made; a task
        claimed under the better bid its own last message showed while that bidder has held
        it unbroken since before that message."""
        if lost and not all(m.y.get(j, 0.0) >= LOCKED - EPS for j in lost):
            better = [j for j, y in lost.items() if m.z.get(j, NONE) not in (NONE, k)
                      and outbids(m.y.get(j, 0.0), m.z.get(j, NONE), y, k)]
            if not better:
                return True
            if any(self._held_since(m.z[j], j) < prev_held.get(j, -math.inf) for j in better):
                return True
        for j, y in claims.items():
            z0, y0 = w.table.get(j, (NONE, 0.0))
            if z0 not in (NONE, k) and outbids(y0, z0, y, k) and self._held_since(z0, j) < prev_t:
                return True
        return False

    # -- the filter ----------------------------------------------------------------------------
    def check(self, st: CbbaState, msgs: list[CbbaMsg], now: float) -> list[CbbaMsg]:
        """The messages ``cbba.step`` should see this round (call ``observe`` for the
        senders' positions first), and the own table cleaned of claims that no longer pass
        (an ignored winner, a lapsed or implausible claim, a tie that releases)."""
        p = self.params
        if not p.on:
            return msgs
        for m in msgs:
            st.learn(m.tasks)
        self.own_held = {j: self.own_held.get(j, now) for j in st.bundle if j not in st.done}
        for m in msgs:
            k = m.sender
            if self.banned(k, now):
                continue
            # caught lying about itself: only what our track disproves (a lock met late may
            # be true: it is voided below until a relay vouches for it, not punished)
            own = [j for j, w in m.z.items() if w == k]
            if p.plausible and self._over_capacity(m, own):
                self.counts["over_capacity"] += 1
                self._ban(k, now, own, "caught")
            elif p.plausible and not all(self.plausible(st, j, k, m.y.get(j, 0.0), now)
                                         for j in own):
                self._ban(k, now, own, "caught")
            elif p.progress or p.damping:
                self._watch(st, m, now)
        for j, w in list(st.z.items()):
            if w in (NONE, self.me):
                continue
            if p.progress and self._lapsed(st, m=None, w=w, j=j, now=now):
                self.counts["lapsed"] += 1
                st.y[j], st.z[j] = 0.0, NONE
            elif (self.banned(w, now) and not self._lock_stands(st, j, w, st.y.get(j, 0.0), now)
                  or p.plausible and not self.plausible(st, j, w, st.y.get(j, 0.0), now)):
                st.y[j], st.z[j] = 0.0, NONE
        out = [self._sanitize(st, m, now) for m in msgs]
        for m in out:
            self._tie_release(st, m, now)
        return out

    def _lock_stands(self, st: CbbaState, j: int, w: int, bid: float, now: float,
                     strict: bool = False) -> bool:
        """A banned winner's "serviced" lock on ``j`` still counts where it could have
        serviced it: a ban stops trusting its claims, not what it did (an honest agent
        banned in error has often serviced its task, and ignoring that lock sends another
        agent to service it again)."""
        if bid < LOCKED - EPS or w in self.liars or j not in st.tasks:
            return False
        return not self.params.plausible or self.plausible(st, j, w, bid, now, strict)

    def _over_capacity(self, m: CbbaMsg, own: list) -> bool:
        """Does the sender claim more undone tasks of its own than a bundle holds? CBBA's
        bundle is at most ``capacity`` long (with ``open_capacity``, not counting serviced
        tasks; without, serviced ones fill it too), so no honest message does."""
        return sum(1 for j in own if m.y.get(j, 0.0) < LOCKED - EPS) > self.cbba.capacity

    def _tie_release(self, st: CbbaState, m: CbbaMsg, now: float) -> None:
        """A neighbour with information about winner ``w`` exactly as new as ours says a task
        we think ``w`` wins is free or a third agent's: release it to be auctioned again
        (CBBA would leave it, so a liar's claim relayed by a second liar would hold against
        the release by every agent that watches the first). Not where the neighbour bids for
        the task itself, not for a ``w`` we hear ourselves within ``hear_s``, and never for a
        lock: a task serviced is done, and freeing it sends another agent to service it again."""
        for j, w in list(st.z.items()):
            if w in (NONE, self.me, m.sender) or st.y.get(j, 0.0) >= LOCKED - EPS:
                continue
            seen = self.watch.get(w)
            if (seen is not None and seen.last_t is not None
                    and now - seen.last_t <= self.params.hear_s):
                continue      # we hear w ourselves and judge its claims: no one frees them for us
            says = m.z.get(j, NONE)
            # a neighbour that bids for the task itself says nothing about w: CBBA weighs
            # the two bids (a release here let any claim, a liar's too, free the task for
            # everyone: honest agents then took it under w's better bid and were damped)
            if (says != w and says != m.sender
                    and m.s.get(w, -math.inf) == st.s.get(w, -math.inf)):
                st.y[j], st.z[j] = 0.0, NONE

    def _lapsed(self, st: CbbaState, m: CbbaMsg | None, w: int, j: int, now: float) -> bool:
        """A claim by ``w`` (not yet serviced) that nobody has newer information about than
        ``lease_s``: a claimant nobody hears can show no progress (and a crashed one never
        gives its claims back)."""
        bid = st.y.get(j, 0.0) if m is None else m.y.get(j, 0.0)
        newest = max(st.s.get(w, -math.inf), -math.inf if m is None else m.s.get(w, -math.inf))
        return bid < LOCKED - EPS and now - newest > self.params.lease_s

    def _sanitize(self, st: CbbaState, m: CbbaMsg, now: float) -> CbbaMsg:
        p = self.params
        if self.banned(m.sender, now):
            ids = set(m.z) | set(st.z)
            y = {j: st.y.get(j, 0.0) for j in ids}
            z = {j: st.z.get(j, NONE) for j in ids}
            for j, w in m.z.items():      # what it serviced still stands, if it could have
                if w == m.sender and self._lock_stands(st, j, w, m.y.get(j, 0.0), now, True):
                    y[j], z[j] = m.y[j], w
            return CbbaMsg(m.sender, y, z, {}, m.tasks, [])
        y, z, s = dict(m.y), dict(m.z), dict(m.s)
        for j, w in m.z.items():
            if w in (NONE, self.me):
                continue
            banned = self.banned(w, now) and not self._lock_stands(
                st, j, w, m.y.get(j, 0.0), now, w == m.sender)
            bad = banned or (p.progress and self._lapsed(st, m, w, j, now)) or (
                p.plausible and not self.plausible(st, j, w, m.y.get(j, 0.0), now,
                                                   strict=w == m.sender))
            if bad:
                y[j], z[j] = st.y.get(j, 0.0), st.z.get(j, NONE)
        if p.plausible:
            for a, t in m.s.items():
                if t > now + p.skew_s:
                    s[a] = now
                    self.counts["future_stamp"] += 1
        return replace(m, y=y, z=z, s=s)

    def report(self) -> dict:
        p = self.params
        return {"guard": {"progress": p.progress, "damping": p.damping,
                          "plausible": p.plausible, **self.counts,
                          # who was banned how often (the world judges which were honest)
                          "banned": [[k, n] for k, n in sorted(self.banned_n.items())]}}
