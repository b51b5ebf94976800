"""Reading recordings made with protocol 2: the wire before the typed config, roster and
mission parameters, turned into today's shapes at one place.

(Protocol 3 recordings need nothing here but what every recording of today's shape needs,
``fill_config`` and ``fill_mission``: a parameter field added after the recording was made
reads as the value its declaration says the code before it behaved as. Protocol 4 changed
the wire, to compiled structs and a radio batch with its packets' header, not what a
recording holds, which is each message's fields as JSON and never a radio batch: those are
rebuilt from the broadcasts and the broker's log with today's header. ``SAME_AS_TODAY`` are
the protocols read as they are.)

Protocol 2's ``ArenaInfo.config`` carried the run's settings and the scenario's own
``[params]`` (only the keys the scenario set), its ``Mission.params`` the same flat map with
the agent's class and the roster in another shape (``{"table": [...], "of": [...]}``). A
reader of such a recording gets the same typed ``RunConfig`` as of a new one: the groups
resolved from the recorded ``[params]`` by their declarations (mesh/params.py: the
defaults the world itself used, never a number written here), the roster parsed from the
table the summary always had. A Mission is rewritten into today's wire (``replay-agent``
feeds it to a current agent). A config section field the world of that recording did not
have yet is None in the typed view (no reader of these recordings reads one).
"""

from __future__ import annotations

import dataclasses
import logging
import math

from mesh import PROTOCOL_VERSION
from mesh import params as P
from mesh.codec import CodecError
from mesh.roster import Roster
from mesh.runconfig import SECTIONS, RunConfig

OLD = 2                     # the protocol these readers translate
SAME_AS_TODAY = (3, PROTOCOL_VERSION)       # recordings of these hold what today's do
log = logging.getLogger("recorder.legacy")


def is_legacy(config) -> bool:
    """Is this ``ArenaInfo.config`` (as recorded) in protocol 2's shape?"""
    return isinstance(config, dict) and config.get("protocol") == OLD


RETIRED = {3: ("policy",)}   # parameter groups a protocol had that today's behaviours lack


def _without_retired(config):
    """A protocol 3 config read as today's: the velocity policy's parameter group (its
    behaviour is gone) is dropped, with a note in the log; nothing else changes."""
    gone = RETIRED.get(config.get("protocol")) if isinstance(config, dict) else None
    params = config.get("params") if gone else None
    if not isinstance(params, dict) or not any(g in params for g in gone):
        return config
    log.info("protocol %s config: retired parameter groups dropped: %s",
             config.get("protocol"), [g for g in gone if g in params])
    return {**config, "params": {k: v for k, v in params.items() if k not in gone}}


def run_config(config) -> RunConfig:
    """The typed config of a recording's ``ArenaInfo.config``, of today's protocol or of
    protocol 2; CodecError where it is neither."""
    if not is_legacy(config):
        return RunConfig.parse(fill_config(_without_retired(config)))
    if not isinstance(config.get("scenario"), dict):
        raise CodecError("schema", "a protocol 2 config without its scenario")
    sections = {k: _section(cls, config.get(k), k) for k, cls in SECTIONS.items()}
    sc = config["scenario"]
    flat = {"eta": sc.get("eta"), "speed": sc.get("speed"), **(sc.get("params") or {})}
    groups = {}
    for g in P.GROUPS.values():
        try:
            groups[g.GROUP] = P.parse(g, flat)
        except P.ParamError as e:       # a value today's declaration no longer allows
            log.warning("protocol 2 config: group %s not resolved: %s", g.GROUP, e)
    try:
        roster = Roster.parse(config.get("classes"))
    except CodecError as e:
        log.warning("protocol 2 config: class table unreadable: %s", e)
        roster = Roster()
    return RunConfig(protocol=OLD, params=groups, classes=roster or None, **sections)


def fill_config(config):
    """A config of protocol 3 or later with the parameter fields added since it was
    recorded set to what they were before (mesh/params.py ``fill_absent``)."""
    if not isinstance(config, dict) or not isinstance(config.get("params"), dict):
        return config
    return {**config, "params": P.fill_absent(config["params"])}


def fill_mission(fields: dict) -> dict:
    """A Mission of protocol 3 or later, its groups' fields added since it was recorded
    set to what they were before (``fill_absent``): what a current agent flies the
    recorded run's behaviour by."""
    if not isinstance(fields, dict):
        return fields
    return {**fields, "params": P.fill_absent(fields.get("params") or {})}


def _section(cls, d, name: str):
    """A config section from what the recording has of it: present fields checked against
    their declared types, absent ones None."""
    d = d if isinstance(d, dict) else {}
    vals = {}
    for f in cls.FIELDS:
        vals[f] = cls.field_value(f, d[f], f"config.{name}.{f}") if f in d else None
    return cls(**vals)


def mission(fields: dict) -> dict:
    """A protocol 2 Mission's fields as today's wire carries them: the flat ``params``
    resolved into the groups of its mode (a mistyped value falls back to its group's
    defaults, as agents of protocol 2 read it), the roster from ``params.classes``."""
    out = dict(fields)
    flat = dict(fields.get("params") or {})
    wire_roster = flat.pop("classes", None)
    flat.pop("class", None)
    groups = {}
    for g in P.MODE_PARAMS.get(fields.get("mode"), ()):
        try:
            groups[g.GROUP] = dataclasses.asdict(P.parse(g, flat))
        except P.ParamError:
            groups[g.GROUP] = dataclasses.asdict(g())
    out["params"] = groups
    out["roster"] = roster_of_table(wire_roster)
    return out


def roster_of_table(d) -> dict:
    """Protocol 2's Mission roster (``{"table": [class...], "of": [class per id]}``) in
    today's shape (``mesh.roster``); empty where there is none or it is malformed."""
    if not isinstance(d, dict) or not isinstance(d.get("table"), list) \
            or not isinstance(d.get("of"), list):
        return {}
    out = {}
    try:
        for k, c in enumerate(d["table"]):
            payload = c["payload"]
            out[str(c["name"])] = {
                "agents": [i for i, j in enumerate(d["of"]) if j == k],
                "colour": c["colour"], "speed": c["speed"],
                "max_speed": max(c["max_speed"], c["speed"]), "radius": c["radius"],
                "radio_range": c["radio_range"],
                "payload": None if not isinstance(payload, (int, float)) or payload < 0
                or not math.isfinite(payload) else payload,
                "capabilities": c["capabilities"]}
        Roster.parse(out)
    except (KeyError, TypeError, ValueError, CodecError):
        return {}
    return out
