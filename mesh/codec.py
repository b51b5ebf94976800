"""A validating msgpack codec: bytes off the bus become typed messages, or a counted rejection.

Nothing from the network is trusted. Every message kind is a compiled typed struct
(``msgspec.Struct``, mesh/messages.py): field names, types, bounds (``msgspec.Meta`` ge/le,
lengths, patterns) and sender ids are checked by msgspec's decoder in C as the bytes are read,
so a packet is decoded and validated in one pass (a few microseconds; a bare msgpack unpack
of the same bytes costs about as much). Parts that keep the shape their readers use (maps
and lists: mechanism payloads, parameter groups, the roster, the config, the summary) are
``Checked`` types: decoded as plain data, then checked against their own typed schema in the
same call. Every failure is a ``CodecError`` carrying a short ``reason`` that callers count
(``Rejections``) and log. It never raises anything else, whatever the bytes.

The fast path only says *that* a message is bad. The reason is worked out on the slow path,
which runs only for rejected messages: msgpack itself (``malformed``), the top level, the
protocol version (``version``), the kind (``kind``), then msgspec's error, whose path names
the failing field, mapped to the same reasons as ever (an undeclared or missing field
``schema``, a wrong type ``type``, NaN or infinity ``nonfinite``, a value, length or size out
of bounds ``range``).

The wire: a msgpack map ``{"k": kind, <fields by name>, "v": protocol}``; positional parts
(points, tasks, pairs) are arrays.
"""

import logging
import math
import re
import sys
import threading
import types
import typing
from typing import Annotated, Any, Literal, Union

import msgpack
import msgspec
from msgspec import Meta, Struct, UnsetType, UNSET, ValidationError

from mesh import PROTOCOL_VERSION

MAX_MESSAGE_BYTES = 256 * 1024
MAX_ID = 4095
MAX_STR = 256
MAX_LIST = 4096
MAX_EXT_DEPTH = 5
MAX_EXT_ITEMS = 4096
MAX_EXT_BYTES = 64 * 1024

REASONS = ("oversize", "malformed", "version", "kind", "schema", "type", "nonfinite",
           "range", "unknown_id", "spoofed", "unauthorized")

log = logging.getLogger("mesh.codec")

__all__ = ["CodecError", "Rejections", "encode", "decode", "take", "to_dict", "kinds",
           "Message", "Record", "Checked", "Free", "num", "integer", "text", "blob", "array",
           "choice", "keyed", "table", "optional_keys", "Positional", "plain", "UNSET", "UnsetType"]


