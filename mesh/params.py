"""Typed parameters: one dataclass per behaviour and per world plugin and layout, each field
with its unit, a one-line doc and its allowed values.

Why: read as a free dict through ``.get(key, default)`` all over the code, a typo in a
scenario's ``[params]`` would be silently ignored, and a reader that re-supplies a default by
hand can differ from the world. Here every key has one declaration; a scenario is checked
when it loads (``check``: an unknown or mistyped key is an error that names the key and the
known ones); the world resolves each group once (``resolve``) and sends the resolved groups:
the agents' in their ``Mission.params`` (the groups of the mission's mode), every group in
``ArenaInfo.config.params`` (what the recorder and ``learn`` read back: the values the run
used, never a default of their own). Each group has a wire name (``GROUP``) and a wire
type built from its declaration (``group_type``, a compiled struct: every field present, of
its type, in its range). The groups live in ``mesh`` because they are the contract between the world
(which resolves them), the agents (which fly by them) and the recorder (which re-scores with
them); world/params.py says which of them a scenario may set.

A parameter name means one thing wherever it is declared: a name in several groups (the
cruise ``speed``, ``service_tol``, ``sensor_r`` ...) is the same quantity in the same unit,
set by one scenario key (tests/test_typed.py checks it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import msgspec

from mesh.codec import UNSET, UnsetType, checked_map, choice, integer, num, text


class ParamError(ValueError):
    """A parameter that is unknown, of the wrong type or out of range."""


class NotResolved(TypeError):
    """Parameters handed to a reader of resolved groups as a flat map (a caller's bug)."""


_NO_WAS = object()


def param(default: Any, unit: str, doc: str, *, lo: float | None = None,
          hi: float | None = None, choices: tuple | None = None, was: Any = _NO_WAS):
    """A parameter field: its default, unit ("" for none), doc, and the values allowed.
    ``was``: for a field added after groups went on the wire resolved, the value that
    behaves as the code before it did (what a recording made before it reads as:
    ``fill_absent``)."""
    md = {"unit": unit, "doc": doc, "lo": lo, "hi": hi, "choices": choices}
    if was is not _NO_WAS:
        md["was"] = was
    return field(default=default, metadata=md)


def group(name: str):
    """Class decorator: a parameter group (a frozen dataclass of ``param`` fields) with its
    wire name ``GROUP`` (the key of its resolved values in ``Mission.params`` and
    ``ArenaInfo.config.params``)."""
    def wrap(cls):
        cls = dataclass(frozen=True)(cls)
        cls.GROUP = name
        return cls
    return wrap


def _type(f) -> str:
    return f.type if isinstance(f.type, str) else f.type.__name__


def _check(cls, name: str, value: Any, where: str) -> Any:
    f = {x.name: x for x in dataclasses.fields(cls)}[name]
    md, typ = f.metadata, _type(f)
    what = f"{where}{name}"
    if typ == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"{what} must be true or false, got {value!r}")
        return value
    if typ == "str":
        if not isinstance(value, str) or (md["choices"] and value not in md["choices"]):
            raise ParamError(f"{what} must be one of {list(md['choices'] or ['a string'])}, "
                             f"got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{what} must be a number ({md['unit'] or 'no unit'}), got {value!r}")
    if typ == "int":
        if not math.isfinite(value) or value != int(value):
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
    typ = _type(f)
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
@group('flock')
class FlockParams:
    """Vicsek alignment (``flock``, and the first phase of ``mission``)."""
    eta: float = param(0.3, "rad", "width of the uniform heading noise", lo=0.0, hi=2 * math.pi)
    speed: float = param(0.5, "m/s", "cruise speed", lo=0.0, hi=10.0)
    consensus: str = param("mean", "", "heading aggregator", choices=("mean", "wmsr", "median"))
    F: int = param(0, "", "W-MSR: extreme headings dropped on each side", lo=0, hi=64)
    noise: str = param("state", "", "where eta acts: the shared state (Vicsek) or only the "
                       "flown heading", choices=("state", "actuation"))


