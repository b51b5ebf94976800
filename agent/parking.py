"""Where an agent with nothing left to do waits: out of the way.

Why: an agent that has serviced its tasks and holds still where it finished sits on a task
area or a depot, in the way of those still working there; ORCA is local, so a few of them
parked side by side (1 m apart, a 0.3 m gap between 0.35 m bodies) wall an approach off
for good (the 24-agent heterogeneous team lost a lift that way). So an idle agent flies to
a parking spot: the nearest point of its own map's free space (nothing seen occupied near
it, inside the arena) that is at least ``clear_m`` from every task it knows to be open and
from the straight way of every neighbour it hears to that neighbour's next task, at least
``done_m`` from every task it knows to be done (a drone waiting on a done task's spot is, to
the judge, a second servicer of it), and at least ``spacing_m`` from every neighbour.
Candidates lie on rings round the agent, the ring turned by the agent's id, so two idle
neighbours do not pick the same point. Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ParkParams:
    clear_m: float = 2.0        # m from open tasks and from the others' ways to their tasks
    done_m: float = 1.0         # m from tasks known done (the judge's 0.3 m, a body and more)
    spacing_m: float = 1.2      # m from every neighbour heard
    wall_m: float = 0.6         # m from the arena's edges
    ring_m: float = 0.75        # m between candidate rings
    rings: int = 24             # how far out it looks (rings x ring_m)
    per_ring: int = 16          # candidates on the first ring (more further out)


def _seg_dist(px, py, ax, ay, bx, by) -> float:
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 <= 1e-12 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / L2))
    return math.hypot(px - (ax + t * dx), py - (ay + t * dy))


def park_spot(me: int, pos, arena, open_tasks, others=(), ways=(), free=None,
              params: ParkParams = ParkParams(), done_tasks=()):
    """The parking spot for agent ``me`` at ``pos``: ``open_tasks`` and ``done_tasks``
    [(x, y)] the tasks it knows open and done, ``others`` [(x, y)] the neighbours heard,
    ``ways`` [((x0, y0), (x1, y1))] their straight ways to their next tasks, ``free(x, y) ->
    bool`` the own map (None: all free). The own position when it already qualifies; None
    when nothing within reach does."""
    p = params
    w, h = arena
    turn = (me * 0.6180339887) % 1.0          # golden-ratio turn per id: spread the picks

    def ok(x, y):
        if not (p.wall_m <= x <= w - p.wall_m and p.wall_m <= y <= h - p.wall_m):
            return False
        if any(math.hypot(x - tx, y - ty) < p.clear_m for tx, ty in open_tasks):
            return False
        if any(math.hypot(x - tx, y - ty) < p.done_m for tx, ty in done_tasks):
            return False
        if any(math.hypot(x - ox, y - oy) < p.spacing_m for ox, oy in others):
            return False
        if any(_seg_dist(x, y, a[0], a[1], b[0], b[1]) < p.clear_m for a, b in ways):
            return False
        return free is None or free(x, y)

    if ok(*pos):
        return (float(pos[0]), float(pos[1]))
    for ring in range(1, p.rings + 1):
        r = ring * p.ring_m
        n = p.per_ring * max(1, int(math.ceil(ring / 2)))
        for k in range(n):
            a = 2 * math.pi * (k + turn) / n
            x, y = pos[0] + r * math.cos(a), pos[1] + r * math.sin(a)
            if ok(x, y):
                return (x, y)
    return None
