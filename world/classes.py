"""Agent classes: what body, sensors and radio each agent of a heterogeneous team has.

Why: a mixed team (fast small scouts, slow heavy lifters) is only real if every place a body
exists uses its own class: physics (radius, mass, speed and acceleration limits), the radio
(per-sender range, so links can be asymmetric), the task sensor, the judge, the recorder's
scene and the summary. A scenario names its classes in ``[[class]]`` tables; without any,
one class built from the physics and scenario defaults keeps every run as it was.

Agents are given the team's roster in their Mission (``Mission.roster``: per class its
agents and what allocation and avoidance need of it, ``mesh/roster.py``), from which each
reads its own class and the claim checks bound a neighbour's bids by its class's top speed.
The same struct is the summary's ``classes`` and ``ArenaInfo.config.classes``. The world,
never the agent, decides who has which body.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from mesh.roster import Roster as TeamRoster, TeamClass

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
_COLOUR = re.compile(r"^#[0-9a-fA-F]{6}$")


@dataclass(frozen=True)
class AgentClassSpec:
    """One ``[[class]]`` table. ``None`` fields take the run's default (physics config,
    scenario speed / radio range, the task sensor radius of ``[params]``)."""
    name: str = "generalist"
    count: int = 0                      # agents of this class for the reference swarm size
    radius: float | None = None         # m, body disc
    mass: float | None = None           # kg
    max_speed: float | None = None      # m/s, the motor's speed limit
    accel: float | None = None          # m/s^2, the motor's acceleration limit
    speed: float | None = None          # m/s, cruise speed the agent flies and bids with
    task_sense_r: float | None = None   # m, task sensor radius
    radio_range: float | None = None    # m, how far its broadcasts reach
    payload: float | None = None        # heaviest task weight it can carry (None: any)
    capabilities: tuple[str, ...] | None = None   # None: every capability (a generalist)
    colour: str = ""                    # "#rrggbb" in the recorder's scene ("" = palette)


@dataclass(frozen=True)
class ResolvedClass:
    """A class with every default filled in (what the world and the agents use)."""
    name: str
    radius: float
    mass: float
    max_speed: float
    accel: float
    speed: float
    task_sense_r: float
    radio_range: float
    payload: float                      # math.inf: any weight
    capabilities: tuple[str, ...] | None
    colour: str


_FLOATS = ("radius", "mass", "max_speed", "accel", "speed", "task_sense_r", "radio_range",
           "payload")


def parse_classes(raw, where: str = "") -> list[AgentClassSpec]:
    """``[[class]]`` tables -> specs; SystemExit naming the bad key or value."""
    if raw is None:
        return []
    if not isinstance(raw, list) or not all(isinstance(c, dict) for c in raw):
        raise SystemExit(f"{where}: [[class]] must be tables")
    known = set(AgentClassSpec.__dataclass_fields__)
    out, names = [], set()
    for c in raw:
        unknown = set(c) - known
        if unknown:
            raise SystemExit(f"{where}: unknown [[class]] keys {sorted(unknown)}; known: "
                             f"{', '.join(sorted(known))}")
        name = c.get("name", "")
        if not isinstance(name, str) or not _NAME.match(name):
            raise SystemExit(f"{where}: [[class]] name must be 1-32 letters, digits, _ or -, "
                             f"starting with a letter; got {name!r}")
        if name in names:
            raise SystemExit(f"{where}: [[class]] name {name!r} given twice")
        names.add(name)
        count = c.get("count", 0)
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise SystemExit(f"{where}: class {name}: count must be an integer >= 0, "
                             f"got {count!r}")
        kw = {}
        for k in _FLOATS:
            if k in c:
                v = c[k]
                if (not isinstance(v, (int, float)) or isinstance(v, bool)
                        or not math.isfinite(v) or v < 0 or (v == 0 and k != "payload")):
                    raise SystemExit(f"{where}: class {name}: {k} must be a positive number, "
                                     f"got {v!r}")
                kw[k] = float(v)
        caps = c.get("capabilities")
        if caps is not None:
            if (not isinstance(caps, list)
                    or not all(isinstance(x, str) and 0 < len(x) <= 32 for x in caps)):
                raise SystemExit(f"{where}: class {name}: capabilities must be a list of "
                                 f"names (1-32 characters), got {caps!r}")
            caps = tuple(sorted(set(caps)))
        colour = c.get("colour", "")
        if not isinstance(colour, str) or (colour and not _COLOUR.match(colour)):
            raise SystemExit(f"{where}: class {name}: colour must be \"#rrggbb\", got {colour!r}")
        out.append(AgentClassSpec(name=name, count=count, capabilities=caps, colour=colour, **kw))
    if out and sum(c.count for c in out) == 0:
        raise SystemExit(f"{where}: [[class]] counts are all 0")
    return out


def split_counts(counts: list[int], n: int) -> list[int]:
    """Agents per class for a swarm of n: the counts as given when they sum to n, else
    scaled to n by largest remainder (ties to the earlier class), so ``--agents`` other than
    the scenario's own size keeps the mix."""
    total = sum(counts)
    if total == n:
        return list(counts)
    exact = [c * n / total for c in counts]
    out = [int(math.floor(e)) for e in exact]
    rest = sorted(range(len(counts)), key=lambda k: (-(exact[k] - out[k]), k))
    for k in rest[:n - sum(out)]:
        out[k] += 1
    return out


