"""A Foxglove 3-D scene of a run: the arena, the agents in their own colours with their ids
and headings, the radio links that actually carried packets lately (from the broker's
delivery log: losses, partitions and range show as missing links), the mission's tasks
(claimed by whom, serviced by whom), truth coverage, and fault events.

Written as ``foxglove.SceneUpdate`` (JSON encoding with Foxglove's JSON Schema) on a few
topics, so each can be switched on and off in Foxglove's 3D panel and each survives a seek
(Foxglove re-reads the last message of every topic):

  /scene/arena     walls, obstacles and the avoidance goals, once (it never changes)
  /scene           agents and radio links, every 0.1 s of truth
  /scene/tasks     one disc per task in its claimant's / servicer's colour, on change
  /scene/coverage  the swept cells, at most once a second
  /scene/faults    a red ring and a label on each fault event's agents (5 s each)

``SceneBuilder`` folds the run (``recorder/mission.py``) and says what to publish after
each message; the recorder writes it into the MCAP file and ``recorder live`` serves the
same over Foxglove's WebSocket protocol. ``agent_rgb`` gives the colours ``render`` uses
too. Pure: dicts in, dicts out.
"""

from __future__ import annotations

import collections
import json
import math

import numpy as np

from mesh.roster import Roster
from recorder.mission import TOPICS as STATE_TOPICS
from recorder.mission import MissionState, fault_label

FRAME = "arena"
TOPIC = "/scene"
ARENA_TOPIC = "/scene/arena"
TASKS_TOPIC = "/scene/tasks"
COVERAGE_TOPIC = "/scene/coverage"
FAULTS_TOPIC = "/scene/faults"
MARKER_R = 0.25         # m: how big an agent is drawn before the arena says its body size
TOPICS = (ARENA_TOPIC, TOPIC, TASKS_TOPIC, COVERAGE_TOPIC, FAULTS_TOPIC)
WALL = {"r": 0.8, "g": 0.8, "b": 0.8, "a": 1.0}
OBSTACLE = {"r": 0.55, "g": 0.45, "b": 0.35, "a": 1.0}
GOAL = {"r": 0.8, "g": 0.8, "b": 0.8, "a": 0.6}
LINK = {"r": 1.0, "g": 1.0, "b": 0.2, "a": 0.95}
COVERED = {"r": 0.3, "g": 0.7, "b": 1.0, "a": 0.22}
OPEN_TASK = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.8}
FAULT = {"r": 1.0, "g": 0.15, "b": 0.15, "a": 1.0}
WHITE = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
FAULT_LIFETIME_S = 5.0

# one colour per agent id (cycling past 16), distinct on Foxglove's dark background and on a
# white page alike; ``render`` draws with the same
PALETTE = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6",
           "#bfef45", "#469990", "#9a6324", "#ffe119", "#800000", "#808000", "#dcbeff",
           "#fabed4", "#a9a9a9")


def agent_hex(i: int) -> str:
    return PALETTE[int(i) % len(PALETTE)]


def agent_rgb(i: int) -> tuple[float, float, float]:
    h = agent_hex(i)
    return tuple(int(h[k:k + 2], 16) / 255.0 for k in (1, 3, 5))


def _color(i: int, a: float = 1.0) -> dict:
    r, g, b = agent_rgb(i)
    return {"r": r, "g": g, "b": b, "a": a}


def _time(t: float) -> dict:
    sec = int(math.floor(t))
    return {"sec": sec, "nsec": int(round((t - sec) * 1e9)) % 1_000_000_000}


def _dur(s: float) -> dict:
    return {"sec": int(s), "nsec": int(round((s - int(s)) * 1e9))}


def _pose(x=0.0, y=0.0, yaw=0.0, z=0.0) -> dict:
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def _line(points, color, thickness=0.08, kind=1) -> dict:
    """kind: 0 line strip, 1 line loop, 2 line list."""
    return {"type": kind, "pose": _pose(), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": float(x), "y": float(y), "z": 0.0} for x, y in points],
            "color": color, "colors": [], "indices": []}


def _text(x, y, text, color, size=12.0, z=0.0) -> dict:
    return {"pose": _pose(x, y, z=z), "billboard": True, "font_size": size,
            "scale_invariant": True, "color": color, "text": text}


def _circle(x, y, r, n=24):
    return [(x + r * math.cos(2 * math.pi * k / n), y + r * math.sin(2 * math.pi * k / n))
            for k in range(n)]


