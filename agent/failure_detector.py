"""Which neighbours are gone: silence where physics says they must be heard.

Why: agents do not see liveliness, and a neighbour that goes quiet is usually only out of
range, so silence alone proves nothing (in the 20 x 20 m mission some agent has no news of
another for 20-40 s in every run). But a neighbour last heard at ``p`` at ``t0`` can be at
most ``v (t - t0)`` from ``p`` (``v``: its class's top speed), so while ``|own - p| + v (t -
t0)`` stays inside its radio range less a margin, it is within earshot for certain; with a
per-packet loss of a few per cent, ``silence_s`` of nothing from it while that holds means
it is gone (crashed, hung, or cut off by a radio fault). A neighbour that may have flown out
of earshot is not suspected (the CBBA lease covers it, much later). Silence counts only over
the receiver's own ticks: after a stall of its own loop (late packets are dropped on the
floor) every count starts again.

Pure: positions and times in, the ids newly suspected out. The shell declares them gone
in CBBA (``agent/cbba.py: declare_gone``), which spreads and refutes the declaration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class DetectorParams:
    silence_s: float = 1.5      # s without a packet while it must be within earshot
    margin_m: float = 1.0       # m inside the sender's range that counts as within earshot
    stall_s: float = 0.25       # s: a gap this long between own ticks restarts every count


@dataclass
class _Seen:
    t: float                    # last packet heard from it (receiver's clock)
    x: float                    # where it said it was then
    y: float
    quiet_from: float           # silence counted from here (own stalls restart it)
    escaped: bool = False       # it may have left earshot since: no verdict
    suspected: bool = False


@dataclass
class SilenceDetector:
    """One receiver's watch over the neighbours it hears directly. ``range_of(k)`` and
    ``speed_of(k)``: the sender's radio range and top speed (its class's, or the team's)."""
    me: int
    range_of: object
    speed_of: object
    params: DetectorParams = field(default_factory=DetectorParams)
    seen: dict[int, _Seen] = field(default_factory=dict)
    last_tick: float | None = None
    suspects: int = 0           # verdicts given (a count for reports)

    def heard(self, k: int, x: float, y: float, t: float) -> None:
        """A packet from ``k`` itself, saying it is at (x, y), heard at ``t``."""
        if k == self.me or not (math.isfinite(x) and math.isfinite(y)):
            return
        s = self.seen.get(k)
        if s is None:
            self.seen[k] = _Seen(t, x, y, t)
        else:
            s.t, s.x, s.y, s.quiet_from, s.escaped, s.suspected = t, x, y, t, False, False

    def tick(self, now: float, x: float, y: float) -> list[int]:
        """The neighbours that are now certainly gone (each reported once per silence)."""
        p = self.params
        stalled = self.last_tick is not None and now - self.last_tick > p.stall_s
        self.last_tick = now
        out = []
        for k, s in self.seen.items():
            if s.escaped or s.suspected:
                continue
            if stalled:
                s.quiet_from = now
            reach = math.hypot(x - s.x, y - s.y) + self.speed_of(k) * max(0.0, now - s.t)
            if reach > self.range_of(k) - p.margin_m:
                s.escaped = True
                continue
            if now - s.quiet_from >= p.silence_s:
                s.suspected = True
                self.suspects += 1
                out.append(k)
        return out
