"""A world run's draws for a seed, without running the world: the starts of the scenario's
layout and every task (static, lift and arriving), exactly as ``python -m world --seed s``
draws them.

The same calls in the same order as the world: the layout (world/layouts.py) on an arena with
no agent in it yet, the agents' discs added at their starts (each of its class's size), then
``world.model.placement.run_tasks`` on that arena's free ground (the coordination plugin's
placement). The twins (learn/twin.py, learn/dispatch_twin.py) draw every env episode this way,
the evaluation's held-out seeds included.
"""

from __future__ import annotations

import numpy as np

from mesh.params import parse
from mesh.rng import stream
from world.classes import roster_for
from world.config import PhysicsConfig, Scenario
from world.layouts import LAYOUTS
from world.model.placement import TaskSet, run_tasks
from world.params import TaskParams
from world.physics import Arena, Body


class WorldDraws:
    """The draws of scenario ``sc`` for ``n`` agents, per seed (one pymunk arena, reused)."""

    def __init__(self, sc: Scenario, phys: PhysicsConfig | None = None, n: int = 12,
                 roster=None):
        self.sc, self.phys, self.n = sc, phys or PhysicsConfig(), n
        self.roster = roster or roster_for(sc, self.phys, n)
        self.tp = parse(TaskParams, sc.params)
        self.arena = Arena(sc, self.phys)
        # every agent's disc (its class's size) waits far outside the arena: moved onto its
        # start for the task placement, back out for the next layout (cheaper than adding)
        for i in range(n):
            self.arena.add_agent(i, self._away(i), None if not self.roster.declared
                                 else self._body(i))

    @staticmethod
    def _away(i: int) -> tuple[float, float]:
        return (-1.0e4 - 10.0 * i, -1.0e4)

    def _body(self, i: int) -> Body:
        c = self.roster.of(i)
        return Body(radius=c.radius, mass=c.mass, speed_max=c.max_speed, accel_max=c.accel)

    def _move(self, i: int, p) -> None:
        b = self.arena.bodies[i]
        b.position = p
        self.arena.space.reindex_shapes_for_body(b)

    def starts(self, seed: int) -> np.ndarray:
        """(n, 2): the layout's starts (``WorldCore``: its ``spawn`` stream, no agent in the
        arena yet)."""
        starts, _ = LAYOUTS[self.sc.layout](self.sc, self.n, stream(seed, "world", "spawn"),
                                            self.arena)
        return np.asarray(starts, dtype=float).reshape(self.n, 2)

    def draw(self, seed: int) -> tuple[np.ndarray, TaskSet]:
        """(starts (n, 2), the run's TaskSet) for ``seed``."""
        starts = self.starts(seed)
        spawn = tuple(tuple(float(v) for v in p) for p in starts)
        for i, p in enumerate(spawn):
            self._move(i, p)
        try:
            tasks = run_tasks(self.tp, self.n, spawn, self.arena.free_at, seed, self.sc.arena,
                              self.sc.duration)
        finally:
            for i in range(self.n):
                self._move(i, self._away(i))
        return starts, tasks
