"""Typed parameters of the world's plugins and layouts (the agents' behaviours declare theirs
in mesh/params.py), and which groups a scenario's ``[params]`` are checked against: the
groups of its agents' mode, of its layout, and of the world plugins that mode switches on.
"""

from __future__ import annotations

from dataclasses import dataclass

from mesh.params import MODE_PARAMS, param


@dataclass(frozen=True)
class TaskParams:
    """Where tasks are, what the task sensor sees, when a task counts as serviced."""
    tasks: int = param(0, "tasks", "how many tasks (0: tasks_per_agent x agents)", lo=0)
    tasks_per_agent: float = param(0.0, "tasks", "tasks per agent", lo=0.0)
    task_near: float = param(3.0, "m", "tasks lie within this of some agent's start", lo=0.0)
    tasks_anywhere: bool = param(False, "", "tasks lie anywhere on free ground instead")
    task_sense_r: float = param(3.0, "m", "task sensor radius", lo=0.0)
    task_service: float = param(1.0, "s", "time an agent must stay on a task", lo=0.0)
    service_tol: float = param(0.3, "m", "distance from a task that counts as on it", lo=0.0)
    capacity: int = param(1, "tasks", "tasks per agent in the optimum's assignment", lo=1)
    stop_when_serviced: bool = param(False, "", "end the run once every task is serviced")
    # a team of classes ([[class]] tables): some tasks need a capability and carry a weight
    lift_share: float = param(0.0, "", "share of the tasks that need the lift capability "
                              "(placed near the starts: a depot)", lo=0.0, hi=1.0)
    lift_cap: str = param("lift", "", "the capability a lift task needs")
    lift_weight: float = param(0.0, "", "payload a lift task takes", lo=0.0)
    lift_near: float = param(3.0, "m", "lift tasks lie within this of some agent's start",
                             lo=0.0)
    lift_service: float = param(0.0, "s", "time on a lift task (0: task_service)", lo=0.0)
    # tasks that appear over the run: a seeded Poisson process, anywhere on free ground
    arrival_rate: float = param(0.0, "tasks/s", "tasks arriving per second (0: none)", lo=0.0,
                                hi=100.0)
    arrival_until_s: float = param(0.0, "s", "tasks arrive until this run time (0: the "
                                   "scenario's duration, 60 s without one)", lo=0.0)
    deadline_s: float = param(30.0, "s", "an arriving task expires unserviced this long after "
                              "it arrived (0: never)", lo=0.0)


@dataclass(frozen=True)
class CoverageParams:
    """Truth coverage: the cells swept by the agents' sensor footprints."""
    sensor_r: float = param(1.0, "m", "coverage sensor radius", lo=0.0)
    cell: float = param(0.5, "m", "coverage grid cell", lo=0.05)
    stop_at_coverage: float = param(0.0, "", "end the run once this fraction of the arena "
                                    "is covered (0: off)", lo=0.0, hi=1.0)


@dataclass(frozen=True)
class MapScoreParams:
    """Map scoring against the truth occupancy."""
    map_cell: float = param(0.5, "m", "occupancy grid cell", lo=0.05)


@dataclass(frozen=True)
class ConsensusScoreParams:
    """The mission's consensus phase, scored from truth."""
    flock_s: float = param(10.0, "s", "mission clock spent aligning headings", lo=0.0)


@dataclass(frozen=True)
class JudgeParams:
    """Goal completion judged from truth."""
    stop_on_complete: bool = param(True, "", "end the run once every agent is at its goal")


@dataclass(frozen=True)
class DensityLayout:
    m2_per_agent: float = param(11.0, "m^2", "spawn area per agent", lo=0.1)


@dataclass(frozen=True)
class AntipodalLayout:
    circle_radius: float = param(0.0, "m", "radius of the start circle (0: half the arena's "
                                 "short side less 1.5 m)", lo=0.0)


@dataclass(frozen=True)
class CrossingLayout:
    gap: float = param(1.0, "m", "spacing in the two groups", lo=0.1)
    columns: int = param(2, "", "columns per group", lo=1)


@dataclass(frozen=True)
class DenseLayout:
    min_spacing: float = param(1.0, "m", "minimum spacing of starts and of goals", lo=0.0)


@dataclass(frozen=True)
class LatticeLayout:
    lattice_spacing: float = param(4.0, "m", "grid spacing of the start lattice", lo=0.1)


LAYOUT_PARAMS = {"random": (), "density": (DensityLayout,), "antipodal": (AntipodalLayout,),
                 "crossing": (CrossingLayout,), "dense": (DenseLayout,),
                 "lattice": (LatticeLayout,)}
TASK_MODES = {"allocate", "mission", "policy"}
COVER_MODES = {"cover", "map", "mission"}
MAP_MODES = {"map", "mission"}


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
