"""The run's resolved configuration as ``ArenaInfo.config`` carries it: typed sections.

Why: the recorder and ``learn`` re-score a run from its recording. When they read its config
as a free map and re-supplied every missing value by hand (``p.get("task_sense_r", 3.0)``),
a default of theirs could differ from the world's and nobody would notice. Now the world
sends what it resolved: its run, scenario, physics and radio settings (``RunSection``,
``ScenarioSection``, ``PhysicsSection``, ``RadioSection``: the fields of world/config.py's
dataclasses, a test keeps them equal), every parameter group resolved (``params``: the
groups of mesh/params.py by wire name, each field present) and the team roster
(``classes``, mesh/roster.py). ``RunConfig.parse`` gives the typed view readers use
(``cfg.group(TaskParams)``, ``cfg.scenario.speed``, ``cfg.roster``); nothing in it is a
default a reader chose.
"""

from __future__ import annotations

from mesh import params as P
from mesh.codec import (MAX_LIST, CodecError, _bool, _f, _i, _l, _opt, _s, struct)
from mesh.roster import ROSTER, Roster

POINT = _l(_f(), maxlen=2, minlen=2)
POLYGON = _l(POINT, maxlen=64, minlen=3)
POS = _f(0.0, 1e9)


@struct(agents=_i(1, 4096), duration=_opt(POS), seed=_i(-2**63, 2**63), run=_s(64), rate=POS,
        spawn=_bool, start_timeout=POS, summary=_opt(_s(4096)), progress=_bool,
        python=_s(4096), agent_args=_l(_s(4096), maxlen=256), agent_nice=_i(-40, 40),
        log_dir=_s(4096), agent_cpu_quota=_f(0.0, 4096.0))
class RunSection:
    """How the run was started (world/config.py ``RunConfig``)."""
    agents: int
    duration: float | None
    seed: int
    run: str
    rate: float
    spawn: bool
    start_timeout: float
    summary: str | None
    progress: bool
    python: str
    agent_args: list
    agent_nice: int
    log_dir: str
    agent_cpu_quota: float = 0.0


@struct(name=_s(256), description=_s(4096), arena=POINT, spawn=_l(_f(), maxlen=4, minlen=4),
        obstacles=_l(POLYGON, maxlen=256), mode=_s(32), speed=POS, radio_range=POS, eta=POS,
        goal=_opt(POINT), grant_map=_bool, duration=_opt(POS), layout=_s(32),
        reference_agents=_i(0, 4096))
class ScenarioSection:
    """The scenario as the run used it (world/config.py ``Scenario``, its ``[params]``
    resolved into ``RunConfig.params`` and its ``[[class]]`` tables into the roster)."""
    name: str
    description: str
    arena: list
    spawn: list
    obstacles: list
    mode: str
    speed: float
    radio_range: float
    eta: float
    goal: list | None
    grant_map: bool
    duration: float | None
    layout: str
    reference_agents: int


@struct(hz=POS, radius=POS, mass=POS, drag=POS, tau=POS, accel_max=POS, speed_max=POS,
        gps_sigma=POS, vel_sigma=POS, scan_rays=_i(0, 360), scan_range=POS)
class PhysicsSection:
    """The physics of every body (world/config.py ``PhysicsConfig``)."""
    hz: float
    radius: float
    mass: float
    drag: float
    tau: float
    accel_max: float
    speed_max: float
    gps_sigma: float
    vel_sigma: float
    scan_rays: int
    scan_range: float


@struct(range=POS, base_loss=_f(0.0, 1.0), edge_loss=_f(0.0, 1.0), delay_ms=POS,
        jitter_ms=POS, model=_s(32), ranges=_l(POS, maxlen=MAX_LIST))
class RadioSection:
    """The radio channel (world/config.py ``RadioConfig``; ``ranges`` per sender in a team
    of classes, empty otherwise)."""
    range: float
    base_loss: float
    edge_loss: float
    delay_ms: float
    jitter_ms: float
    model: str
    ranges: list


SECTIONS = {"run": RunSection, "scenario": ScenarioSection, "physics": PhysicsSection,
            "radio": RadioSection}


@struct(run=RunSection.check, scenario=ScenarioSection.check, physics=PhysicsSection.check,
        radio=RadioSection.check, protocol=_i(0, 2**16), params=P.RESOLVED_PARAMS,
        classes=_opt(ROSTER))
class RunConfig:
    """``ArenaInfo.config``: the sections, the protocol version the world spoke, every
    parameter group resolved (by wire name) and the roster (absent without a team of
    classes). ``parse`` builds the typed view: sections as their structs, ``params`` as the
    typed groups, ``classes`` as a ``Roster``."""
    run: RunSection
    scenario: ScenarioSection
    physics: PhysicsSection
    radio: RadioSection
    protocol: int
    params: dict
    classes: Roster | None = None

    @classmethod
    def parse(cls, d, name: str = "config") -> "RunConfig":
        """The typed config from its wire form; CodecError where anything is malformed."""
        c = cls.check(name, d)
        try:
            groups = {g: P.parse(P.GROUPS[g], v, f"{name}.params.{g}.")
                      for g, v in c["params"].items()}
        except P.ParamError as e:         # the codec checked the values: this cannot happen
            raise CodecError("range", str(e)) from None
        return cls(run=RunSection(**c["run"]), scenario=ScenarioSection(**c["scenario"]),
                   physics=PhysicsSection(**c["physics"]), radio=RadioSection(**c["radio"]),
                   protocol=c["protocol"], params=groups,
                   classes=Roster.parse(c.get("classes")))

    def wire(self) -> dict:
        out = {k: getattr(self, k).wire() for k in SECTIONS}
        out["protocol"] = self.protocol
        out["params"] = {g: {f: getattr(v, f) for f in P.names(type(v))}
                         for g, v in self.params.items()}
        if self.classes:
            out["classes"] = self.classes.wire()
        return out

    def group(self, cls):
        """The resolved group ``cls`` (mesh/params.py) the run used. KeyError where the
        recording's config has none of it (the world sends every group)."""
        got = self.params.get(cls.GROUP)
        if got is None:
            raise KeyError(f"the run's config has no parameter group {cls.GROUP!r}")
        return got

    @property
    def roster(self) -> Roster:
        return self.classes or Roster()


RUN_CONFIG = RunConfig.check
