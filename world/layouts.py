"""Start (and goal) layouts for scenarios that need more than random spawning.

A layout is a function ``(scenario, n, rng, arena) -> (starts, goals)`` where ``starts`` is a
list of n (x, y) and ``goals`` is a list of n (x, y) or None. Scenarios name one with
``layout = "NAME"``; ``random`` (the default) places agents in the spawn region.
"""

from __future__ import annotations

from typing import Callable

LAYOUTS: dict[str, Callable] = {}


def layout(name: str):
    def reg(fn):
        LAYOUTS[name] = fn
        return fn
    return reg


@layout("random")
def random_spawn(scenario, n, rng, arena):
    return arena.spawn_positions(n, rng), None
