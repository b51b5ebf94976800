"""Fault plans: a seeded schedule of what breaks when, parsed from TOML; pure.

Why: a chaos run must be reproducible and reviewable. A plan says what to break
(``crash | hang | restart | byzantine | radio | fuzz | impostor``; a byzantine fault's
``strategy`` lies about headings, ``fixed | random | drift | collude | position``, about
allocation, ``grab | flip | forge | ghost`` (``ghost`` also lies about its position to fake
progress) with ``bid = "max" | "plausible" | "lock"``, or about
the map, ``invert``), when (``at``: seconds of run
time, the world's simulated clock), and whom (``agents = [..]`` or ``count`` random live
agents, picked with the plan's seed). ``spread`` spreads a fault's victims over
``[at, at + spread]``; ``duration`` is a hang's or a radio fault's length.

    seed = 5
    [[fault]]
    kind = "crash"
    at = 10.0
    count = 4
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field

import numpy as np

from mesh.rng import stream

KINDS = ("crash", "hang", "restart", "byzantine", "radio", "fuzz", "impostor")
HEADING_STRATEGIES = ("fixed", "random", "drift", "collude", "position")   # agent/byzantine.py
ALLOCATION_STRATEGIES = ("grab", "flip", "forge", "squat", "ghost")  # agent/adversary.py: CBBA liars
MAP_STRATEGIES = ("invert",)                               # agent/adversary.py: map liar
STRATEGIES = HEADING_STRATEGIES + ALLOCATION_STRATEGIES + MAP_STRATEGIES
BIDS = ("max", "plausible", "lock")                        # an allocation liar's bid
TARGETS = ("radio_rx", "obs", "mission", "radio_tx", "cmd", "status")


class PlanError(ValueError):
    pass


@dataclass
class Fault:
    kind: str
    at: float
    count: int = 0                      # random live victims (0 with agents = those)
    agents: list[int] | None = None
    spread: float = 0.0                 # s: victims at uniform times in [at, at + spread]
    duration: float = 0.0               # s: hang length (then SIGCONT), radio window
    strategy: str = "fixed"             # byzantine
    bid: str | None = None              # byzantine allocation liar: max | plausible | lock
    value: float | None = None          # byzantine collude target heading (rad)
    agent_args: list[str] = field(default_factory=list)   # extra flags on restart/byzantine
    loss: float = 0.0                   # radio: extra loss probability
    delay_ms: float = 0.0               # radio: extra delay
    range: float = 1.0                  # radio: range multiplier
    region: list[float] | None = None   # radio: [x0, y0, x1, y1]
    partition: bool | None = None       # radio: cut links across the set/region boundary
    messages: int = 100_000             # fuzz: how many
    rate: float = 20_000.0              # fuzz: messages per second
    targets: list[str] = field(default_factory=lambda: list(TARGETS))


@dataclass
class Plan:
    seed: int = 0
    faults: list[Fault] = field(default_factory=list)

    @classmethod
    def load(cls, path: str) -> "Plan":
        with open(path, "rb") as f:
            return parse(tomllib.load(f))


def parse(raw: dict) -> Plan:
    """A Plan from a TOML dict; raises PlanError naming the bad field."""
    known = {"seed", "fault"}
    if set(raw) - known:
        raise PlanError(f"unknown plan keys {sorted(set(raw) - known)}")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int):
        raise PlanError("seed must be an integer")
    names = {f.name for f in dataclasses.fields(Fault)}
    faults = []
    if not isinstance(raw.get("fault", []), list):
        raise PlanError("fault must be a list of [[fault]] tables")
    for k, d in enumerate(raw.get("fault", [])):
        if not isinstance(d, dict):
            raise PlanError(f"fault {k}: expected a table, got {d!r}")
        if set(d) - names:
            raise PlanError(f"fault {k}: unknown keys {sorted(set(d) - names)}")
        try:
            f = Fault(**d)
        except TypeError as e:
            raise PlanError(f"fault {k}: {e}") from None
        check(f, k)
        faults.append(f)
    return Plan(seed=seed, faults=faults)


def check(f: Fault, k: int = 0) -> None:
    def bad(msg):
        raise PlanError(f"fault {k} ({f.kind}): {msg}")
    if f.kind not in KINDS:
        bad(f"kind must be one of {KINDS}")
    if not isinstance(f.at, (int, float)) or not math.isfinite(f.at) or f.at < 0:
        bad("at must be seconds >= 0")
    if f.agents is not None and not all(isinstance(i, int) and 0 <= i < 4096 for i in f.agents):
        bad("agents must be agent ids")
    if f.kind in ("crash", "hang", "restart", "byzantine") and not f.agents and f.count < 1:
        bad("needs agents = [...] or count >= 1")
    if f.kind == "byzantine" and f.strategy not in STRATEGIES:
        bad(f"strategy must be one of {STRATEGIES}")
    if f.bid is not None and (f.kind != "byzantine" or f.strategy not in ALLOCATION_STRATEGIES
                              or f.bid not in BIDS):
        bad(f"bid is for allocation liars ({', '.join(ALLOCATION_STRATEGIES)}), one of {BIDS}")
    if f.kind in ("hang", "radio") and f.duration < 0:
        bad("duration must be >= 0")
    if f.kind == "radio":
        if f.duration <= 0:
            bad("a radio fault needs duration > 0")
        if not 0 <= f.loss <= 1 or f.delay_ms < 0 or not 0 <= f.range <= 10:
            bad("loss in [0, 1], delay_ms >= 0, range (multiplier) in [0, 10]")
        if f.region is not None and len(f.region) != 4:
            bad("region is [x0, y0, x1, y1]")
    if f.kind == "fuzz":
        if not 1 <= f.messages <= 10_000_000 or f.rate <= 0:
            bad("messages in 1..1e7, rate > 0")
        if set(f.targets) - set(TARGETS):
            bad(f"targets must be among {TARGETS}")
    if f.spread < 0:
        bad("spread must be >= 0")


@dataclass
class Step:
    """One scheduled firing of a fault: at run time ``t``, pick ``pick`` random victims
    (or use ``agents``) and inject."""
    t: float
    fault: int
    agents: list[int] | None
    pick: int


def schedule(plan: Plan) -> list[Step]:
    """The plan's firings in time order (victim times drawn from the plan's seed)."""
    steps = []
    for k, f in enumerate(plan.faults):
        rng = stream(plan.seed, "faults", k, "times")
        if f.spread > 0:
            if f.agents:
                for i in f.agents:
                    steps.append(Step(f.at + float(rng.uniform(0, f.spread)), k, [i], 0))
            else:
                for _ in range(f.count):
                    steps.append(Step(f.at + float(rng.uniform(0, f.spread)), k, None, 1))
        else:
            steps.append(Step(f.at, k, list(f.agents) if f.agents else None,
                              0 if f.agents else f.count))
    steps.sort(key=lambda s: (s.t, s.fault))
    return steps


def pick_victims(seed: int, step_no: int, alive: list[int], used: set[int], k: int) -> list[int]:
    """``k`` victims among the live agents not already hit, seeded by plan seed and step."""
    pool = sorted(set(alive) - used)
    if k <= 0 or not pool:
        return []
    rng: np.random.Generator = stream(seed, "faults", "victims", step_no)
    return sorted(int(x) for x in rng.choice(pool, size=min(k, len(pool)), replace=False))
