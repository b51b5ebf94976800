"""Where a run's tasks are and when they exist, once: the static tasks, the lift tasks at the
depot, and the tasks that arrive over the run, all from the run's seed.

The coordination plugin (world/coordination.py) places a run's tasks with ``run_tasks``;
the twins (learn/twin.py, learn/dispatch_twin.py: per env episode, through learn/layout.py)
call the same function with the same seed, so a twin env of seed s has the tasks of
``python -m world --seed s``. The placement primitives (``place_tasks``, ``arrival_times``)
are in mesh/tasks.py beside the judge, so a recording can be re-scored from its config.
Pure: ``free_at`` (the arena's free ground) is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mesh.rng import stream
from mesh.tasks import arrival_times, place_tasks

NO_DEADLINE = math.inf


@dataclass(frozen=True)
class TaskSet:
    """A run's tasks: ``tasks[j]`` = ``(x, y, service)`` or ``(x, y, service, cap, weight)``
    (what the board, the task sensor and ArenaInfo carry), ``arrive[j]`` the run time it
    appears (0: from the start) and ``expire[j]`` when it expires unserviced (inf: never)."""
    tasks: list
    arrive: np.ndarray
    expire: np.ndarray

    def __len__(self) -> int:
        return len(self.tasks)

    @property
    def xy(self) -> np.ndarray:
        return np.asarray([t[:2] for t in self.tasks], dtype=float).reshape(-1, 2)


def static_count(tp, n_agents: int) -> int:
    """Tasks placed at the start: ``tasks``, else ``tasks_per_agent`` x agents."""
    return tp.tasks or int(round(tp.tasks_per_agent * n_agents))


def arrival_horizon(tp, duration: float | None) -> float:
    """Until when tasks arrive: ``arrival_until_s``, else the scenario's duration (60 s)."""
    return tp.arrival_until_s or float(duration or 60.0)


def run_tasks(tp, n_agents: int, spawn, free_at, seed: int, arena,
              duration: float | None = None) -> TaskSet:
    """Every task of a run (``tp``: world.params.TaskParams): the static ones near the starts
    or anywhere (``tasks_anywhere``), the lift share at the depot (after the others, so the
    plain placement's draws stay as they were), then the arrivals (their times from
    ``arrival_times``, their places anywhere on free ground, 1 m from every other task)."""
    rng = stream(seed, "world", "tasks")
    n = static_count(tp, n_agents)
    n_lift = int(round(tp.lift_share * n))
    tasks = place_tasks(spawn, n - n_lift, tp.task_near, tp.task_service, free_at, rng, arena,
                        anywhere=tp.tasks_anywhere) if n - n_lift else []
    if n_lift:
        # a depot of heavy work near the team's starts: only capable agents may do it
        tasks += place_tasks(spawn, n_lift, tp.lift_near, tp.lift_service or tp.task_service,
                             free_at, rng, arena, taken=tasks, kind=(tp.lift_cap, tp.lift_weight))
    times = arrival_times(tp.arrival_rate, arrival_horizon(tp, duration), seed)
    if len(times):
        tasks += place_tasks(spawn, len(times), 0.0, tp.task_service, free_at,
                             stream(seed, "world", "arrivals", "where"), arena, anywhere=True,
                             taken=tasks)
    n_static = len(tasks) - len(times)
    arrive = np.concatenate([np.zeros(n_static), times])
    life = tp.deadline_s if tp.deadline_s > 0 else NO_DEADLINE
    expire = np.concatenate([np.full(n_static, NO_DEADLINE), times + life])
    return TaskSet(tasks, arrive, expire)
