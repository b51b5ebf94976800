"""Who is stuck at the end of a run, and how fast lost work was taken over: judged from truth
and from what crossed the radio, never from what agents say of themselves.

Why: a deadlock does not crash anything; it shows as an agent that still has somewhere to
be (an open claim, a goal) and has not got any closer for a long while. And a crashed
claimant's tasks are only saved if somebody else claims them: the time from the crash to
that claim is the re-auction latency (failure detection plus the consensus rounds).
Both live in ``mesh`` because the world scores them live and a recording can be re-scored
with the same code.
"""

from __future__ import annotations

import collections
import math

import numpy as np

STUCK_WINDOW_S = 20.0     # s without progress that makes an agent with a target stuck
STUCK_PROGRESS_M = 0.5    # m closer to its target within the window that counts as progress
SAMPLE_EVERY_S = 1.0      # s between kept truth positions


class StuckWatch:
    """Truth positions of every agent, one per ``SAMPLE_EVERY_S``, the last
    ``STUCK_WINDOW_S`` of them (plus one)."""

    def __init__(self, window_s: float = STUCK_WINDOW_S):
        self.window_s = window_s
        keep = int(math.ceil(window_s / SAMPLE_EVERY_S)) + 2
        self.hist: dict[int, collections.deque] = collections.defaultdict(
            lambda: collections.deque(maxlen=keep))
        self.last = -math.inf

    def sample(self, ids, pos, t: float) -> None:
        if t - self.last < SAMPLE_EVERY_S - 1e-9:
            return
        self.last = t
        for k, i in enumerate(ids):
            self.hist[int(i)].append((t, float(pos[k][0]), float(pos[k][1])))

    def stuck(self, targets: dict, end: float, tol: float) -> list[int]:
        """Agents (of ``targets``: id -> (x, y) where it still has to get) that are more
        than ``tol`` from their target and got less than ``STUCK_PROGRESS_M`` closer to it
        over the last ``window_s`` (an agent seen for less than the window is not judged)."""
        out = []
        for i, (gx, gy) in sorted(targets.items()):
            h = self.hist.get(i)
            if not h or end - h[0][0] < self.window_s - SAMPLE_EVERY_S:
                continue
            t_from = end - self.window_s
            old = next((p for p in h if p[0] >= t_from - 1e-9), h[0])
            now = h[-1]
            d_now = math.hypot(gx - now[1], gy - now[2])
            d_old = math.hypot(gx - old[1], gy - old[2])
            if d_now > tol and d_old - d_now < STUCK_PROGRESS_M:
                out.append(i)
        return out


def percentiles(xs) -> dict:
    """p50, p99 and max of ``xs`` (None each when empty), with the count."""
    if not len(xs):
        return {"n": 0, "p50": None, "p99": None, "max": None}
    a = np.asarray(xs, dtype=float)
    return {"n": int(a.size), "p50": round(float(np.percentile(a, 50)), 3),
            "p99": round(float(np.percentile(a, 99)), 3), "max": round(float(a.max()), 3)}


class Reauction:
    """Tasks a crashed (or hung) claimant held undone, and when another agent first claimed
    each of them on the radio after the fault (from the broadcast paths, in the order they
    crossed the bus)."""

    def __init__(self):
        self.orphans: dict[int, tuple[int, float]] = {}   # task -> (dead claimant, fault t)
        self.latency: dict[int, float] = {}               # task -> s from fault to new claim
        self.pending: list[tuple[int, float]] = []        # (agent, fault t) not yet resolved

    def fault(self, agent: int, t: float) -> None:
        self.pending.append((agent, t))

    def resolve(self, claims: dict, serviced) -> None:
        """Fix what each pending victim held: its last broadcast path less what is serviced."""
        for agent, t in self.pending:
            for j in claims.get(agent, []):
                if j not in serviced and j not in self.orphans:
                    self.orphans[j] = (agent, t)
        self.pending = []

    def claimed(self, agent: int, path, t: float) -> None:
        """A broadcast path of ``agent`` at run time ``t``."""
        for j in path:
            o = self.orphans.get(j)
            if o is not None and j not in self.latency and o[0] != agent and t >= o[1]:
                self.latency[j] = round(t - o[1], 3)

    def summary(self) -> dict:
        lat = sorted(self.latency.values())
        return {"orphaned": len(self.orphans), "reauctioned": len(self.latency),
                "reauction_latency_s": {**percentiles(lat), "values": lat}}
