"""A Foxglove 3-D scene from the arena and the world's truth: walls, obstacles, agents with
their headings, and the radio links that actually carried packets lately (from the broker's
delivery log: losses, partitions and range show as missing links).

Written as ``foxglove.SceneUpdate`` (JSON encoding with Foxglove's JSON Schema), so opening
the recording in Foxglove's 3D panel shows the arena directly. Pure: dicts in, dict out.
"""

from __future__ import annotations

import json
import math

import numpy as np

FRAME = "arena"
WALL = {"r": 0.8, "g": 0.8, "b": 0.8, "a": 1.0}
OBSTACLE = {"r": 0.55, "g": 0.45, "b": 0.35, "a": 1.0}
AGENT = {"r": 0.2, "g": 0.6, "b": 1.0, "a": 1.0}
LINK = {"r": 0.1, "g": 1.0, "b": 0.3, "a": 0.9}
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _time(t: float) -> dict:
    sec = int(math.floor(t))
    return {"sec": sec, "nsec": int(round((t - sec) * 1e9)) % 1_000_000_000}


def _pose(x=0.0, y=0.0, yaw=0.0) -> dict:
    return {"position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def _line(points, color, thickness=0.08, kind=1) -> dict:
    """kind: 0 line strip, 1 line loop, 2 line list."""
    return {"type": kind, "pose": _pose(), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": float(x), "y": float(y), "z": 0.0} for x, y in points],
            "color": color, "colors": [], "indices": []}


def _entity(eid: str, t: float, **prims) -> dict:
    e = {"timestamp": _time(t), "frame_id": FRAME, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
         "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [],
         "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": []}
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
    pairs = np.unique(np.column_stack([np.minimum(s, d), np.maximum(s, d)]), axis=0)
    return [(int(a), int(b)) for a, b in pairs if a != b]


def scene_update(t: float, truth: dict, arena: dict | None, radius: float = 0.25,
                 links: list[tuple[int, int]] | None = None) -> dict:
    """One SceneUpdate: the arena entity (if known), the agents at this truth instant, and a
    line for each pair of agent ids in ``links`` that are both in the truth."""
    entities = []
    if arena is not None:
        w, h = arena["size"]
        lines = [_line([(0, 0), (w, 0), (w, h), (0, h)], WALL, 0.1)]
        lines += [_line(poly, OBSTACLE, 0.12) for poly in arena.get("obstacles", [])]
        entities.append(_entity("arena", t, lines=lines))
        radius = arena.get("radius", radius)
    xs, ys, vxs, vys = truth["x"], truth["y"], truth["vx"], truth["vy"]
    spheres, arrows, texts = [], [], []
    for i, x, y, vx, vy in zip(truth["ids"], xs, ys, vxs, vys):
        yaw = math.atan2(vy, vx)
        spheres.append({"pose": _pose(x, y), "size": {"x": 2 * radius, "y": 2 * radius,
                                                      "z": 2 * radius}, "color": AGENT})
        arrows.append({"pose": _pose(x, y, yaw), "shaft_length": 0.6, "shaft_diameter": 0.06,
                       "head_length": 0.25, "head_diameter": 0.18, "color": AGENT})
        texts.append({"pose": _pose(x, y + 2 * radius), "billboard": True, "font_size": 12.0,
                      "scale_invariant": True, "color": {"r": 1, "g": 1, "b": 1, "a": 1},
                      "text": str(i)})
    lines = []
    at = {i: k for k, i in enumerate(truth["ids"])}
    pts = []
    for a, b in links or ():
        ka, kb = at.get(a), at.get(b)
        if ka is not None and kb is not None:
            pts += [(xs[ka], ys[ka]), (xs[kb], ys[kb])]
    if pts:
        lines.append(_line(pts, LINK, 0.05, kind=2))
    entities.append(_entity("agents", t, spheres=spheres, arrows=arrows, texts=texts,
                            lines=lines))
    return {"deletions": [], "entities": entities}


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
_ARROW = _obj({"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
               "head_diameter": _NUM, "color": _COLOR})
_TEXT = _obj({"pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _NUM,
              "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}})
_ANY = {"type": "array", "items": {"type": "object"}}
_ENTITY = _obj({"timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "lifetime": _TIME, "frame_locked": {"type": "boolean"},
                "metadata": {"type": "array", "items": _obj({"key": {"type": "string"},
                                                             "value": {"type": "string"}})},
                "arrows": {"type": "array", "items": _ARROW}, "cubes": _ANY,
                "spheres": {"type": "array", "items": _SPHERE}, "cylinders": _ANY,
                "lines": {"type": "array", "items": _LINE}, "triangles": _ANY,
                "texts": {"type": "array", "items": _TEXT}, "models": _ANY})
SCHEMA_NAME = "foxglove.SceneUpdate"
SCHEMA = json.dumps({
    "title": SCHEMA_NAME,
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": _obj({"timestamp": _TIME,
                                                      "type": {"type": "integer"},
                                                      "id": {"type": "string"}})},
        "entities": {"type": "array", "items": _ENTITY}},
}).encode()
