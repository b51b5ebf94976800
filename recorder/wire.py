"""Bus messages <-> MCAP JSON channels: which channel a key belongs to, its JSON Schema, and
the lossless conversion both ways.

Foxglove cannot show msgpack, so every decoded message is written as ``json`` with a
``jsonschema`` schema generated from its dataclass in ``mesh.messages``. One channel per key
family: the numeric chunks of a key are the agent id, not part of the family
(``swarm/r/agent/3/obs`` -> ``/agent/obs`` with ``agent`` = 3). Bytes become
``{"base64": ...}`` and come back as bytes, so ``to_wire(from_wire(x))`` re-encodes a message
exactly as ``mesh.codec.encode`` produced it.
"""

from __future__ import annotations

import base64
import json
import re
import typing

import msgpack
import msgspec
import orjson

import mesh.messages  # noqa: F401  (registers every message kind with the codec)
from mesh import PROTOCOL_VERSION
from mesh.codec import MAX_MESSAGE_BYTES, Checked, CodecError, encode, kinds

_KINDS = kinds()
_FIELDS = {k: frozenset(c.FIELDS) for k, c in _KINDS.items()}

RAW_TOPIC = "/raw"          # undecodable messages, kept byte for byte
ALIVE_TOPIC = "/alive"      # liveliness changes (agent up / down)
SCENE_TOPIC = "/scene"      # foxglove.SceneUpdate built from truth (+ /scene/arena, ...)

# channels whose ``seq`` counts one sender's messages (gap accounting): topic -> the field
# that names the sender (None: the one process that publishes it). A gap in /radio/log is a
# set of deliveries nobody can tell any more; /radio/rx is never recorded (Keys.unrecorded).
SEQ_STREAMS = {"/radio/tx": "id", "/agent/cmd": "id", "/agent/status": "id",
               "/agent/obs": "id", "/world/truth": None, "/radio/log": None,
               "/radio/stats": None}
# Obs carry the world's tick number, not a count of the agent's own readings: an agent that
# joins late starts above 1 (no gap), and one that was down for a while jumps (the census
# starts a new stretch after its liveliness went down: nothing was sent to it meanwhile).
NOT_FROM_ONE = {"/agent/obs"}
# the faults process numbers its control requests and its fault events in one sequence
FAULTS_STREAM = "/faults"


def seq_stream(topic: str, fields: dict) -> tuple[str, object, bool] | None:
    """``(stream, sender, numbered from 1)`` of a message whose ``seq`` counts its sender's
    messages, or None when it does not."""
    rule = SEQ_STREAMS.get(topic, "")
    if rule != "":          # the publisher is the key's id where a message says another
        sender = fields.get("key_id", fields.get(rule)) if rule else None
        return topic, sender, topic not in NOT_FROM_ONE
    if topic == "/faults/event":
        return FAULTS_STREAM, "faults", True
    if topic.startswith("/control/"):
        origin = fields.get("origin")
        if origin == "faults":
            return FAULTS_STREAM, "faults", True
        return topic, origin if isinstance(origin, str) else None, True
    return None


def family(key: str, run_prefix: str) -> tuple[str, int | None, str]:
    """``(topic, numeric id in the key or None, the rest of the key)`` for one bus key."""
    rest = key[len(run_prefix):] if key.startswith(run_prefix) else key
    parts = [p for p in rest.split("/") if p]
    ident = None
    named = []
    for p in parts:
        if p.isdigit() and ident is None:
            ident = int(p)
        else:
            named.append(p)
    return "/" + "/".join(named), ident, rest


