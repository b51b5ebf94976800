"""Typed parameters: one dataclass per behaviour (and, in world/params.py, per world plugin),
each field with its unit and a one-line doc.

Why: read as a free dict through ``.get(key, default)`` all over the code, a typo in a
scenario's ``[params]`` would be silently ignored. Here every key has one declaration; a
scenario is checked when it loads (``check``: an unknown or mistyped key is an error that
names the key and the known ones), and a behaviour reads its parameters once, typed
(``parse``). The agent-side groups live in ``mesh`` because they are part of the contract
between the world (which sends ``Mission.params``) and the agents (which fly by them).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any


class ParamError(ValueError):
    """A parameter that is unknown, of the wrong type or out of range."""


def param(default: Any, unit: str, doc: str, *, lo: float | None = None,
          hi: float | None = None, choices: tuple | None = None):
    """A parameter field: its default, unit ("" for none), doc, and the values allowed."""
    return field(default=default, metadata={"unit": unit, "doc": doc, "lo": lo, "hi": hi,
                                            "choices": choices})


def _check(cls, name: str, value: Any, where: str) -> Any:
    f = {x.name: x for x in dataclasses.fields(cls)}[name]
    md, typ = f.metadata, f.type if isinstance(f.type, str) else f.type.__name__
    what = f"{where}{name}"
    if typ == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"{what} must be true or false, got {value!r}")
        return value
    if typ == "str":
        if not isinstance(value, str) or (md["choices"] and value not in md["choices"]):
            raise ParamError(f"{what} must be one of {list(md['choices'])}, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{what} must be a number ({md['unit'] or 'no unit'}), got {value!r}")
    if typ == "int":
        if value != int(value):
            raise ParamError(f"{what} must be a whole number, got {value!r}")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{what} must be finite, got {value!r}")
    if (md["lo"] is not None and value < md["lo"]) or (md["hi"] is not None and value > md["hi"]):
        raise ParamError(f"{what}={value!r} outside [{md['lo']}, {md['hi']}] {md['unit']}")
    return value


def names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def parse(cls, params: dict, where: str = "") -> Any:
    """An instance of the group ``cls`` from the keys of ``params`` it declares (others are
    other groups' business); raises ParamError for a mistyped or out-of-range value."""
    own = names(cls)
    return cls(**{k: _check(cls, k, v, where) for k, v in params.items() if k in own})


def check(params: dict, groups, where: str = "") -> None:
    """Every key of ``params`` must belong to one of ``groups`` and satisfy each group that
    declares it; raises ParamError naming the key and the known ones."""
    known: set[str] = set()
    for g in groups:
        known |= names(g)
    for k in params:
        if k not in known:
            raise ParamError(f"{where}unknown parameter {k!r}; known here: "
                             f"{', '.join(sorted(known)) or 'none'}")
    for g in groups:
        parse(g, params, where)


def value_from_text(cls, name: str, text: str) -> Any:
    """A command-line ``KEY=VALUE`` value for field ``name`` of ``cls``, typed and checked."""
    if name not in names(cls):
        raise ParamError(f"unknown parameter {name!r}; known: {', '.join(sorted(names(cls)))}")
    f = {x.name: x for x in dataclasses.fields(cls)}[name]
    typ = f.type if isinstance(f.type, str) else f.type.__name__
    if typ == "bool":
        if text.lower() not in ("true", "false", "1", "0"):
            raise ParamError(f"{name} must be true or false, got {text!r}")
        value: Any = text.lower() in ("true", "1")
    elif typ == "str":
        value = text
    else:
        try:
            value = float(text)
        except ValueError:
            raise ParamError(f"{name} must be a number, got {text!r}") from None
    return _check(cls, name, value, "")


def describe(cls) -> list[tuple[str, str, Any, str]]:
    """(name, unit, default, doc) per field, for --help and docs."""
    return [(f.name, f.metadata["unit"], f.default, f.metadata["doc"])
            for f in dataclasses.fields(cls)]


# ------------------------------------------------------------------ agent behaviours
@dataclass(frozen=True)
class FlockParams:
    """Vicsek alignment (``flock``, and the first phase of ``mission``)."""
    eta: float = param(0.3, "rad", "width of the uniform heading noise", lo=0.0, hi=2 * math.pi)
    speed: float = param(0.5, "m/s", "cruise speed", lo=0.0, hi=10.0)
    consensus: str = param("mean", "", "heading aggregator", choices=("mean", "wmsr", "median"))
    F: int = param(0, "", "W-MSR: extreme headings dropped on each side", lo=0, hi=64)
    noise: str = param("state", "", "where eta acts: the shared state (Vicsek) or only the "
                       "flown heading", choices=("state", "actuation"))


@dataclass(frozen=True)
class AllocateParams:
    """CBBA task allocation, then driving to and servicing the won tasks (``allocate``)."""
    speed: float = param(1.0, "m/s", "cruise speed", lo=0.0, hi=10.0)
    capacity: int = param(1, "tasks", "CBBA bundle length", lo=1, hi=64)
    reward: float = param(100.0, "", "a task's reward before time discounting", lo=0.0)
    discount: float = param(0.95, "1/s", "time discount of a task's reward", lo=0.0, hi=1.0)
    settle_s: float = param(1.0, "s", "unchanged local CBBA state before the agent moves",
                            lo=0.0)
    service_tol: float = param(0.3, "m", "distance from a task that counts as on it", lo=0.0)
    settle_on_bundle: bool = param(False, "", "move once the own bundle and path (not the whole "
                                   "winner table) were unchanged for settle_s")
    # failures (agent/cbba.py, agent/failure_detector.py): a gone winner's claims are
    # re-auctioned
    lease_s: float = param(30.0, "s", "claims of a winner nobody has newer news of lapse "
                           "after this (0 = never)", lo=0.0)
    silence_s: float = param(1.5, "s", "a neighbour silent this long while it must be within "
                             "radio range is declared gone (0 = off)", lo=0.0)
    open_capacity: bool = param(True, "", "a serviced task frees its bundle slot: an agent "
                                "that has done its work takes tasks nobody holds")
    park: bool = param(True, "", "an agent with nothing left to do flies to a spot away from "
                       "open tasks and the others' ways to theirs (agent/parking.py)")
    detour_agents: bool = param(True, "", "allocate with avoid_service: a stalled approach "
                                "plans round the drones standing in the way (agent/detour.py)")
    # hardening against allocation liars (agent/claim_guard.py); any of them on also sets
    # settle_on_bundle (a liar can keep the winner table changing for ever)
    guard_progress: bool = param(False, "", "ignore claimants that do not fly to their claims "
                                 "(watchdog; in a mission from its service phase on)")
    guard_damping: bool = param(False, "", "ignore claimants that flap their claims "
                                "(route flap damping)")
    guard_plausible: bool = param(False, "", "ignore bids, locks and times that physics or "
                                  "the claimant's heard track rule out")
    guard_bound_s: float = param(8.0, "s", "watchdog: flying time without progress (plus the "
                                 "task's service) before a claimant is ignored", lo=0.5)
    guard_lease_s: float = param(30.0, "s", "watchdog: claims nobody has newer news of lapse "
                                 "after this (longer where the swarm splits up)", lo=0.5)
    guard_ban_s: float = param(30.0, "s", "watchdog and damping: how long a released "
                               "claimant's claims are ignored (doubling at each repeat)", lo=0.5)
    guard_min_progress_m: float = param(0.5, "m", "watchdog: how much closer to its task a "
                                        "claimant must get to count as progress", lo=0.05)
    guard_half_life_s: float = param(4.0, "s", "damping: the flap penalty halves in this time",
                                     lo=0.1)
    avoid_service: bool = param(False, "", "allocate: fly to the tasks through ORCA (the "
                                "mission has its own switch, avoid)")


@dataclass(frozen=True)
class CoverParams:
    """Coverage sweep (``cover``, ``map``, and the sweep of ``mission``)."""
    speed: float = param(1.0, "m/s", "cruise speed", lo=0.0, hi=10.0)
    cell: float = param(0.5, "m", "coverage grid cell", lo=0.05, hi=10.0)
    sensor_r: float = param(1.0, "m", "coverage sensor radius", lo=0.0, hi=50.0)
    revisit_s: float = param(0.0, "s", "persistent coverage: a cell not swept for this long is "
                             "swept again (0: sweep once)", lo=0.0, hi=1e6)
    stale_weight: float = param(0.0, "m/s", "persistent coverage: metres of detour worth one "
                                "second of a cell's staleness", lo=0.0, hi=100.0)


@dataclass(frozen=True)
class MapParams:
    """Occupancy mapping and map fusion (``map``, ``mission``)."""
    map_cell: float = param(0.5, "m", "occupancy grid cell", lo=0.05, hi=10.0)
    map_budget: int = param(200, "B", "map bytes per broadcast", lo=0, hi=60000)
    map_every: int = param(2, "ticks", "ticks between map broadcasts", lo=1, hi=1000)
    map_robust: bool = param(False, "", "fuse sources by weighted median with learned "
                             "reputations (agent/robust_fusion.py) instead of the plain sum")


@dataclass(frozen=True)
class MissionParams:
    """The combined mission's phases (``mission``)."""
    flock_s: float = param(10.0, "s", "mission clock spent aligning headings", lo=0.0)
    flock_speed: float = param(0.5, "m/s", "speed while aligning", lo=0.0, hi=10.0)
    service_at_known: float = param(1.0, "", "service own tasks once this fraction of the "
                                    "arena is known swept", lo=0.0, hi=1.0)
    service_after: float = param(1e9, "s", "service own tasks by then in any case", lo=0.0)
    avoid: bool = param(True, "", "fly the sweep and service velocities through ORCA")
    detour: bool = param(True, "", "a stalled approach to a task plans round obstacles on the "
                         "own fused map (agent/detour.py)")


@dataclass(frozen=True)
class OrcaParams:
    """ORCA collision avoidance (``orca``, under the ``mission``'s sweep and service, and under
    ``allocate`` with ``avoid_service``)."""
    orca_margin: float = param(0.03, "m", "base radius inflation", lo=0.0, hi=2.0)
    orca_margin_speed: float = param(0.04, "s", "inflation per m/s of own speed", lo=0.0, hi=2.0)
    orca_margin_rel: float = param(0.03, "s", "inflation per m/s of relative speed, each side",
                                   lo=0.0, hi=2.0)
    orca_filter: bool = param(True, "", "decide from the filtered own state (else raw fixes)")
    orca_guard: float = param(0.1, "m", "contact guard distance edge to edge (0 = off)",
                              lo=0.0, hi=2.0)
    orca_guard_t: float = param(0.75, "s", "the guard keeps the gap from shutting sooner",
                                lo=0.01, hi=10.0)
    orca_memory_s: float = param(0.0, "s", "scan hits remembered (0 = this tick's only)",
                                 lo=0.0, hi=60.0)
    orca_obstacle_pad: float = param(0.0, "m", "radius given to each sensed surface point",
                                     lo=0.0, hi=1.0)
    orca_horizon: float = param(1.5, "s", "time horizon against neighbours", lo=0.05, hi=30.0)
    orca_horizon_obst: float = param(1.0, "s", "time horizon against obstacles",
                                     lo=0.05, hi=30.0)
    orca_neighbours: int = param(10, "", "nearest neighbours considered", lo=0, hi=256)
    orca_bias: float = param(0.1, "m/s", "keep-right symmetry breaker", lo=0.0, hi=2.0)


@dataclass(frozen=True)
class PolicyParams:
    """A learned actor (``policy``): the exported file and the task rules it was trained on."""
    policy: str = param("", "", "path of the exported actor (.npz; python -m agent --policy)")
    service_tol: float = param(0.3, "m", "distance from a task that counts as on it", lo=0.0)
    task_service: float = param(1.0, "s", "time to stay on a task", lo=0.0)


@dataclass(frozen=True)
class DispatchParams:
    """A swarm that picks targets (``dispatch``): a learned actor or the scripted rule on
    the same observation (``agent/macro.py``), flown by the go-to, detour and ORCA."""
    controller: str = param("teacher", "", "who picks the targets: the learned actor in "
                            "params policy, or the scripted rule on its observation",
                            choices=("policy", "teacher"))
    policy: str = param("", "", "path of the exported actor (.npz; python -m agent --policy)")
    decide_s: float = param(1.0, "s", "time between target decisions", lo=0.05, hi=60.0)
    service_tol: float = param(0.3, "m", "distance from a task that counts as on it", lo=0.0)
    horizon_s: float = param(120.0, "s", "the mission's length (scales the observed time)",
                             lo=1.0)
    deadline_s: float = param(30.0, "s", "a task's deadline after it arrives (scales the "
                              "observed time left)", lo=0.1)
    radio_range: float = param(6.0, "m", "scale of the observed teammate offsets", lo=0.1)
    avoid: bool = param(True, "", "fly every command through ORCA")


# which groups each agent behaviour (Mission.mode) reads
MODE_PARAMS: dict[str, tuple] = {
    "flock": (FlockParams,),
    "goto": (),
    "idle": (),
    "allocate": (AllocateParams,),
    "cover": (CoverParams,),
    "map": (CoverParams, MapParams),
    "mission": (FlockParams, AllocateParams, CoverParams, MapParams, MissionParams,
                OrcaParams),
    "orca": (OrcaParams,),
    "direct": (),
    "central": (),
    "policy": (PolicyParams,),
    "dispatch": (CoverParams, MapParams, MissionParams, OrcaParams, DispatchParams),
}

# the behaviour names an agent flies (agent/registry.py maps each to its class): what the
# world may put in ``Mission.mode`` and the command lines accept for --mode
MODES: tuple[str, ...] = tuple(MODE_PARAMS)