class CodecError(ValueError):
    """A rejected message. ``reason`` is one of ``REASONS``; ``detail`` says what was wrong."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


# ------------------------------------------------------------------ typed values
_BIG = sys.float_info.max          # a bound that keeps out infinity (and NaN, as any bound)


def num(lo: float = -1e9, hi: float = 1e9):
    """A finite float in [lo, hi] (an int on the wire reads as a float)."""
    return Annotated[float, Meta(ge=max(float(lo), -_BIG), le=min(float(hi), _BIG))]


def integer(lo: int = 0, hi: int = 2**53):
    """An int in [lo, hi] (never a bool, never a float; within int64)."""
    return Annotated[int, Meta(ge=max(lo, -2**63), le=min(hi, 2**63 - 1))]


def text(maxlen: int = MAX_STR, pattern: str | None = None):
    """A string of at most ``maxlen`` characters (matching ``pattern`` if given)."""
    if pattern is None:
        return Annotated[str, Meta(max_length=maxlen)]
    return Annotated[str, Meta(max_length=maxlen, pattern=pattern)]


def blob(maxlen: int = MAX_EXT_BYTES):
    """Bytes (msgpack bin) of at most ``maxlen``."""
    return Annotated[bytes, Meta(max_length=maxlen)]


def array(item, maxlen: int = MAX_LIST, minlen: int = 0):
    """A list of ``item`` with ``minlen`` to ``maxlen`` entries."""
    return Annotated[list[item], Meta(min_length=minlen, max_length=maxlen)]


def choice(*names: str):
    """One of a fixed set of strings (anything else is out of range)."""
    return Literal.__getitem__(tuple(names))


def keyed(names, value):
    """A map whose keys are declared (any of ``names``, none required), values of one type."""
    return dict[Literal.__getitem__(tuple(names)), value]


def table(key, value, maxlen: int = MAX_LIST):
    """A map of names to values of one type: a class table by class name, figures by id."""
    return Annotated[dict[key, value], Meta(max_length=maxlen)]


def optional_keys(name: str, **fields) -> type:
    """A map of declared keys, each optional, each with its type (an undeclared key is a
    ``schema`` rejection): a typed ext sub-schema."""
    return msgspec.defstruct(name, [(k, t | UnsetType, UNSET) for k, t in fields.items()],
                             forbid_unknown_fields=True, gc=False,
                             module=_caller_module())


F = num()
ANGLE = num(-1e3, 1e3)
TIME = num(0.0, 1e11)
SEQ = integer(0, 2**53)
AGENT_ID = integer(0, MAX_ID)


# ------------------------------------------------------------------ checked parts
class Checked:
    """A part of a message that keeps the plain shape its readers use (a map or a list) and
    is checked against its typed ``SCHEMA`` as it is decoded. Subclasses mix in ``dict`` or
    ``list``; ``validate`` returns the value as sent, as an instance of the subclass (what
    msgspec's decoder requires of a custom type), or raises ``CodecError``. ``check``
    overrides add what a schema cannot say (cross-field rules)."""

    SCHEMA: Any = None

    @classmethod
    def validate(cls, obj):
        if cls.SCHEMA is not None:
            convert(obj, cls.SCHEMA)
        cls.check(obj)
        return cls(obj)

    @classmethod
    def check(cls, obj) -> None:
        """Rules beyond the schema (raise CodecError)."""


def checked_map(schema, name: str, doc: str = "") -> type:
    """A ``Checked`` dict type with ``schema``."""
    return type(name, (dict, Checked), {"SCHEMA": schema, "__doc__": doc or None,
                                        "__module__": _caller_module()})


def checked_list(schema, name: str, doc: str = "") -> type:
    """A ``Checked`` list type with ``schema``."""
    return type(name, (list, Checked), {"SCHEMA": schema, "__doc__": doc or None,
                                        "__module__": _caller_module()})


def _caller_module(depth: int = 2) -> str:
    return sys._getframe(depth).f_globals.get("__name__", __name__)


class Free(dict, Checked):
    """A bounded free-form map for payloads of no fixed schema (counters, event records,
    control arguments): string keys of at most 64 characters, at most ``MAX_EXT_ITEMS``
    items ``MAX_EXT_DEPTH`` deep, finite numbers, integers within 2**53, bounded strings and
    bytes."""

    @classmethod
    def validate(cls, obj):
        if not isinstance(obj, dict):
            raise CodecError("type", f"must be a map, got {_typename(obj)}")
        if obj:
            _walk_free(obj)
        return cls(obj)


def _walk_free(v: dict) -> None:
    budget = [MAX_EXT_ITEMS]

    def walk(x: Any, depth: int, path: str) -> None:
        budget[0] -= 1
        if budget[0] < 0:
            raise CodecError("range", f"more than {MAX_EXT_ITEMS} items")
        if depth > MAX_EXT_DEPTH:
            raise CodecError("range", f"{path or '$'} nested deeper than {MAX_EXT_DEPTH}")
        if x is None or x is True or x is False:
            return
        t = x.__class__
        if t is int:
            if abs(x) > 2**53:
                raise CodecError("range", f"{path} integer too large")
        elif t is float:
            if not math.isfinite(x):
                raise CodecError("nonfinite", f"{path} is {x}")
        elif t is str:
            if len(x) > MAX_STR * 16:
                raise CodecError("range", f"{path} string too long")
        elif t is bytes:
            if len(x) > MAX_EXT_BYTES:
                raise CodecError("range", f"{path} bytes too long")
        elif t is list:
            for e in x:
                walk(e, depth + 1, path)
        elif t is dict:
            for k, e in x.items():
                if k.__class__ is not str or len(k) > 64:
                    raise CodecError("type", f"{path} has a non-string or long key")
                walk(e, depth + 1, f"{path}.{k}")
        else:
            raise CodecError("type", f"{path} has unsupported type {_typename(x)}")

    walk(v, 0, "")


# ------------------------------------------------------------------ payloads decoded as structs
# The hot payloads (a heartbeat's, a sensor reading's) are decoded straight into their
# structs, with no Python in the loop, then turned into the maps and lists their readers use
# by a converter generated once per struct (``plain``). A struct may say what a schema
# cannot: ``PLAIN_CHECK(plain value)`` raises CodecError, ``PLAIN_AS`` is the map type it
# becomes (a marker that says "checked", e.g. the CBBA payload).
class Positional(Struct, array_like=True, forbid_unknown_fields=True, gc=False):
    """A positional record (``[id, x, y, ...]``): trailing fields that default to ``UNSET``
    may be absent; it becomes a list of the fields present."""


_PLAIN: dict = {}


def plain(tp):
    """The function that turns a decoded value of type ``tp`` into plain data (maps and
    lists, as a reader of the wire uses them), or None where it is plain already."""
    key = tp
    if key in _PLAIN:
        return _PLAIN[key]
    _PLAIN[key] = None                  # (a recursive type reads as plain on the way)
    f = _plain(tp)
    _PLAIN[key] = f
    return f


def _plain(tp):
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return plain(typing.get_args(tp)[0])
    if origin in (Union, types.UnionType):
        inner = [a for a in typing.get_args(tp) if a not in (type(None), UnsetType)]
        f = plain(inner[0]) if len(inner) == 1 else None
        if f is None:
            return None
        return lambda v: v if v is None or v is UNSET else f(v)
    if origin is list:
        f = plain(typing.get_args(tp)[0])
        return None if f is None else (lambda v: [f(x) for x in v])
    if origin is dict:
        f = plain(typing.get_args(tp)[1])
        return None if f is None else (lambda v: {k: f(x) for k, x in v.items()})
    if isinstance(tp, type) and issubclass(tp, Struct):
        return _struct_plain(tp)
    return None


def _unwrap(tp):
    """(the type inside Annotated and Optional / UNSET, whether None is allowed)."""
    nullable = False
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (Union, types.UnionType):
            args = typing.get_args(tp)
            inner = [a for a in args if a not in (type(None), UnsetType)]
            nullable = nullable or type(None) in args
            if len(inner) != 1:
                return tp, nullable
            tp = inner[0]
        else:
            return tp, nullable


def _struct_plain(cls):
    """Generated source: each field read once, converted where its type needs it (a list of
    structs inline), absent (``UNSET``) fields left out."""
    fields = msgspec.structs.fields(cls)
    env = {"UNSET": UNSET, "CHECK": getattr(cls, "PLAIN_CHECK", None),
           "AS": getattr(cls, "PLAIN_AS", dict)}
    positional = cls.__struct_config__.array_like
    required = [f for f in fields if f.default is msgspec.NODEFAULT
                and f.default_factory is msgspec.NODEFAULT]
    lines = ["def conv(s):"]
    exprs = []
    for k, f in enumerate(fields):
        tp, nullable = _unwrap(f.type)
        expr = f"v{k}"
        if typing.get_origin(tp) is list:
            c = plain(typing.get_args(tp)[0])
            if c is not None:
                env[f"c{k}"] = c
                expr = f"[c{k}(x) for x in v{k}]"
        else:
            c = plain(tp)
            if c is not None:
                env[f"c{k}"] = c
                expr = f"c{k}(v{k})"
        if expr != f"v{k}" and nullable:
            expr = f"(None if v{k} is None else {expr})"
        exprs.append(expr)
        lines.append(f"    v{k} = s.{f.name}")
    if positional:
        lines.append(f"    out = [{', '.join(exprs[:len(required)])}]")
        for k in range(len(required), len(fields)):
            lines.append(f"    if v{k} is UNSET:")
            lines.append("        return out" if env["CHECK"] is None else
                         "        CHECK(out)\n        return out")
            lines.append(f"    out.append({exprs[k]})")
    else:
        lines.append("    out = AS()")
        for k, f in enumerate(fields):
            if f in required:
                lines.append(f"    out[{f.encode_name!r}] = {exprs[k]}")
            else:
                lines.append(f"    if v{k} is not UNSET:")
                lines.append(f"        out[{f.encode_name!r}] = {exprs[k]}")
    if env["CHECK"] is not None:
        lines.append("    CHECK(out)")
    lines.append("    return out")
    exec(compile("\n".join(lines) + "\n", f"<plain {cls.__name__}>", "exec"), env)
    return env["conv"]


def _dec_hook(typ, obj):
    if isinstance(typ, type) and issubclass(typ, Checked):
        return typ.validate(obj)
    raise NotImplementedError(f"no decoder for {typ!r}")


_NATIVE = (bytes, bytearray)     # msgpack carries bytes: never read a string as base64


def convert(obj, schema):
    """Check plain data ``obj`` against a typed ``schema`` (msgspec, compiled); returns
    msgspec's typed value, raises ``CodecError`` with the reason."""
    try:
        return msgspec.convert(obj, schema, dec_hook=_dec_hook, builtin_types=_NATIVE)
    except ValidationError as e:      # the detail keeps msgspec's paths (an outer check
        text_ = str(e)                # adds its own): ``_strip`` makes it one
        raise CodecError(_classify(text_, obj), text_) from None


# ------------------------------------------------------------------ messages and records
class _Fields:
    """``cls.FIELDS``: the field names in order (without the protocol's ``v``); computed
    once per class (receivers and the recorder read it per message)."""

    def __init__(self):
        self._by_cls: dict[type, tuple[str, ...]] = {}

    def __get__(self, obj, cls):
        got = self._by_cls.get(cls)
        if got is None:
            got = self._by_cls[cls] = tuple(f for f in cls.__struct_fields__ if f != "v")
        return got


class _Required:
    """``cls.REQUIRED``: the fields without a default (they must be on the wire); computed
    once per class: ``msgspec.structs.fields`` evaluates the type annotations each call,
    which cost the recorder a fifth of its CPU when done per message."""

    def __init__(self):
        self._by_cls: dict[type, frozenset[str]] = {}

    def __get__(self, obj, cls):
        got = self._by_cls.get(cls)
        if got is None:
            got = self._by_cls[cls] = frozenset(
                f.name for f in msgspec.structs.fields(cls)
                if f.default is msgspec.NODEFAULT and f.default_factory is msgspec.NODEFAULT)
        return got


class Record(Struct, frozen=True, forbid_unknown_fields=True, gc=False):
    """A nested typed record (a map with declared fields inside a message): its fields
    with their types; a field with a default may be absent on the wire, one without must be
    there. ``check(name, v)`` validates its wire form (returns it as sent); ``parse(d)``
    builds the typed instance; ``wire()`` is the dict again, absent optional fields (None)
    left out."""

    FIELDS = _Fields()
    REQUIRED = _Required()

    @classmethod
    def check(cls, name: str, v: Any):
        try:
            convert(v, cls)
        except CodecError as e:
            raise CodecError(e.reason, f"{name}: {_strip(e.detail)}") from None
        return v

    @classmethod
    def parse(cls, d: Any, name: str = ""):
        try:
            return convert(d, cls)
        except CodecError as e:
            raise CodecError(e.reason, f"{name or cls.__name__}: {_strip(e.detail)}") from None

    @classmethod
    def field_value(cls, name: str, v: Any, where: str = ""):
        """One field's value checked against its declared type."""
        typ = next(f.type for f in msgspec.structs.fields(cls) if f.name == name)
        try:
            return convert(v, typ)
        except CodecError as e:
            raise CodecError(e.reason, f"{where or name}: {_strip(e.detail)}") from None

    def wire(self) -> dict:
        out = {}
        req = type(self).REQUIRED
        for n in type(self).FIELDS:
            x = getattr(self, n)
            if x is None and n not in req:
                continue
            out[n] = x.wire() if hasattr(x, "wire") else x
        return out


class Message(Struct, kw_only=True, tag_field="k", forbid_unknown_fields=True, gc=False):
    """A wire message kind (``class Heartbeat(Message, tag="hb")`` + ``@message``): its
    fields as declared, ``k`` its kind, ``v`` the protocol (written last)."""
    v: Literal[PROTOCOL_VERSION] = PROTOCOL_VERSION

    FIELDS = _Fields()
    REQUIRED = _Required()

_REGISTRY: dict[str, type] = {}
_DECODERS: dict = {}


def message(cls):
    """Class decorator: register a ``Message`` subclass as its wire kind (its ``tag``)."""
    kind = cls.__struct_config__.tag
    if not isinstance(kind, str):
        raise TypeError(f"{cls.__name__}: a message needs a tag (its kind)")
    if kind in _REGISTRY:
        raise TypeError(f"message kind {kind!r} registered twice")
    cls.KIND = kind
    cls.ID_FIELDS = tuple(getattr(cls, "ID_FIELDS", ()))
    cls.PLAIN = tuple((f.name, c) for f in msgspec.structs.fields(cls)
                      if (c := plain(f.type)) is not None)
    _REGISTRY[kind] = cls
    _DECODERS.clear()
    return cls


def kinds() -> dict[str, type]:
    return dict(_REGISTRY)


def _decoder():
    d = _DECODERS.get(None)
    if d is None:
        d = _DECODERS[None] = msgspec.msgpack.Decoder(Union[tuple(_REGISTRY.values())],
                                                      dec_hook=_dec_hook)
    return d


def _enc_hook(obj):
    """What msgpack always packed and msgspec does not by itself: subclasses of float, int
    and str (a numpy float64 from an array, say) go out as their base type."""
    for base in (float, int, str):
        if isinstance(obj, base):
            return base(obj)
    raise TypeError(f"can not serialize a {_typename(obj)!r} object")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_enc_hook)