def structural_decode(data: bytes) -> tuple[type, dict]:
    """``(message class, fields)`` of a bus message, checking its structure only: msgpack,
    protocol version, known kind, known field names, required fields present. Values are
    kept as sent (receivers validate them; a replay must feed them the same values), which
    makes this about twice as fast as ``mesh.codec.decode``. Raises ``CodecError``."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise CodecError("oversize", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        d = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as e:
        raise CodecError("malformed", f"not msgpack: {type(e).__name__}") from None
    if not isinstance(d, dict):
        raise CodecError("malformed", "top level must be a map")
    if d.pop("v", None) != PROTOCOL_VERSION:
        raise CodecError("version", "wrong or missing protocol version")
    kind = d.pop("k", None)
    cls = _KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise CodecError("kind", f"unknown kind {str(kind)[:40]!r}")
    spec = _FIELDS[kind]
    for name in d:
        if name not in spec:
            raise CodecError("schema", f"unknown field {str(name)[:40]!r} in {kind}")
    if not cls.REQUIRED <= d.keys():
        raise CodecError("schema", f"{kind} lacks {sorted(cls.REQUIRED - d.keys())}")
    return cls, d


# a non-finite float in msgpack: float64 (0xcb) or float32 (0xca) with every exponent bit set.
# A match can also be other bytes that look so (then the exact path decides); no non-finite
# float escapes it.
_NONFINITE = re.compile(rb"\xcb[\x7f\xff][\xf0-\xff]|\xca[\x7f\xff][\x80-\xff]")


def fields_json(cls, fields: dict, extra: dict | None = None, raw: bytes | None = None) -> bytes:
    """JSON of a structurally decoded message, like ``message_json``. ValueError if a value
    cannot be JSON (NaN, infinity): the caller keeps such a message raw. ``raw`` (the
    message's msgpack bytes) lets a message that holds no non-finite float take orjson, about
    8x the standard encoder; bytes or odd keys make orjson refuse, and the exact path runs."""
    d = {"k": cls.KIND, **fields}
    if extra:
        d.update(extra)
    if raw is not None and _NONFINITE.search(raw) is None:
        try:
            return orjson.dumps(d)
        except TypeError:       # bytes, non-str keys, huge ints: the exact path below
            pass
    try:
        return _dumps(d)
    except TypeError:       # bytes somewhere
        return _dumps(_jsonable(d))


def _dumps(d) -> bytes:
    return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


def scene_json(d: dict) -> bytes:
    """The recorder's own scene updates (built from validated truth) as JSON."""
    return orjson.dumps(d, option=orjson.OPT_SERIALIZE_NUMPY)


def _jsonable(x):
    if isinstance(x, (bytes, bytearray, memoryview)):
        return {"base64": base64.b64encode(bytes(x)).decode("ascii")}
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _unjson(x):
    if isinstance(x, dict):
        if len(x) == 1 and "base64" in x and isinstance(x["base64"], str):
            return base64.b64decode(x["base64"])
        return {k: _unjson(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_unjson(v) for v in x]
    return x


def message_json(msg, extra: dict | None = None) -> bytes:
    """A decoded message as JSON bytes (with ``k`` = kind, plus ``extra`` fields)."""
    d = {"k": msg.KIND}
    for name in msg.FIELDS:
        d[name] = getattr(msg, name)
    if extra:
        d.update(extra)
    try:
        return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()
    except TypeError:       # bytes somewhere (ext payloads, replay steps)
        return json.dumps(_jsonable(d), separators=(",", ":"), allow_nan=False).encode()


def from_json(data: bytes) -> dict:
    return _unjson(json.loads(data))


def to_wire(d: dict) -> bytes | None:
    """JSON dict (as written by ``message_json``) back to the msgpack bytes of the message."""
    cls = kinds().get(d.get("k"))
    if cls is None:
        return None
    fields = {f: d[f] for f in cls.FIELDS if f in d}
    return encode(cls(**fields))


_BASE64 = {"type": "object", "properties": {"base64": {"type": "string",
                                                     "contentEncoding": "base64"}}}
_SCALARS = {float: {"type": "number"}, int: {"type": "integer"}, str: {"type": "string"},
            bool: {"type": "boolean"}, bytes: _BASE64}


def _json_type(t) -> dict:
    """The JSON Schema of a message field's type (as its JSON in a recording holds it)."""
    if typing.get_origin(t) is typing.Annotated:
        t = typing.get_args(t)[0]
    origin = typing.get_origin(t)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        opts = [a for a in typing.get_args(t) if a is not type(None)]
        base = _json_type(opts[0]) if len(opts) == 1 else {}
        return {"anyOf": [base, {"type": "null"}]} if len(opts) < len(typing.get_args(t)) \
            else base
    if origin is typing.Literal:
        vals = typing.get_args(t)
        return {"type": "integer" if all(isinstance(v, int) for v in vals) else "string"}
    if t in _SCALARS:
        return dict(_SCALARS[t])
    if origin in (list, tuple) or (isinstance(t, type) and issubclass(t, list)):
        return {"type": "array"}
    if origin is dict or (isinstance(t, type) and (issubclass(t, (dict, msgspec.Struct))
                                                   or issubclass(t, Checked))):
        return {"type": "object"}
    return {}


def json_schema(cls, extra: dict | None = None) -> bytes:
    """A JSON Schema for message class ``cls`` from its declared field types."""
    props = {"k": {"type": "string", "const": cls.KIND}}
    for f in msgspec.structs.fields(cls):
        if f.name == "v":
            continue
        props[f.name] = _json_type(f.type)
    for name, spec in (extra or {}).items():
        props[name] = spec
    schema = {"title": f"swarm.{cls.__name__}", "description": (cls.__doc__ or "").strip(),
              "type": "object", "properties": props,
              "required": ["k"] + sorted(cls.REQUIRED)}
    return json.dumps(schema).encode()


RAW_SCHEMA = json.dumps({
    "title": "swarm.Raw", "type": "object",
    "description": "A message the codec rejected (or one of no known kind), kept byte for byte",
    "properties": {"key": {"type": "string"}, "reason": {"type": "string"},
                   "detail": {"type": "string"},
                   "data": {"type": "string", "contentEncoding": "base64"}}}).encode()

ALIVE_SCHEMA = json.dumps({
    "title": "swarm.Alive", "type": "object",
    "description": "A liveliness token appeared (up) or disappeared (down)",
    "properties": {"key": {"type": "string"}, "agent": {"type": ["integer", "null"]},
                   "event": {"type": "string", "enum": ["up", "down"]}}}).encode()