def _entity(eid: str, t: float, lifetime: float = 0.0, metadata=None, **prims) -> dict:
    e = {"timestamp": _time(t), "frame_id": FRAME, "id": eid, "lifetime": _dur(lifetime),
         "frame_locked": False, "metadata": metadata or [], "arrows": [], "cubes": [],
         "spheres": [], "cylinders": [], "lines": [], "triangles": [], "texts": [],
         "models": []}
    e.update(prims)
    return e


def heard_pairs(srcs: list[list[int]], dsts: list[list[int]]) -> list[tuple[int, int]]:
    """Agent id pairs (a < b) that exchanged at least one packet, either way, in these
    radio-log columns (one list per log message)."""
    if not srcs or len(srcs) != len(dsts):
        return []
    s = np.concatenate([np.asarray(x, dtype=np.int64) for x in srcs])
    d = np.concatenate([np.asarray(x, dtype=np.int64) for x in dsts])
    if not len(s) or len(s) != len(d):
        return []
    lo, hi = np.minimum(s, d), np.maximum(s, d)
    keep = lo != hi
    lo, hi = lo[keep], hi[keep]
    if not len(lo):
        return []
    base, span = int(lo.min()), int(hi.max() - lo.min()) + 1    # one sort of int64 codes,
    codes = np.unique((lo - base) * span + (hi - base))         # ~8x a row-wise unique
    return [(int(c // span) + base, int(c % span) + base) for c in codes]


def arena_update(t: float, arena: dict) -> dict:
    """The static scene: walls, obstacles and (avoidance scenarios) each agent's goal."""
    w, h = arena["size"]
    lines = [_line([(0, 0), (w, 0), (w, h), (0, h)], WALL, 0.1)]
    lines += [_line(poly, OBSTACLE, 0.12) for poly in arena["obstacles"]]
    texts = []
    for i, g in enumerate(arena.get("goals") or []):
        if g:
            x, y = float(g[0]), float(g[1])
            lines.append(_line([(x - 0.2, y - 0.2), (x + 0.2, y + 0.2), (x - 0.2, y + 0.2),
                                (x + 0.2, y - 0.2)], _color(i, 0.8), 0.04, kind=2))
    return {"deletions": [], "entities": [_entity("arena", t, lines=lines, texts=texts)]}


def class_bodies(roster: Roster) -> dict[int, tuple[dict, float, str]]:
    """Per agent id of a team of classes (the roster of ArenaInfo's config,
    ``mesh.roster``): (its class colour, body radius, class name). Empty for a run without
    classes (each agent then keeps its own colour)."""
    out = {}
    for name, c in roster.classes:
        h = c.colour.lstrip("#")
        r, g, b = (int(h[k:k + 2], 16) / 255.0 for k in (0, 2, 4))
        for a in c.agents:
            out[a] = ({"r": r, "g": g, "b": b, "a": 1.0}, c.radius, name)
    return out


def scene_update(t: float, truth: dict, arena: dict | None = None,
                 links: list[tuple[int, int]] | None = None,
                 phases: dict | None = None) -> dict:
    """One update of the agents at this truth instant (each in its colour at the run's body
    radius, or its class's colour and body size in a team of classes, with its id and,
    where it reports one, its phase) and a line for each pair of agent ids in ``links``
    that are both in the truth. ``arena``: ``MissionState.arena`` (its ``radius`` and
    ``roster``); before the first ArenaInfo the body size is unknown and each agent is
    drawn as a marker of ``MARKER_R``."""
    radius = arena["radius"] if arena is not None else MARKER_R
    bodies = class_bodies(arena["roster"]) if arena is not None and "roster" in arena else {}
    xs, ys, vxs, vys = truth["x"], truth["y"], truth["vx"], truth["vy"]
    spheres, arrows, texts = [], [], []
    for i, x, y, vx, vy in zip(truth["ids"], xs, ys, vxs, vys):
        yaw = math.atan2(vy, vx)
        c, r, _ = bodies.get(i, (_color(i), radius, ""))
        spheres.append({"pose": _pose(x, y), "size": {"x": 2 * r, "y": 2 * r,
                                                      "z": 2 * r}, "color": c})
        arrows.append({"pose": _pose(x, y, yaw), "shaft_length": 0.6, "shaft_diameter": 0.06,
                       "head_length": 0.25, "head_diameter": 0.18, "color": c})
        ph = (phases or {}).get(i)
        texts.append(_text(x, y + 2 * r, f"{i} {ph}" if ph else str(i), c))
    lines = []
    at = {i: k for k, i in enumerate(truth["ids"])}
    pts = []
    for a, b in links or ():
        ka, kb = at.get(a), at.get(b)
        if ka is not None and kb is not None:
            pts += [(xs[ka], ys[ka]), (xs[kb], ys[kb])]
    if pts:
        lines.append(_line(pts, LINK, 0.07, kind=2))
    return {"deletions": [], "entities": [_entity("agents", t, spheres=spheres, arrows=arrows,
                                                  texts=texts, lines=lines)]}


def tasks_update(t: float, tasks: list[dict]) -> dict:
    """A disc per task: grey while nobody claims it, its claimant's colour (faint) once
    claimed, its servicer's colour once serviced; a label says which."""
    cyl, texts = [], []
    for k in tasks:
        if k["by"] is not None:
            c, label = _color(k["by"]), f"t{k['id']} done by {k['by']} at {k['at']:.1f}s"
            if k["double"]:
                label += " (twice)"
        elif k["claimants"]:
            c = _color(k["claimants"][0], 0.45)
            label = f"t{k['id']} -> {','.join(map(str, k['claimants']))}"
        else:
            c, label = OPEN_TASK, f"t{k['id']}"
        cyl.append({"pose": _pose(k["x"], k["y"], z=-0.02), "size": {"x": 0.6, "y": 0.6,
                                                                    "z": 0.04},
                    "bottom_scale": 1.0, "top_scale": 1.0, "color": c})
        texts.append(_text(k["x"], k["y"] - 0.45, label, WHITE if k["by"] is None else c, 10.0))
    return {"deletions": [], "entities": [_entity("tasks", t, cylinders=cyl, texts=texts)]}


def coverage_update(t: float, runs: list[tuple[float, float, float, float]],
                    fraction: float | None) -> dict:
    """The swept cells as one translucent triangle list (two triangles per run of a row)."""
    pts = []
    for x0, y0, x1, y1 in runs:
        for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y0), (x1, y1), (x0, y1)):
            pts.append({"x": round(x, 3), "y": round(y, 3), "z": -0.05})
    tri = [{"pose": _pose(), "points": pts, "color": COVERED, "colors": [], "indices": []}]
    meta = [{"key": "covered", "value": f"{fraction:.3f}"}] if fraction is not None else []
    return {"deletions": [], "entities": [_entity("coverage", t, metadata=meta,
                                                  triangles=tri if pts else [])]}


def fault_update(t: float, seq: int, label: str, where: list[tuple[int, float, float]],
                 lifetime: float = FAULT_LIFETIME_S) -> dict:
    """A red ring and a label at each agent a fault event names (for ``lifetime`` s)."""
    lines = [_line(_circle(x, y, 0.6), FAULT, 0.06) for _, x, y in where]
    texts = [_text(x, y - 0.9, f"{label} {i}", FAULT, 13.0) for i, x, y in where]
    return {"deletions": [], "entities": [_entity(f"fault-{seq}", t, lifetime, lines=lines,
                                                  texts=texts)]}


class SceneBuilder:
    """The scene of a run, message by message: ``feed`` returns the ``(topic, update)``
    pairs to publish after this message (none for most). ``latest`` keeps the last update
    of each topic, for a viewer that subscribes late."""

    TOPICS = STATE_TOPICS | {"/radio/log"}

    def __init__(self, every: float = 0.1, slow_every: float = 1.0, links_s: float = 0.3):
        self.state = MissionState()
        self.every = every
        self.slow_every = slow_every
        self.links_ns = int(links_s * 1e9)
        self._links: collections.deque = collections.deque()    # (receive ns, src, dst)
        self._last = -1e18
        self._last_slow = -1e18
        self._pending: set = set()
        self._faults_done = 0
        self._alive_done = 0
        self.latest: dict[str, dict] = {}

    def feed(self, topic: str, t_ns: int, f: dict) -> list[tuple[str, dict]]:
        if topic == "/radio/log":
            src, dst = f.get("src"), f.get("dst")
            if isinstance(src, list) and isinstance(dst, list) and len(src) == len(dst):
                self._links.append((t_ns, src, dst))
            while self._links and self._links[0][0] < t_ns - self.links_ns:
                self._links.popleft()
            return []
        st = self.state
        st.feed(topic, f)
        self._pending |= st.take()
        out = []
        if "arena" in self._pending and st.arena is not None:
            self._pending.discard("arena")
            out.append((ARENA_TOPIC, arena_update(float(f.get("t", 0.0)), st.arena)))
        if "faults" in self._pending:
            self._pending.discard("faults")
            out += self._fault_updates()
        if topic == "/world/truth":
            t = float(f.get("t", 0.0))
            if st.sim_t - self._last >= self.every - 1e-9:
                self._last = st.sim_t
                links = heard_pairs([s for _, s, _ in self._links],
                                    [d for _, _, d in self._links])
                out.append((TOPIC, scene_update(t, f, st.arena, links=links,
                                                phases=st.phase)))
            if st.sim_t - self._last_slow >= self.slow_every - 1e-9:
                self._last_slow = st.sim_t
                if st.board is not None and ("tasks" in self._pending or
                                             TASKS_TOPIC not in self.latest):
                    out.append((TASKS_TOPIC, tasks_update(t, st.task_states())))
                if st.cov is not None and ("coverage" in self._pending or
                                           COVERAGE_TOPIC not in self.latest):
                    out.append((COVERAGE_TOPIC, coverage_update(t, st.covered_runs(),
                                                                st.covered_fraction())))
                self._pending -= {"tasks", "coverage"}
        for tp, upd in out:
            self.latest[tp] = upd
        return out

    def _fault_updates(self) -> list[tuple[str, dict]]:
        st, out = self.state, []
        for _, ev in st.faults[self._faults_done:]:
            agents = [i for i in ev.get("agents") or [] if isinstance(i, int)]
            where = [(i, *st.pos[i]) for i in agents if i in st.pos]
            out.append((FAULTS_TOPIC, fault_update(float(ev.get("t") or st.wall_t),
                                                   int(ev.get("seq") or 0), fault_label(ev),
                                                   where)))
        self._faults_done = len(st.faults)
        for _, i, up in st.alive_log[self._alive_done:]:
            if not up and i in st.pos:
                out.append((FAULTS_TOPIC, fault_update(st.wall_t, -1 - i, "down",
                                                       [(i, *st.pos[i])])))
        self._alive_done = len(st.alive_log)
        return out


def _obj(props: dict, required=None) -> dict:
    return {"type": "object", "properties": props, **({"required": required} if required else {})}


_NUM = {"type": "number"}
_VEC3 = _obj({"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj({"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_TIME = _obj({"sec": {"type": "integer"}, "nsec": {"type": "integer"}})
_POINT = _VEC3
_LINE = _obj({"type": {"type": "integer", "enum": [0, 1, 2]}, "pose": _POSE, "thickness": _NUM,
              "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": _POINT},
              "color": _COLOR, "colors": {"type": "array", "items": _COLOR},
              "indices": {"type": "array", "items": {"type": "integer"}}})
_SPHERE = _obj({"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CUBE = _SPHERE
_CYLINDER = _obj({"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM,
                  "color": _COLOR})
_TRIANGLES = _obj({"pose": _POSE, "points": {"type": "array", "items": _POINT},
                   "color": _COLOR, "colors": {"type": "array", "items": _COLOR},
                   "indices": {"type": "array", "items": {"type": "integer"}}})
_ARROW = _obj({"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
               "head_diameter": _NUM, "color": _COLOR})
_TEXT = _obj({"pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _NUM,
              "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}})
_ANY = {"type": "array", "items": {"type": "object"}}
_ENTITY = _obj({"timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "lifetime": _TIME, "frame_locked": {"type": "boolean"},
                "metadata": {"type": "array", "items": _obj({"key": {"type": "string"},
                                                             "value": {"type": "string"}})},
                "arrows": {"type": "array", "items": _ARROW},
                "cubes": {"type": "array", "items": _CUBE},
                "spheres": {"type": "array", "items": _SPHERE},
                "cylinders": {"type": "array", "items": _CYLINDER},
                "lines": {"type": "array", "items": _LINE},
                "triangles": {"type": "array", "items": _TRIANGLES},
                "texts": {"type": "array", "items": _TEXT}, "models": _ANY})
SCHEMA_NAME = "foxglove.SceneUpdate"
SCHEMA_DICT = {
    "title": SCHEMA_NAME,
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": _obj({"timestamp": _TIME,
                                                      "type": {"type": "integer"},
                                                      "id": {"type": "string"}})},
        "entities": {"type": "array", "items": _ENTITY}},
}
SCHEMA = json.dumps(SCHEMA_DICT).encode()
