"""The team roster: which agent has which class, as one typed struct wherever it travels.

Why: the class table used to exist in two dict shapes (one in the Mission, another in the
summary and ArenaInfo) with a hand-written walker per shape in each reader, so a field a
reader misspelt or a malformed table a forged mission carried came out differently per
reader. Now the world (world/classes.py) builds one ``Roster``; its ``wire()`` form is what
``Mission.roster``, ``ArenaInfo.config.classes`` and the summary's ``classes`` carry (the
shape the summary always had: per class name its agents, colour, speeds, radius, radio
range, payload and capabilities); the codec checks it (``ROSTER``) and every reader
(CBBA and ORCA in the agents, the task judge in mesh/tasks.py, the recorder's scene and
metrics) gets the same ``Roster`` from ``Roster.parse``.
"""

import math
import re
from dataclasses import dataclass
from typing import Any

from mesh.codec import (AGENT_ID, MAX_ID, Checked, CodecError, Record, array, num, table,
                        text)

MAX_CLASSES = 64
MAX_CAPABILITIES = 64
NAME_LEN = 32                    # characters of a class or capability name
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
_COLOUR = re.compile(r"^#[0-9a-fA-F]{6}$")

CLASS_NAME = text(NAME_LEN, _NAME.pattern)   # 1-32 letters, digits, _ or -
COLOUR = text(7, _COLOUR.pattern)            # #rrggbb
SPEED = num(1e-6, 1e3)           # m/s: a class that cannot move bids nothing
BODY = num(1e-6, 99.0)           # m: a body disc (ORCA and the judge divide by nothing else)


class TeamClass(Record):
    """One class of the team and its agents. ``speed`` is the cruise speed it flies and bids
    with, ``max_speed`` its motor's top speed (>= speed), ``payload`` the heaviest task
    weight it can take (None: any), ``capabilities`` what it can do (None: everything, the
    single generalist class)."""
    agents: array(AGENT_ID, maxlen=MAX_ID + 1)
    colour: COLOUR
    speed: SPEED
    max_speed: SPEED
    radius: BODY
    radio_range: num(0.0, 1e6)
    payload: num(0.0, 1e9) | None
    capabilities: array(text(NAME_LEN), maxlen=MAX_CAPABILITIES) | None

    @property
    def payload_limit(self) -> float:
        """The payload as a bound (``math.inf`` for any weight)."""
        return math.inf if self.payload is None else self.payload

    def wire(self) -> dict:
        return {"agents": list(self.agents), "colour": self.colour, "speed": self.speed,
                "max_speed": self.max_speed, "radius": self.radius,
                "radio_range": self.radio_range, "payload": self.payload,
                "capabilities": None if self.capabilities is None else list(self.capabilities)}


class RosterMap(dict, Checked):
    """The codec type of a roster's wire form: class name -> ``TeamClass``, each agent id in
    at most one class, a top speed no slower than the cruise speed."""
    SCHEMA = table(CLASS_NAME, TeamClass, MAX_CLASSES)

    @classmethod
    def check(cls, v) -> None:
        seen: set[int] = set()
        for cname, c in v.items():
            if c["max_speed"] < c["speed"]:
                raise CodecError("range", f"{cname}: max_speed {c['max_speed']} below its "
                                          f"speed {c['speed']}")
            for a in c["agents"]:
                if a in seen:
                    raise CodecError("range", f"agent {a} is in two classes")
                seen.add(a)


ROSTER = RosterMap


def check_roster(d: Any, name: str = "roster") -> dict:
    """A roster's wire form checked (CodecError naming what is wrong), as sent."""
    try:
        return dict(RosterMap.validate(d))
    except CodecError as e:
        raise CodecError(e.reason, f"{name}: {e.detail}") from None


@dataclass(frozen=True)
class Roster:
    """The team: its classes in table order (name, class). Empty = no team of classes (every
    agent has the one body of the run's physics and scenario defaults)."""
    classes: tuple = ()

    @classmethod
    def parse(cls, d: Any, name: str = "roster") -> "Roster":
        """The roster from its wire form (``wire()``); CodecError where it is malformed.
        None or an empty map is the empty roster."""
        if d is None:
            return cls()
        checked = d if isinstance(d, RosterMap) else check_roster(d, name)   # checked once
        return cls(tuple((n, TeamClass(agents=tuple(c["agents"]), colour=c["colour"],
                                       speed=c["speed"], max_speed=c["max_speed"],
                                       radius=c["radius"], radio_range=c["radio_range"],
                                       payload=c["payload"],
                                       capabilities=None if c["capabilities"] is None
                                       else tuple(c["capabilities"])))
                         for n, c in checked.items()))

    def wire(self) -> dict:
        return {n: c.wire() for n, c in self.classes}

    def __bool__(self) -> bool:
        return bool(self.classes)

    def by_agent(self) -> dict[int, tuple[str, TeamClass]]:
        """Agent id -> (class name, class)."""
        return {a: (n, c) for n, c in self.classes for a in c.agents}

    def of(self, agent: int) -> TeamClass | None:
        """Agent ``agent``'s class (None: not in the roster)."""
        for _, c in self.classes:
            if agent in c.agents:
                return c
        return None

    def names(self) -> list[str]:
        return [n for n, _ in self.classes]
