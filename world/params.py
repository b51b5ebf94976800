"""Which parameter groups a scenario's ``[params]`` are checked against: the groups of its
agents' mode, of its layout, and of the world plugins that mode switches on.

The groups themselves (the world plugins' and layouts' beside the behaviours') are declared
once in mesh/params.py: the world resolves them and sends the values it used in
``ArenaInfo``, and the recorder re-scores a recording with exactly those.
"""

from __future__ import annotations

from mesh.params import (MODE_PARAMS, AntipodalLayout, ConsensusScoreParams,  # noqa: F401
                         CoverageParams, CrossingLayout, DenseLayout, DensityLayout,
                         JudgeParams, LatticeLayout, MapScoreParams, TaskParams)

LAYOUT_PARAMS = {"random": (), "density": (DensityLayout,), "antipodal": (AntipodalLayout,),
                 "crossing": (CrossingLayout,), "dense": (DenseLayout,),
                 "lattice": (LatticeLayout,)}
TASK_MODES = {"allocate", "mission", "dispatch"}
COVER_MODES = {"cover", "map", "mission", "dispatch"}
MAP_MODES = {"map", "mission", "dispatch"}


def groups_for(mode: str, layout: str) -> tuple:
    """Every parameter group a scenario of this mode and layout may set."""
    g = [*MODE_PARAMS.get(mode, ()), *LAYOUT_PARAMS.get(layout, ()), JudgeParams]
    if mode in TASK_MODES:
        g.append(TaskParams)
    if mode in COVER_MODES:
        g.append(CoverageParams)
    if mode in MAP_MODES:
        g.append(MapScoreParams)
    if mode == "mission":
        g.append(ConsensusScoreParams)
    return tuple(dict.fromkeys(g))