@group('allocate')
class AllocateParams:
    """CBBA task allocation, then driving to and servicing the won tasks (``allocate``)."""
    speed: float = param(1.0, "m/s", "cruise speed", lo=0.0, hi=10.0)
    capacity: int = param(1, "tasks", "CBBA bundle length: most tasks an agent takes on",
                          lo=1, hi=64)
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
                           "after this (0 = never)", lo=0.0, was=0.0)
    silence_s: float = param(1.5, "s", "a neighbour silent this long while it must be within "
                             "radio range is declared gone (0 = off)", lo=0.0, was=0.0)
    open_capacity: bool = param(True, "", "a serviced task frees its bundle slot: an agent "
                                "that has done its work takes tasks nobody holds", was=False)
    park: bool = param(True, "", "an agent with nothing left to do flies to a spot away from "
                       "open tasks and the others' ways to theirs (agent/parking.py)",
                       was=False)
    detour_agents: bool = param(True, "", "allocate with avoid_service: a stalled approach "
                                "plans round the drones standing in the way (agent/detour.py)",
                                was=False)
    keep_right: bool = param(True, "", "a service drive under ORCA (the mission's avoid, "
                             "allocate's avoid_service) keeps orca_bias m/s to the right: two "
                             "drones meeting head on both turn right", was=False)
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


@group('cover')
class CoverParams:
    """Coverage sweep (``cover``, ``map``, and the sweep of ``mission``)."""
    speed: float = param(1.0, "m/s", "cruise speed", lo=0.0, hi=10.0)
    cell: float = param(0.5, "m", "coverage grid cell", lo=0.05, hi=10.0)
    sensor_r: float = param(1.0, "m", "coverage sensor radius", lo=0.0, hi=50.0)
    revisit_s: float = param(0.0, "s", "persistent coverage: a cell not swept for this long is "
                             "swept again (0: sweep once)", lo=0.0, hi=1e6)
    stale_weight: float = param(0.0, "m/s", "persistent coverage: metres of detour worth one "
                                "second of a cell's staleness", lo=0.0, hi=100.0)
    give_up_s: float = param(2.5, "s", "a sweep target the drone got no closer to for this "
                             "long is given up as if swept (0: never)", lo=0.0, hi=1e6, was=0.0)
    skip_occupied: bool = param(True, "", "never pick a sweep target in a cell the own map "
                                "shows occupied (map, mission)", was=False)
    home_sectors: int = param(0, "", "cut the arena into this many rectangles; agent id % n "
                              "owns one and sweeps its own first (the dispatcher: its best "
                              "stale block is the first patrol candidate); 0: none, the "
                              "sweep goes by Voronoi region (a learned actor brings its own)",
                              lo=0, hi=4096, was=0)


@group('map')
class MapParams:
    """Occupancy mapping and map fusion (``map``, ``mission``)."""
    map_cell: float = param(0.5, "m", "occupancy grid cell", lo=0.05, hi=10.0)
    map_budget: int = param(200, "B", "map bytes per broadcast", lo=0, hi=60000)
    map_every: int = param(2, "ticks", "ticks between map broadcasts", lo=1, hi=1000)
    map_robust: bool = param(False, "", "fuse sources by weighted median with learned "
                             "reputations (agent/robust_fusion.py) instead of the plain sum")


@group('mission')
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


@group('orca')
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


@group("dispatch")
class DispatchParams:
    """A swarm that picks targets (``dispatch``): a learned actor or the scripted rule on
    the same observation (``agent/macro.py``), flown by the go-to, detour and ORCA."""
    controller: str = param("teacher", "", "who picks the targets: the learned actor in "
                            "params policy, or the scripted rule on its observation",
                            choices=("policy", "teacher"))
    policy: str = param("", "", "path of the exported actor (.npz; python -m agent --policy)")
    decide_s: float = param(0.5, "s", "time between target decisions (a learned actor brings "
                            "its own)", lo=0.05, hi=60.0)
    service_tol: float = param(0.3, "m", "distance from a task that counts as on it", lo=0.0)
    horizon_s: float = param(150.0, "s", "the mission's length (scales the observed time; a "
                             "learned actor brings its own)", lo=1.0)
    deadline_scale_s: float = param(10.0, "s", "scale of the observed time left (a task's "
                                    "deadline after it arrives, the dispatch mission's; a "
                                    "learned actor brings its own)", lo=0.1)
    mate_range_m: float = param(6.0, "m", "scale of the observed teammate offsets (the "
                                "radio's range; a learned actor brings its own)", lo=0.1)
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
    "dispatch": (CoverParams, MapParams, MissionParams, OrcaParams, DispatchParams),
}

