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

from agent.cbba import LOCKED, NONE, CbbaMsg, CbbaState, encode_msg, make_msg
from agent.fusion import HEADER, L_CLAMP, Q, MapFusion

ALLOCATION = ("grab", "flip", "forge")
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

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown adversary strategy {self.strategy!r}; known: {STRATEGIES}")
        if self.bid not in BIDS:
            raise ValueError(f"unknown adversary bid {self.bid!r}; known: {BIDS}")

    @property
    def services(self) -> bool:
        """Does this agent service the tasks it is given? Allocation liars never do."""
        return self.strategy not in ALLOCATION

    def _bid(self, st: CbbaState, pos, task) -> float:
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
        return CbbaMsg(self.agent_id, y, z, s, honest.tasks, mine)

    def cbba_ext(self, st: CbbaState, pos, now: float) -> dict:
        """``Heartbeat.ext["cbba"]`` as the honest shell would encode it, with the lie in it."""
        m = self.cbba_msg(st, pos, now)
        return encode_msg(m, m.path, ())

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
