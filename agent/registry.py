"""The mode table: which behaviour flies each ``Mission.mode``. The one place the agent
process shell learns of behaviours; every behaviour module imports only agent/behaviour.py
and its own mechanisms, so there is no import cycle."""

from __future__ import annotations

from agent.avoidance import Direct, OrcaMode
from agent.central import CentralTrack
from agent.dispatch import DispatchMode
from agent.flocking import Flock
from agent.missions import Allocate, Cover, MapBuild, MissionMode
from agent.navigation import GoTo, Idle

MODES = {
    "flock": Flock,             # Vicsek alignment (stage 1)
    "goto": GoTo,               # the single-agent baseline on a granted map
    "idle": Idle,
    "allocate": Allocate,       # CBBA allocation + service (stage 2)
    "cover": Cover,             # coverage sweep (stage 3)
    "map": MapBuild,            # sweep + map fusion (stage 4)
    "mission": MissionMode,     # stages 1-4 in one run
    "orca": OrcaMode,           # ORCA to the goal (stage 5)
    "direct": Direct,           # the no-avoidance baseline
    "central": CentralTrack,    # the centralized planner's drone (baseline)
    "dispatch": DispatchMode,   # targets picked by a learned actor or its teacher (stage 6)
}