# the behaviour names an agent flies (agent/registry.py maps each to its class): what the
# world may put in ``Mission.mode`` and the command lines accept for --mode
MODES: tuple[str, ...] = tuple(MODE_PARAMS)


# ------------------------------------------------------------------ world plugins, layouts
# (the world resolves them; world/params.py says which a scenario may set; the recorder
# re-scores a recording with the values its ArenaInfo carries)
@group("tasks")
class TaskParams:
    """Where tasks are, what the task sensor sees, when a task counts as serviced."""
    tasks: int = param(0, "tasks", "how many tasks (0: tasks_per_agent x agents)", lo=0)
    tasks_per_agent: float = param(0.0, "tasks", "tasks per agent", lo=0.0)
    task_near: float = param(3.0, "m", "tasks lie within this of some agent's start", lo=0.0)
    tasks_anywhere: bool = param(False, "", "tasks lie anywhere on free ground instead")
    task_sense_r: float = param(3.0, "m", "task sensor radius", lo=0.0)
    task_service: float = param(1.0, "s", "time an agent must stay on a task", lo=0.0)
    service_tol: float = param(0.3, "m", "distance from a task that counts as on it", lo=0.0)
    optimum_capacity: int = param(0, "tasks", "most tasks per agent in the optimum's "
                                  "assignment the claims are scored against (0: the CBBA "
                                  "bundle length, capacity)", lo=0, hi=64)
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


def optimum_capacity(tasks: TaskParams, alloc: AllocateParams) -> int:
    """Tasks per agent in the optimum's assignment: ``optimum_capacity``, or (0) the CBBA
    bundle length the agents allocate with, so the cost gap compares like with like."""
    return tasks.optimum_capacity or alloc.capacity


@group("coverage")
class CoverageParams:
    """Truth coverage: the cells swept by the agents' sensor footprints."""
    sensor_r: float = param(1.0, "m", "coverage sensor radius", lo=0.0, hi=50.0)
    cell: float = param(0.5, "m", "coverage grid cell", lo=0.05, hi=10.0)
    stop_at_coverage: float = param(0.0, "", "end the run once this fraction of the arena "
                                    "is covered (0: off)", lo=0.0, hi=1.0)


@group("map_score")
class MapScoreParams:
    """Map scoring against the truth occupancy."""
    map_cell: float = param(0.5, "m", "occupancy grid cell", lo=0.05, hi=10.0)


@group("consensus_score")
class ConsensusScoreParams:
    """The mission's consensus phase, scored from truth."""
    flock_s: float = param(10.0, "s", "mission clock spent aligning headings", lo=0.0)


@group("judge")
class JudgeParams:
    """Goal completion judged from truth."""
    stop_on_complete: bool = param(True, "", "end the run once every agent is at its goal")


@group("layout_density")
class DensityLayout:
    m2_per_agent: float = param(11.0, "m^2", "spawn area per agent", lo=0.1)


@group("layout_antipodal")
class AntipodalLayout:
    circle_radius: float = param(0.0, "m", "radius of the start circle (0: half the arena's "
                                 "short side less 1.5 m)", lo=0.0)


@group("layout_crossing")
class CrossingLayout:
    gap: float = param(1.0, "m", "spacing in the two groups", lo=0.1)
    columns: int = param(2, "", "columns per group", lo=1)


@group("layout_dense")
class DenseLayout:
    min_spacing: float = param(1.0, "m", "minimum spacing of starts and of goals", lo=0.0)


@group("layout_lattice")
class LatticeLayout:
    lattice_spacing: float = param(4.0, "m", "grid spacing of the start lattice", lo=0.1)


BEHAVIOUR_GROUPS: tuple = (FlockParams, AllocateParams, CoverParams, MapParams, MissionParams,
                           OrcaParams, DispatchParams)
WORLD_GROUPS: tuple = (TaskParams, CoverageParams, MapScoreParams, ConsensusScoreParams,
                       JudgeParams, DensityLayout, AntipodalLayout, CrossingLayout, DenseLayout,
                       LatticeLayout)
GROUPS: dict[str, type] = {g.GROUP: g for g in BEHAVIOUR_GROUPS + WORLD_GROUPS}


