"""What a behaviour sees and what it decides: the one interface between the agent process
shell (agent/node.py) and every behaviour.

A behaviour is a pure step function of the agent's local view. It imports this module and
its mechanisms (pure kernels), nothing of the shell; the shell imports the behaviours only
through the mode table (agent/registry.py). Nothing in a ``View`` is ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.neighbours import NeighbourTable
from mesh import params as P
from mesh.codec import CodecError
from mesh.roster import Roster


@dataclass
class View:
    """Everything an agent may use to decide."""
    id: int
    now: float                      # s, the tick's clock (wall time)
    x: float                        # m, the noisy position fix
    y: float
    vx: float                       # m/s, the noisy velocity
    vy: float
    scan: list                      # m, free distance per ray (world frame)
    scan_range: float               # m
    neighbours: NeighbourTable      # what the radio brought, with report ages
    mission: object                 # mesh.messages.Mission
    rng: np.random.Generator        # this agent's seeded decision stream
    sensed: dict = field(default_factory=dict)   # extra sensor readings (Obs.ext), e.g. tasks
    period: float = 0.05                         # s, this agent's control period


@dataclass
class Decision:
    vx: float                       # m/s, the velocity to fly
    vy: float
    heading: float                  # rad, what the heartbeat broadcasts as the heading
    ext: dict = field(default_factory=dict)    # mechanism payloads for the heartbeat
    est: tuple | None = None        # (x, y, vx, vy) the behaviour's own state estimate, if it
                                    # filters one: the heartbeat then broadcasts it


class Behaviour:
    """The protocol every behaviour implements (with these defaults).

    ``step`` decides one tick; ``report`` adds to the 1 Hz Status (``Status.ext``);
    ``heading`` is the consensus state a restarted agent may seed from its neighbours;
    ``robustness`` is the resilient-consensus report of behaviours that aggregate headings.
    """

    heading: float = 0.0
    robustness: dict | None = None

    def __init__(self, agent_id: int, rng: np.random.Generator | None):
        self.id = agent_id
        self._params: dict = {}
        self._params_src = None
        self._roster: Roster = Roster()
        self._roster_src = None

    def step(self, v: View) -> Decision:
        raise NotImplementedError

    def report(self) -> dict:
        return {}

    adversary = None        # agent.adversary.Adversary of a compromised agent (chaos)

    def compromise(self, adversary) -> None:
        """Chaos: what this behaviour broadcasts of its claims and map goes out as
        ``adversary`` lies it; an allocation liar also stops servicing."""
        self.adversary = adversary

    def params(self, mission, group):
        """This mission's parameters of ``group`` (mesh/params.py), typed once per mission
        message: the group as the world resolved it (``Mission.params``, checked by the codec
        against the group's declared types and ranges), or the group's defaults where the
        mission has none of it (a behaviour the agent flies by its own ``--mode``). A value
        that is mistyped all the same (a mission built in-process, not decoded) falls back to
        the group's defaults; a flat parameter map (not resolved groups) raises NotResolved."""
        if mission is not self._params_src:
            self._params_src = mission
            self._params = {}
        got = self._params.get(group)
        if got is None:
            try:
                got = P.of(mission.params, group)
            except P.ParamError:
                got = group()
            self._params[group] = got
        return got

    def roster(self, mission) -> Roster:
        """The team of classes in this mission (``Mission.roster``, mesh/roster.py), parsed
        once per mission message; empty without a team of classes or where it is malformed
        (the codec rejects such a mission before it reaches a behaviour)."""
        if mission is not self._roster_src:
            self._roster_src = mission
            try:
                self._roster = Roster.parse(getattr(mission, "roster", None))
            except CodecError:
                self._roster = Roster()
        return self._roster
