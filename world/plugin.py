"""The one small protocol every part of a world run beside the core simulation implements:
security, recording, the radio broker, chaos control, coordination scoring, the collision
judge, the centralized planner, the baseline's goal.

Plugins are assembled in one place, in one order (world/assemble.py). They never take the
world's locks or mutate the world: they see read-only views, talk to the bus through a
facade whose messages arrive decoded on the main thread, start processes through the
shell, and ask for the run's end with ``ctx.request_stop``. Each owns the summary
sections it returns.

Order of one control period (world/core.py, world/node.py): commands -> faults (who is in
the arena) -> physics (+ ``on_step``) -> truth snapshot -> radio (the broker process
routes against the published truth) -> sensing (+ ``sense``) -> metrics (+ ``on_tick``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable

import numpy as np


@dataclass
class Setup:
    """What a plugin may change before the bus opens: the router's Zenoh config overrides,
    extra flags for every agent the world spawns, and where the run's credentials are (one
    ``<user>.cred`` file per agent and role; None on an open bus)."""
    transport_extra: dict[str, str]
    agent_flags: list[Callable[[int], list[str]]] = field(default_factory=list)
    credentials_dir: Any = None


@dataclass(frozen=True)
class RunInfo:
    """The run as configured (read-only)."""
    cfg: Any                  # world.config.RunConfig
    sc: Any                   # world.config.Scenario
    phys: Any                 # world.config.PhysicsConfig
    radio: Any                # world.config.RadioConfig
    keys: Any                 # mesh.keys.Keys
    spawn: tuple              # start position per agent id
    goals: tuple | None       # goal per agent id, when the layout gives goals
    log_dir: Any              # pathlib.Path of this run's process logs, or None
    free_at: Callable         # (x, y, clearance) -> bool: free ground in the arena

    @property
    def n(self) -> int:
        return self.cfg.agents


@dataclass(frozen=True)
class StepView:
    """After one physics step: the bodies' positions (ids sorted)."""
    sim_t: float
    dt: float
    ids: np.ndarray
    pos: np.ndarray


@dataclass(frozen=True)
class TickView:
    """One control tick, read-only: the truth snapshot, who is alive, the agents' latest
    Status reports, the liveliness history so far."""
    sim_t: float
    seq: int
    wall: float
    snap: Any                         # world.spatial.Snapshot
    alive: frozenset
    statuses: MappingProxyType        # id -> mesh.messages.Status
    liveliness: tuple                 # ({agent, event, t}, ...)
    order: float                      # the order parameter now (truth velocities)


@dataclass(frozen=True)
class EndView:
    """The run's end: the core's own measures, for plugins whose sections need them."""
    sim_t: float
    wall_s: float
    alive: frozenset
    statuses: MappingProxyType
    liveliness: tuple
    order_series: tuple               # ((sim t, order), ...)
    degree_samples: tuple
    components_samples: tuple
    pymunk_collisions: MappingProxyType
    spawn: tuple
    snap: Any


class Plugin:
    """No-op defaults; a plugin overrides what it needs."""

    name = "plugin"

    def configure(self, setup: Setup) -> None:
        """Before the bus opens."""

    def start(self, ctx) -> None:
        """Once the arena exists and the bus is open, before any agent is started."""

    def on_step(self, step: StepView) -> None:
        """After every physics step."""

    def sense(self, i: int, k: int, tick: TickView) -> dict:
        """Extra sensor readings for agent ``i`` (its index ``k`` in the snapshot):
        merged into its ``Obs.ext``."""
        return {}

    def on_tick(self, tick: TickView) -> None:
        """Each control tick, after the agents' readings went out."""

    def live(self) -> dict:
        """Figures for the live line and ``Telemetry.ext``."""
        return {}

    def rejected(self) -> dict[str, dict[str, int]]:
        """Rejections this plugin knows of, by who caught them (``broker``; ``router``: what
        the router refused, e.g. ``unauthorized`` joins, ``spoofed`` puts) and reason, for
        the summary's ``rejected`` totals."""
        return {}

    def describe(self) -> dict:
        """What this plugin adds to the world's ``ArenaInfo`` (e.g. ``tasks``)."""
        return {}

    def summary(self, end: EndView) -> dict:
        """The summary sections this plugin owns: {section name: value}."""
        return {}

    def finish(self, summary: dict) -> dict:
        """After the summary is published (the bus still open): late sections, e.g. the
        recorder's final account."""
        return {}

    def stop(self) -> None:
        """Release what ``start`` took (processes, subscriptions)."""