class Roster:
    """Who has which class: ids ``0..n-1`` are handed out class by class, in table order."""

    def __init__(self, specs: list[AgentClassSpec], n: int, phys, sc, task_sense_r: float):
        self.declared = bool(specs)        # False: no [[class]] tables, every run as before
        if not specs:
            specs = [AgentClassSpec()]
            counts = [n]
        else:
            counts = split_counts([c.count for c in specs], n)
        self.classes = [self._resolve(s, k, phys, sc, task_sense_r)
                        for k, s in enumerate(specs)]
        self.class_of: list[int] = [k for k, c in enumerate(counts) for _ in range(c)]
        self.counts = counts

    @staticmethod
    def _resolve(s: AgentClassSpec, k: int, phys, sc, task_sense_r: float) -> ResolvedClass:
        d = lambda v, default: default if v is None else v       # noqa: E731
        max_speed = d(s.max_speed, phys.speed_max)
        return ResolvedClass(
            name=s.name, radius=d(s.radius, phys.radius), mass=d(s.mass, phys.mass),
            max_speed=max_speed, accel=d(s.accel, phys.accel_max),
            speed=min(d(s.speed, sc.speed), max_speed),
            task_sense_r=d(s.task_sense_r, task_sense_r),
            radio_range=d(s.radio_range, sc.radio_range), payload=d(s.payload, math.inf),
            capabilities=s.capabilities, colour=s.colour or PALETTE[k % len(PALETTE)])

    def of(self, i: int) -> ResolvedClass:
        return self.classes[self.class_of[i]] if 0 <= i < len(self.class_of) else self.classes[0]

    def name_of(self, i: int) -> str:
        return self.of(i).name

    def radio_ranges(self) -> list[float]:
        """Per agent id, how far its broadcasts reach (empty without [[class]] tables: the
        radio's own range, as before)."""
        return [] if not self.declared else [self.of(i).radio_range for i in range(len(self.class_of))]

    def struct(self) -> TeamRoster:
        """The roster as the wire carries it (mesh/roster.py): in every agent's Mission, in
        ArenaInfo's config and as the summary's ``classes``. Empty without [[class]]
        tables."""
        if not self.declared:
            return TeamRoster()
        return TeamRoster(tuple(
            (c.name, TeamClass(agents=tuple(i for i, k in enumerate(self.class_of) if k == j),
                               colour=c.colour, speed=c.speed, max_speed=c.max_speed,
                               radius=c.radius, radio_range=c.radio_range,
                               payload=None if math.isinf(c.payload) else c.payload,
                               capabilities=c.capabilities))
            for j, c in enumerate(self.classes)))

    def describe(self) -> dict:
        """The summary's ``classes`` (the struct's wire form): per class its agents, colour,
        speeds, radius, radio range, payload and capabilities."""
        return self.struct().wire()


def roster_for(sc, phys, n: int) -> Roster:
    """The roster of a run: the scenario's classes for n agents (the task sensor radius of
    ``[params]`` is the default sensor of a class that names none)."""
    from mesh.params import parse
    from world.params import TaskParams
    return Roster(list(sc.classes), n, phys, sc, parse(TaskParams, sc.params).task_sense_r)
