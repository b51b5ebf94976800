"""Where a world run's plugins are assembled: one place, one order.

The order is the order every hook runs in: security first (it shapes the router's config),
the recorder next (it is up before anything else speaks, so the file holds the whole run),
the live Foxglove view when asked for, then the radio broker (up before any agent), chaos control, coordination scoring, the
collision judge, the centralized planner baseline, the single-agent baseline's goal.
"""

from __future__ import annotations

from world.access import Security
from world.baseline import Goal
from world.radiolink import RadioLink
from world.classes import roster_for
from world.central import Central
from world.control import ChaosControl
from world.coordination import Coordination
from world.judge import Watch
from world.live import Live
from world.plugin import Plugin
from world.recording import Recording, default_path


def plugins_for(run, sc, phys, keys, *, insecure: bool = False, credentials_dir=None,
                record: str | None = None, chaos: str | None = None,
                live: int | None = None) -> list[Plugin]:
    """The plugins of one run. ``record``: the MCAP path ("" = the default path, None = no
    recording); ``chaos``: a fault plan for the faults process; ``live``: the port of a
    live Foxglove view (None = none)."""
    out: list[Plugin] = [Security(keys, run.agents, insecure, credentials_dir)]
    if record is not None:
        out.append(Recording(record or default_path(run.run)))
    if live is not None:
        out.append(Live(live))
    out += [RadioLink(), ChaosControl(chaos)]
    roster = roster_for(sc, phys, run.agents)     # the same one the world core builds
    coordination = Coordination(sc, run.agents, roster)
    if coordination.active:
        out.append(coordination)
    out.append(Watch(sc, phys, radii={i: roster.of(i).radius for i in range(run.agents)}
                     if roster.declared else None))
    if sc.mode == "central":
        out.append(Central())
    if sc.mode == "goto" and sc.goal is not None:
        out.append(Goal(sc.goal, sc, phys.radius))
    return out