# ------------------------------------------------------------------ resolved, on the wire
def field_type(f):
    """The wire type of one parameter field (msgspec, compiled), from its declared type
    and range."""
    md, typ = f.metadata, _type(f)
    if typ == "bool":
        return bool
    if typ == "str":
        return choice(*md["choices"]) if md["choices"] else text(4096)
    lo, hi = md["lo"], md["hi"]
    if typ == "int":
        return integer(-2**53 if lo is None else int(math.ceil(lo)),
                       2**53 if hi is None else int(math.floor(hi)))
    return num(-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))


def group_type(cls):
    """The wire type of a resolved group: every field present, each of its declared type and
    in its range (an undeclared or missing field is a ``schema`` rejection)."""
    return msgspec.defstruct(f"{cls.__name__}Wire",
                             [(f.name, field_type(f)) for f in dataclasses.fields(cls)],
                             forbid_unknown_fields=True, gc=False, module=__name__)


def groups_check(groups, name: str = "ResolvedGroups") -> type:
    """The codec type of a map of resolved groups by wire name, each checked by its
    ``group_type``; a group may be absent (its readers then have none to read)."""
    schema = msgspec.defstruct(f"{name}Wire",
                               [(g.GROUP, group_type(g) | UnsetType, UNSET) for g in groups],
                               forbid_unknown_fields=True, gc=False, module=__name__)
    return checked_map(schema, name, "Resolved parameter groups by wire name.")


MISSION_PARAMS = groups_check(BEHAVIOUR_GROUPS, "MissionParamsMap")   # Mission.params
RESOLVED_PARAMS = groups_check(GROUPS.values(), "ResolvedParamsMap")  # ArenaInfo.config.params


def resolve(groups, params: dict) -> dict:
    """The resolved groups of ``groups`` from a flat parameter map (the scenario's
    ``[params]`` with what the world sets, e.g. the cruise speed): per wire name every field,
    as the wire carries it. Raises ParamError like ``parse``."""
    return {g.GROUP: dataclasses.asdict(parse(g, params)) for g in groups}


def resolve_mode(mode: str, params: dict) -> dict:
    """``Mission.params`` of a mission of ``mode``: the resolved groups its behaviour reads."""
    return resolve(MODE_PARAMS.get(mode, ()), params)


def of(params: dict, cls):
    """The typed group ``cls`` from resolved groups (``Mission.params``,
    ``ArenaInfo.config.params``): its values as resolved, or where the group is absent its
    declared defaults. Raises ParamError where a value is mistyped (the codec rejects such a
    message before anything reads it) or ``params`` is not a map of resolved groups (a flat
    map: resolve it first, NotResolved)."""
    if not isinstance(params, dict) or any(not isinstance(v, dict) for v in params.values()):
        raise NotResolved(f"parameters must be resolved groups by name ({', '.join(GROUPS)}),"
                          f" not {sorted(params)[:6] if isinstance(params, dict) else params!r}"
                          f" (mesh.params.resolve)")
    got = params.get(cls.GROUP)
    return cls() if got is None else parse(cls, got, f"{cls.GROUP}.")


def fill_absent(params):
    """Resolved groups by wire name as a recording made before some of their fields existed
    holds them: each absent field that declares what it ``was`` set to that (the value that
    reproduces the recorded run's behaviour: ``replay-agent`` feeds it to a current agent);
    anything else as it is (the codec checks it). Not a map of groups: returned as it is."""
    if not isinstance(params, dict):
        return params
    out = dict(params)
    for name, got in params.items():
        g = GROUPS.get(name)
        if g is None or not isinstance(got, dict):
            continue
        absent = {f.name: f.metadata["was"] for f in dataclasses.fields(g)
                  if f.name not in got and "was" in f.metadata}
        if absent:
            out[name] = {**got, **absent}
    return out


def override(params: dict, flat: dict, groups) -> dict:
    """Resolved groups with the flat values ``flat`` set over them (an agent's command-line
    ``--consensus wmsr``): every group of ``groups`` that declares a key takes its value, a
    group the mission lacks starts from its defaults. Raises ParamError like ``parse``."""
    out = dict(params)
    for g in groups:
        own = {k: v for k, v in flat.items() if k in names(g)}
        if own or g.GROUP not in out:
            base = out.get(g.GROUP) or {}
            out[g.GROUP] = dataclasses.asdict(parse(g, {**base, **own}))
    return out
