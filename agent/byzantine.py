"""Malicious broadcast strategies, for chaos runs: what a compromised agent says.

Why: a compromised agent holds valid credentials, so the network lets it speak, but only as
itself (the router's ACL): it can lie about its own heading and position, nothing else. These
strategies are the lies W-MSR has to survive. Each is a pure, seeded function of the agent's
local view; the agent process is otherwise normal (same id, same keys).

- ``fixed``: a constant heading, set ``offset`` rad away from what its neighbours agree on
  when it first hears them (a stubborn agent: under the plain mean every honest agent ends
  up there);
- ``random``: a fresh uniform heading every tick (noise injection);
- ``drift``: starts at the neighbours' heading and turns ``rate`` rad/s away (slow poisoning);
- ``collude``: every colluder pushes the same absolute heading ``value`` (the faults process
  picks it away from the swarm's current heading and hands it to all of them; without one,
  it is derived from the run seed, so colluders agree without talking);
- ``position``: honest heading, position reported ``offset_m`` metres off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mesh.geometry import circular_mean, wrap
from mesh.rng import stream

STRATEGIES = ("fixed", "random", "drift", "collude", "position")


@dataclass
class Lie:
    heading: float
    x: float
    y: float


@dataclass
class Byzantine:
    """One malicious agent's strategy with its small state (the value chosen at onset)."""
    strategy: str
    seed: int = 0
    agent_id: int = 0
    offset: float = 2.0          # rad, for fixed
    rate: float = 0.3            # rad/s, for drift
    offset_m: float = 8.0        # m, for position
    value: float | None = None   # rad, the shared target of colluders
    t0: float | None = None
    anchor: float | None = None
    rng: np.random.Generator = field(default=None, repr=False)

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown byzantine strategy {self.strategy!r}; known: {STRATEGIES}")
        if self.rng is None:
            self.rng = stream(self.seed, "byzantine", self.agent_id, self.strategy)

    def step(self, now: float, own: float, heard: list[float], x: float, y: float) -> Lie:
        """What to broadcast this tick, given the honest estimate ``own`` and what it heard."""
        if self.t0 is None:
            if not heard and self.strategy in ("fixed", "drift"):
                return Lie(own, x, y)   # nothing heard yet: wait to know what to oppose
            self.t0 = now
            self.anchor = circular_mean(heard, own)   # the neighbours' consensus
        s = self.strategy
        if s == "fixed":
            return Lie(wrap(self.anchor + self.offset), x, y)
        if s == "random":
            return Lie(float(self.rng.uniform(-math.pi, math.pi)), x, y)
        if s == "drift":
            return Lie(wrap(self.anchor + self.rate * (now - self.t0)), x, y)
        if s == "collude":
            return Lie(wrap(self.value) if self.value is not None else collude_value(self.seed),
                       x, y)
        # position: keep the honest heading, move the reported position away
        a = float(stream(self.seed, "byzantine", self.agent_id, "position-dir").uniform(0, 2 * math.pi))
        return Lie(own, x + self.offset_m * math.cos(a), y + self.offset_m * math.sin(a))


def collude_value(seed: int) -> float:
    """The heading every colluder of a run pushes: the same for all, from the run seed."""
    return float(stream(seed, "byzantine", "collude").uniform(-math.pi, math.pi))
