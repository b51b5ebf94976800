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

from mesh import params as P
from mesh.codec import MAX_LIST, Checked, CodecError, Record, array, integer, num, text
from mesh.roster import ROSTER, Roster

POINT = array(num(), maxlen=2, minlen=2)
POLYGON = array(POINT, maxlen=64, minlen=3)
POS = num(0.0, 1e9)


class RunSection(Record):
    """How the run was started (world/config.py ``RunConfig``)."""
    agents: integer(1, 4096)
    duration: POS | None
    seed: integer(-2**63, 2**63)
    run: text(64)
    rate: POS
    spawn: bool
    start_timeout: POS
    summary: text(4096) | None
    progress: bool
    python: text(4096)
    agent_args: array(text(4096), maxlen=256)
    agent_nice: integer(-40, 40)
    log_dir: text(4096)
    agent_cpu_quota: num(0.0, 4096.0) = 0.0
    sensor_phases: text(16) = "sync"        # a recording from before phases: all at the tick


class ScenarioSection(Record):
    """The scenario as the run used it (world/config.py ``Scenario``, its ``[params]``
    resolved into ``RunConfig.params`` and its ``[[class]]`` tables into the roster)."""
    name: text(256)
    description: text(4096)
    arena: POINT
    spawn: array(num(), maxlen=4, minlen=4)
    obstacles: array(POLYGON, maxlen=256)
    mode: text(32)
    speed: POS
    radio_range: POS
    eta: POS
    goal: POINT | None
    grant_map: bool
    duration: POS | None
    layout: text(32)
    reference_agents: integer(0, 4096)


class PhysicsSection(Record):
    """The physics of every body (world/config.py ``PhysicsConfig``)."""
    hz: POS
    radius: POS
    mass: POS
    drag: POS
    tau: POS
    accel_max: POS
    speed_max: POS
    gps_sigma: POS
    vel_sigma: POS
    scan_rays: integer(0, 360)
    scan_range: POS


class RadioSection(Record):
    """The radio channel (world/config.py ``RadioConfig``; ``ranges`` per sender in a team
    of classes, empty otherwise)."""
    range: POS
    base_loss: num(0.0, 1.0)
    edge_loss: num(0.0, 1.0)
    delay_ms: POS
    jitter_ms: POS
    model: text(32)
    ranges: array(POS, maxlen=MAX_LIST)


SECTIONS = {"run": RunSection, "scenario": ScenarioSection, "physics": PhysicsSection,
            "radio": RadioSection}


class RunConfig(Record):
    """``ArenaInfo.config``: the sections, the protocol version the world spoke, every
    parameter group resolved (by wire name) and the roster (absent without a team of
    classes). ``parse`` builds the typed view: sections as their structs, ``params`` as the
    typed groups, ``classes`` as a ``Roster``."""
    run: RunSection
    scenario: ScenarioSection
    physics: PhysicsSection
    radio: RadioSection
    protocol: integer(0, 2**16)
    params: P.RESOLVED_PARAMS
    classes: ROSTER | None = None

    @classmethod
    def parse(cls, d, name: str = "config") -> "RunConfig":
        """The typed config from its wire form; CodecError where anything is malformed."""
        c = Record.parse.__func__(cls, d, name)
        try:
            groups = {g: P.parse(P.GROUPS[g], v, f"{name}.params.{g}.")
                      for g, v in c.params.items()}
        except P.ParamError as e:         # the codec checked the values: this cannot happen
            raise CodecError("range", str(e)) from None
        return cls(run=c.run, scenario=c.scenario, physics=c.physics, radio=c.radio,
                   protocol=c.protocol, params=groups,
                   classes=Roster.parse(c.classes))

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


class RunConfigMap(dict, Checked):
    """The codec type of ``ArenaInfo.config``: a ``RunConfig``'s wire form, as sent."""
    SCHEMA = RunConfig


RUN_CONFIG = RunConfigMap
