"""Export the trained dispatcher to plain arrays: an ``.npz`` with a small JSON header.

The file holds the actor's layers as ``<layer>.w`` (in x out, applied as ``x @ w + b``) and
``<layer>.b``, the observation normalizer (``obs_mean``, ``obs_std``), and ``header``: a
UTF-8 JSON object (format, observation and action sizes, the scenario and training settings,
the command that reproduces it). ``agent.dispatch.MacroActor`` loads it with numpy alone.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def export_macro(actor, path, header: dict | None = None) -> dict:
    """Write a learned dispatcher (``learn.mappo.ActorNet``) to ``path``: its layers
    ``l0..l2`` and observation normalizer, the header with the format, the observation and
    action sizes, the decision period and the observation's scales it was trained with
    (``agent.dispatch.MacroActor`` uses those, not the mission's); returns the header."""
    from agent import macro
    from agent.dispatch import FORMAT as MACRO, MacroActor
    arrays = actor.arrays()
    h = {"format": MACRO, "obs_dim": macro.OBS_DIM, "n_actions": macro.N_ACTIONS,
         "k_tasks": macro.K_TASKS, "k_cells": macro.K_CELLS, **(header or {})}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez(p, header=np.frombuffer(json.dumps(h).encode(), dtype=np.uint8), **arrays)
    MacroActor.load(str(p))            # the agent side must accept what we wrote
    return h
