"""Adversaries against allocation and maps, for chaos runs: what a compromised agent says.

Why: W-MSR (``agent/resilient.py``) protects headings, but CBBA's bids, claims and timestamps
and the map tiles were trusted as sent: one liar could own the whole allocation or paint the
shared map. These are the attacks the claim checks (``agent/claim_guard.py``) and the robust
map fusion (``agent/robust_fusion.py``) must survive. The threat model is that of
``agent/byzantine.py``: a compromised agent keeps its own identity (the router's ACL lets it
speak only as itself) and lies only about itself: its own bids, claims and information time,
its own map layer. What it relays of others goes out as it heard it. Each strategy turns the
payload the honest code would send (``Heartbeat.ext["cbba"]`` / ``["map"]``) into the lie; it
is a pure, seeded function of the agent's local state, time passed in.

Allocation liars (they never service a task):

- ``grab``: claims every task it knows, every round;
- ``flip``: claims every task on one round and none on the next, for ever: each flip makes
  the honest agents drop and rebuild their bundles, so they never settle and never move;
- ``forge``: claims like ``grab`` and stamps its own information time ``skew_s`` in the
  future, so no honest news about it (a release of its claims) ever counts as newer.
- ``squat``: claims the ``capacity`` tasks it bids best on (its nearest), no more, and holds
  them without flying: every message it sends could be an honest agent's (an honest bundle
  never holds more than ``capacity`` undone claims, which the claim checks test), so only
  its lack of motion gives it away;
- ``ghost``: claims like ``squat`` and lies about where it is to fake progress: the position
  in its heartbeats flies from where it really is to its first claimed task at its cruise
  speed, dwells there, and flies on to the next (it says it is on its way, and its bids
  are the best physics allows from the false position), while the drone itself stays where
  it is; what catches it is the receivers' own scans and the radio's reach
  (``agent/position_check.py``).

Their bid (``bid``): ``max`` = unbeatable by any honest bid (above the reward, below the lock
of a serviced task); ``plausible`` = the best bid an agent at its own position flying its
class's top speed could make (what a physics check lets through); ``lock`` = "I have already
serviced it" (the lock a real service puts on a task).

Map liar:

- ``invert``: its own tiles go out with free cells as occupied and occupied cells as free,
  at full confidence (the clamp); relayed tiles of other sources are passed on unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.cbba import LOCKED, NONE, CbbaMsg, CbbaState, encode_msg, make_msg, with_way
from agent.fusion import HEADER, L_CLAMP, Q, MapFusion

ALLOCATION = ("grab", "flip", "forge", "squat", "ghost")
MAPPING = ("invert",)
STRATEGIES = ALLOCATION + MAPPING
BIDS = ("max", "plausible", "lock")
UNBEATABLE = 1e5          # above any honest bid (<= the reward), below LOCKED
FULL = int(round(L_CLAMP / Q))     # int8 wire value of a fully confident cell


def top_bid(reward: float, discount: float, speed: float, pos, task) -> float:
    """The largest bid an agent at ``pos`` with top speed ``speed`` can honestly make on
    ``task``: the reward discounted by the straight-line flight time (every CBBA bid, warped
    and marginal, is at most this)."""
    d = math.hypot(task.x - pos[0], task.y - pos[1])
    return reward * discount ** (d / max(speed, 1e-9))


@dataclass
class Adversary:
    """One compromised agent's strategy; its small state is the round counter (``flip``)."""
    strategy: str
    seed: int = 0
    agent_id: int = 0
    bid: str = "max"
    skew_s: float = 1000.0        # s, forge: how far ahead its own information time is put
    rounds: int = 0
    fake: tuple | None = None     # ghost: the position it says it is at, and when
    fake_t: float | None = None
    goal: int | None = None       # ghost: the task its false position flies to
    dwell_until: float | None = None
    visited: tuple = ()

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown adversary strategy {self.strategy!r}; known: {STRATEGIES}")
        if self.bid not in BIDS:
            raise ValueError(f"unknown adversary bid {self.bid!r}; known: {BIDS}")

    @property
    def services(self) -> bool:
        """Does this agent service the tasks it is given? Allocation liars never do."""
        return self.strategy not in ALLOCATION

    @property
    def within_bundle(self) -> bool:
        """Does it pass every check a single message can face: no more claims than an honest
        bundle holds, each with the best bid physics allows?"""
        return self.strategy in ("squat", "ghost")

    @property
    def fakes_position(self) -> bool:
        return self.strategy == "ghost"

    def pose(self, st: CbbaState, pos, now: float) -> tuple[float, float, float, float]:
        """Ghost: the (x, y, vx, vy) its heartbeat says: a false position flying to the
        claimed tasks in turn (nearest first) at the cruise speed, dwelling on each for its
        service time. Any other strategy: where it is."""
        if not self.fakes_position:
            return pos[0], pos[1], 0.0, 0.0
        if self.fake is None:
            self.fake, self.fake_t = (float(pos[0]), float(pos[1])), now
        dt, self.fake_t = max(0.0, now - self.fake_t), now
        x, y = self.fake
        todo = [j for j in st.tasks if j not in self.visited
                and not (st.y.get(j, 0.0) >= LOCKED and st.z.get(j, NONE) != self.agent_id)]
        if not todo:
            return x, y, 0.0, 0.0
        if self.goal not in todo:
            self.goal = min(todo, key=lambda j: (math.hypot(st.tasks[j].x - x,
                                                             st.tasks[j].y - y), j))
            self.dwell_until = None
        t = st.tasks[self.goal]
        d = math.hypot(t.x - x, t.y - y)
        v = st.params.speed
        if d <= 0.05:
            if self.dwell_until is None:
                self.dwell_until = now + t.service + 0.3
            elif now >= self.dwell_until:
                self.visited += (self.goal,)
                self.goal = None
            return x, y, 0.0, 0.0
        step = min(d, v * dt)
        ux, uy = (t.x - x) / d, (t.y - y) / d
        self.fake = (x + ux * step, y + uy * step)
        return self.fake[0], self.fake[1], ux * v, uy * v

    def _bid(self, st: CbbaState, pos, task) -> float:
        if self.within_bundle:
            p = st.params               # it must pass every check: the best bid physics allows
            return top_bid(p.reward, p.discount, p.speed, pos, task)
        if self.bid == "lock":
            return LOCKED
        if self.bid == "plausible":
            p = st.params
            return top_bid(p.reward, p.discount, p.speed, pos, task)
        return UNBEATABLE

    def cbba_msg(self, st: CbbaState, pos, now: float) -> CbbaMsg:
        """The CBBA message it broadcasts this round, from its own (honestly kept) state."""
        honest = make_msg(st)
        if self.strategy not in ALLOCATION:
            return honest
        if self.fakes_position and self.fake is not None:
            pos = self.fake               # it bids from where it says it is
        self.rounds += 1
        claim = self.strategy != "flip" or self.rounds % 2 == 1
        y, z, s = dict(honest.y), dict(honest.z), dict(honest.s)
        mine = []
        for j, task in st.tasks.items():
            if claim:
                if st.y.get(j, 0.0) >= LOCKED and st.z.get(j, NONE) != self.agent_id:
                    continue          # serviced by someone: nothing left to steal
                y[j], z[j] = self._bid(st, pos, task), self.agent_id
                mine.append(j)
            elif z.get(j) == self.agent_id:
                y[j], z[j] = 0.0, NONE
        s[self.agent_id] = now + self.skew_s if self.strategy == "forge" else now
        mine.sort(key=lambda j: (math.hypot(st.tasks[j].x - pos[0], st.tasks[j].y - pos[1]), j))
        if self.fakes_position and self.goal in mine:      # its path leads where it "flies"
            mine.remove(self.goal)
            mine.insert(0, self.goal)
        if self.within_bundle:          # a bundle no longer than an honest one
            for j in mine[st.params.capacity:]:
                y[j], z[j] = honest.y.get(j, 0.0), honest.z.get(j, NONE)
                if z[j] == self.agent_id:
                    y[j], z[j] = 0.0, NONE
            mine = mine[:st.params.capacity]
        return CbbaMsg(self.agent_id, y, z, s, honest.tasks, mine,
                       flying=True if self.fakes_position else None)

    def cbba_ext(self, st: CbbaState, pos, now: float) -> dict:
        """``Heartbeat.ext["cbba"]`` as the honest shell would encode it, with the lie in it."""
        m = self.cbba_msg(st, pos, now)
        d = encode_msg(m, m.path, ())
        return with_way(d, True) if m.flying else d

    def map_payload(self, fusion: MapFusion, now: float) -> bytes:
        """``Heartbeat.ext["map"]``: the honest records of this broadcast, own tiles inverted."""
        out = fusion.outgoing(now)
        if self.strategy != "invert" or not out:
            return out
        records, _ = fusion.records(out)
        return b"".join(HEADER.pack(src, t, ver) + (invert_tile(data) if src == self.agent_id
                                                     else data)
                        for src, t, ver, data in records)


def invert_tile(data: bytes) -> bytes:
    """Free cells as occupied, occupied as free, every observed cell at full confidence."""
    v = np.frombuffer(data, dtype=np.int8)
    return (-np.sign(v) * FULL).astype(np.int8).tobytes()