def encode(msg: Any) -> bytes:
    """Message -> msgpack bytes (a map with ``k`` kind, the fields and ``v`` version)."""
    return _ENCODER.encode(msg)


def to_dict(msg: Any) -> dict:
    """Message -> plain dict (with ``k``), for JSON logs and recordings."""
    d = {"k": msg.KIND}
    for name in msg.FIELDS:
        d[name] = getattr(msg, name)
    return d


def decode(data: Any, expect: type | tuple[type, ...] | None = None,
           max_id: int | None = None) -> Any:
    """Validate and build a message; raise ``CodecError`` on anything wrong.

    ``expect`` restricts the kind(s) accepted on this topic; ``max_id`` (exclusive) bounds
    every agent id field to the ids this run knows.
    """
    if data.__class__ is not bytes:
        if not isinstance(data, (bytearray, memoryview)):
            raise CodecError("type", f"payload must be bytes, got {_typename(data)}")
        data = bytes(data)
    if len(data) > MAX_MESSAGE_BYTES:
        raise CodecError("oversize", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        msg = _decoder().decode(data)
    except Exception as e:      # msgspec's errors, a hook's, or anything odd: say why
        raise _diagnose(data, expect, e) from None
    cls = msg.__class__
    if expect is not None and cls is not expect and (
            not isinstance(expect, tuple) or cls not in expect):
        raise CodecError("kind", f"kind {cls.KIND!r} not accepted here")
    for name, conv in cls.PLAIN:          # payloads decoded as structs, as their maps
        v = getattr(msg, name)
        if v.__class__ is not dict:       # (an absent payload is its default, a map)
            try:
                setattr(msg, name, conv(v))
            except CodecError as e:
                raise CodecError(e.reason, f"{cls.KIND}: {e.detail} at $.{name}") from None
    if max_id is not None:
        for name in cls.ID_FIELDS:
            ids = getattr(msg, name)
            if ids.__class__ is list:
                if ids and max(ids) >= max_id:
                    raise CodecError("unknown_id", f"{name} has {max(ids)}, not in this run "
                                                   f"(< {max_id})")
            elif ids is not None and ids >= max_id:
                raise CodecError("unknown_id", f"{name}={ids} not in this run (< {max_id})")
    return msg


def take(data: Any, cls, rejections: "Rejections", source: str, *, max_id: int | None = None,
         sender: int | None = None, field: str = "id"):
    """One message off the bus, checked: the message, or None after counting why in
    ``rejections`` (malformed, wrong kind, unknown id, ...; with ``sender``, a message whose
    ``field`` names anyone else is ``spoofed``: the key it came on belongs to ``sender``)."""
    try:
        m = decode(data, expect=cls, max_id=max_id)
    except CodecError as e:
        rejections.reject(e, source)
        return None
    if sender is not None and getattr(m, field) != sender:
        rejections.add("spoofed", f"{cls.KIND} says {field} {getattr(m, field)}", source)
        return None
    return m


# ------------------------------------------------------------------ the slow path: why
def _diagnose(data: bytes, expect, err: Exception) -> CodecError:
    """The reason a message the fast path refused is bad, checked in the order a reader
    would: msgpack, the top level, the protocol version, the kind, then the field msgspec
    named."""
    try:
        d = msgpack.unpackb(data, raw=False, strict_map_key=True,
                            max_str_len=MAX_MESSAGE_BYTES, max_bin_len=MAX_MESSAGE_BYTES,
                            max_array_len=MAX_EXT_ITEMS * 4, max_map_len=MAX_EXT_ITEMS)
    except Exception as e:  # msgpack raises many kinds of errors
        return CodecError("malformed", f"not msgpack: {type(e).__name__}")
    if not isinstance(d, dict):
        return CodecError("malformed", f"top level must be a map, got {_typename(d)}")
    version = d.get("v", PROTOCOL_VERSION)
    if version.__class__ is not int or version != PROTOCOL_VERSION:
        return CodecError("version", f"version {str(version)[:40]!r} != {PROTOCOL_VERSION}")
    kind = d.get("k")
    cls = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if cls is None:
        return CodecError("kind", f"unknown kind {str(kind)[:40]!r}")
    if expect is not None:
        allowed = expect if isinstance(expect, tuple) else (expect,)
        if cls not in allowed:
            return CodecError("kind", f"kind {kind!r} not accepted here")
    if isinstance(err, CodecError):
        return err
    if not isinstance(err, ValidationError):
        return CodecError("malformed", f"{type(err).__name__}: {str(err)[:200]}")
    text_ = str(err)
    return CodecError(_classify(text_, d), f"{kind}: {_strip(text_)}")


_REASON_SET = frozenset(REASONS)
_PATH_TOKEN = re.compile(r"\.([^.\[\]]+)|\[(\d+|\.\.\.)\]")


def _split(text_: str) -> tuple[str, list[tuple[str, bool]]]:
    """msgspec's message: its head and its paths (innermost first), each with whether it
    names a map key rather than a value."""
    parts = text_.split(" - at `")
    paths = []
    for p in parts[1:]:
        key = p.startswith("key` in `")
        if key:
            p = p[len("key` in `"):]
        paths.append((p[:-1] if p.endswith("`") else p, key))
    return parts[0], paths


def _joined(paths: list[tuple[str, bool]]) -> str:
    """One path from the segments (innermost first): ``$.ext`` + ``$.tasks[0]`` ->
    ``$.ext.tasks[0]``."""
    out = "$"
    for p, _ in reversed(paths):
        out += p[1:] if p.startswith("$") else p
    return out


def _strip(text_: str) -> str:
    """msgspec's message as a detail: reason prefixes of nested checks dropped, one path."""
    head, paths = _split(text_)
    while True:
        r, sep, rest = head.partition(": ")
        if sep and r in _REASON_SET:
            head = rest
        else:
            break
    if not paths:
        return head
    key = any(k for _, k in paths[:1])
    return f"{head} at {'a key in ' if key else ''}{_joined(paths)}"


def _classify(text_: str, root: Any) -> str:
    """The reason for msgspec's message ``text_`` about ``root`` (the plain data checked)."""
    head, paths = _split(text_)
    r, sep, _ = head.partition(": ")
    if sep and r in _REASON_SET:                 # a nested check said why already
        return r
    key = bool(paths) and paths[0][1]
    if head.startswith(("Object missing required field", "Object contains unknown field")):
        return "schema"
    if head.startswith("Invalid enum value"):
        return "schema" if key else "range"      # an undeclared key; a value not allowed
    if head.startswith("Invalid value"):         # a message's kind tag
        return "kind"
    if "of at least length" in head or "of at most length" in head:
        return "type"                            # a positional record of another length
    if " of length " in head or "matching regex" in head or "out of range" in head:
        return "range"
    if re.match(r"Expected `[^`]*` [<>]=? ", head):
        return "nonfinite" if any(isinstance(x, float) and not math.isfinite(x)
                                  for x in _at(root, _joined(paths))) else "range"
    if head.startswith("Expected `"):
        return "type"
    return "malformed"


def _at(root: Any, path: str) -> list:
    """The values at a msgspec path (``[...]``: every value of a map)."""
    cur = [root]
    for name, idx in _PATH_TOKEN.findall(path[1:] if path.startswith("$") else path):
        nxt = []
        for c in cur:
            if name:
                if isinstance(c, dict) and name in c:
                    nxt.append(c[name])
            elif idx == "...":
                if isinstance(c, dict):
                    nxt.extend(c.values())
            elif isinstance(c, (list, tuple)) and int(idx) < len(c):
                nxt.append(c[int(idx)])
        cur = nxt
    return cur


def _typename(x: Any) -> str:
    return type(x).__name__


# ------------------------------------------------------------------ counting
class Rejections:
    """Thread-safe counts of rejected messages by reason, with rate-limited logging."""

    def __init__(self, name: str, log_every: int = 1000):
        self.name = name
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self._log_every = log_every
        self._logger = logging.getLogger(name)

    def add(self, reason: str, detail: str = "", source: str = "") -> None:
        with self._lock:
            n = self.counts.get(reason, 0) + 1
            self.counts[reason] = n
        if n == 1 or n % self._log_every == 0:
            self._logger.warning("rejected %s #%d from %s: %s", reason, n, source or "?", detail)

    def reject(self, err: CodecError, source: str = "") -> None:
        self.add(err.reason, err.detail, source)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)
