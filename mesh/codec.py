"""A validating msgpack codec: bytes off the bus become typed messages, or a counted rejection.

Nothing from the network is trusted. ``decode`` checks size, version, kind, field names and
types, finiteness, ranges and sender ids before a message is built; every failure is a
``CodecError`` carrying a short ``reason`` that callers count (``Rejections``) and log. It never
raises anything else, whatever the bytes.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from typing import Any, Callable

import msgpack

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


class CodecError(ValueError):
    """A rejected message. ``reason`` is one of ``REASONS``; ``detail`` says what was wrong."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


# --- field validators: each takes (name, value) and returns the value or raises ----------

def _f(lo: float = -1e9, hi: float = 1e9) -> Callable[[str, Any], float]:
    fast = math.isfinite(lo) and math.isfinite(hi)   # then NaN and inf fail the range test

    def check(name: str, v: Any) -> float:
        if fast and v.__class__ is float and lo <= v <= hi:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CodecError("type", f"{name} must be a number, got {type(v).__name__}")
        v = float(v)
        if not math.isfinite(v):
            raise CodecError("nonfinite", f"{name} is {v}")
        if not lo <= v <= hi:
            raise CodecError("range", f"{name}={v} outside [{lo}, {hi}]")
        return v
    check.shape = ("f", lo, hi) if fast else ("call",)
    return check


def _i(lo: int = 0, hi: int = 2**53) -> Callable[[str, Any], int]:
    def check(name: str, v: Any) -> int:
        if v.__class__ is int and lo <= v <= hi:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            raise CodecError("type", f"{name} must be an int, got {type(v).__name__}")
        if not lo <= v <= hi:
            raise CodecError("range", f"{name}={v} outside [{lo}, {hi}]")
        return v
    check.shape = ("i", lo, hi)
    return check


def _s(maxlen: int = MAX_STR) -> Callable[[str, Any], str]:
    def check(name: str, v: Any) -> str:
        if not isinstance(v, str):
            raise CodecError("type", f"{name} must be a string, got {type(v).__name__}")
        if len(v) > maxlen:
            raise CodecError("range", f"{name} longer than {maxlen}")
        return v
    check.shape = ("s", maxlen)
    return check


def _b(maxlen: int = MAX_EXT_BYTES) -> Callable[[str, Any], bytes]:
    def check(name: str, v: Any) -> bytes:
        if not isinstance(v, (bytes, bytearray)):
            raise CodecError("type", f"{name} must be bytes, got {type(v).__name__}")
        if len(v) > maxlen:
            raise CodecError("range", f"{name} longer than {maxlen} bytes")
        return bytes(v)
    check.shape = ("b", maxlen)
    return check


def _l(item: Callable[[str, Any], Any], maxlen: int = MAX_LIST, minlen: int = 0):
    def check(name: str, v: Any) -> list:
        if not isinstance(v, (list, tuple)):
            raise CodecError("type", f"{name} must be a list, got {type(v).__name__}")
        if not minlen <= len(v) <= maxlen:
            raise CodecError("range", f"{name} has {len(v)} items, expected {minlen}..{maxlen}")
        return [item(name, x) for x in v]
    check.shape = ("l", item, minlen, maxlen)
    return check


def _bool(name: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise CodecError("type", f"{name} must be true or false, got {type(v).__name__}")
    return v


def _tup(*items: Callable[[str, Any], Any]):
    """A fixed-length list whose k-th element has the k-th validator."""
    def check(name: str, v: Any) -> list:
        if not isinstance(v, (list, tuple)) or len(v) != len(items):
            raise CodecError("type", f"{name} must be a list of {len(items)}")
        return [c(name, x) for c, x in zip(items, v)]
    check.shape = ("call",)
    return check


def _keys(schema: dict[str, Callable[[str, Any], Any]]):
    """A map whose keys are declared, each with its validator: an undeclared key or a
    value of the wrong type is a rejection (a typed ``ext``)."""
    def check(name: str, v: Any) -> dict:
        if not isinstance(v, dict):
            raise CodecError("type", f"{name} must be a map, got {type(v).__name__}")
        out = {}
        for k, x in v.items():
            c = schema.get(k) if isinstance(k, str) else None
            if c is None:
                raise CodecError("schema", f"{name} has an undeclared key {k!r}")
            out[k] = c(f"{name}.{k}", x)
        return out
    check.shape = ("call",)
    return check


def _opt(inner: Callable[[str, Any], Any]):
    def check(name: str, v: Any):
        return None if v is None else inner(name, v)
    check.shape = ("call",)
    return check


def _choice(*choices: str):
    """One of a fixed set of strings (anything else is out of range)."""
    allowed = frozenset(choices)

    def check(name: str, v: Any) -> str:
        if not isinstance(v, str):
            raise CodecError("type", f"{name} must be a string, got {type(v).__name__}")
        if v not in allowed:
            raise CodecError("range", f"{name}={v[:40]!r} not one of {sorted(allowed)}")
        return v
    check.shape = ("call",)
    return check


def _map(key: Callable[[str, Any], Any], value: Callable[[str, Any], Any],
         maxlen: int = MAX_LIST):
    """A map of names to values of one type (``key`` checks each name, ``value`` each value):
    a class table by class name, per-agent figures by id."""
    def check(name: str, v: Any) -> dict:
        if not isinstance(v, dict):
            raise CodecError("type", f"{name} must be a map, got {type(v).__name__}")
        if len(v) > maxlen:
            raise CodecError("range", f"{name} has {len(v)} entries, expected at most {maxlen}")
        out = {}
        for k, x in v.items():
            k = key(f"{name} key", k)
            out[k] = value(f"{name}.{k}", x)
        return out
    check.shape = ("call",)
    return check


def struct(**spec: Callable[[str, Any], Any]):
    """Class decorator: a nested typed record (a map inside a message with declared fields,
    each with its validator), declared like a ``message`` and converted the same way.

    The decorated class becomes a frozen dataclass whose fields are ``spec``'s; a field with a
    default may be absent on the wire, one without must be there. ``cls.check`` is the field
    validator (use it in a message's or another struct's spec): it returns the map as a plain
    dict of checked values (what msgpack and a recording's JSON carry), rejects an undeclared
    or missing key (``schema``) and anything a field's validator rejects. ``cls.parse(d)``
    checks and builds an instance (nested structs stay dicts unless the class parses them);
    ``inst.wire()`` is the dict again, absent optional fields (None) left out."""
    def wrap(cls):
        cls = dataclasses.dataclass(frozen=True)(cls)
        fields = dataclasses.fields(cls)
        names = [f.name for f in fields]
        differ = set(names) ^ set(spec)
        if differ:
            raise TypeError(f"{cls.__name__}: spec and fields differ on {sorted(differ)}")
        required = frozenset(f.name for f in fields if f.default is dataclasses.MISSING
                             and f.default_factory is dataclasses.MISSING)

        def check(name: str, v: Any) -> dict:
            if not isinstance(v, dict):
                raise CodecError("type", f"{name} must be a map, got {type(v).__name__}")
            out = {}
            for k, x in v.items():
                c = spec.get(k) if isinstance(k, str) else None
                if c is None:
                    raise CodecError("schema", f"{name} has an undeclared key {str(k)[:40]!r}")
                out[k] = c(f"{name}.{k}", x)
            absent = required - out.keys()
            if absent:
                raise CodecError("schema", f"{name} lacks {sorted(absent)}")
            return out
        check.shape = ("call",)

        def parse(c, d: Any, name: str = ""):
            return c(**check(name or c.__name__, d))

        def wire(self) -> dict:
            out = {}
            for n in names:
                x = getattr(self, n)
                if x is None and n not in required:
                    continue
                out[n] = x.wire() if hasattr(x, "wire") else x
            return out
        cls.SPEC = spec
        cls.FIELDS = tuple(names)
        cls.REQUIRED = required
        cls.check = staticmethod(check)
        if "parse" not in cls.__dict__:         # a class may parse its nested structs itself
            cls.parse = classmethod(parse)
        if "wire" not in cls.__dict__:
            cls.wire = wire
        return cls
    return wrap


def _ext(name: str, v: Any) -> dict:
    """A bounded free-form map for mechanism payloads (bids, map deltas, ...)."""
    if not isinstance(v, dict):
        raise CodecError("type", f"{name} must be a map, got {type(v).__name__}")
    if not v:
        return v
    budget = [MAX_EXT_ITEMS]

    def walk(x: Any, depth: int, path: str) -> Any:
        budget[0] -= 1
        if budget[0] < 0:
            raise CodecError("range", f"{name} has more than {MAX_EXT_ITEMS} items")
        if depth > MAX_EXT_DEPTH:
            raise CodecError("range", f"{path} nested deeper than {MAX_EXT_DEPTH}")
        if x is None or isinstance(x, bool):
            return x
        if isinstance(x, int):
            if abs(x) > 2**53:
                raise CodecError("range", f"{path} integer too large")
            return x
        if isinstance(x, float):
            if not math.isfinite(x):
                raise CodecError("nonfinite", f"{path} is {x}")
            return x
        if isinstance(x, str):
            if len(x) > MAX_STR * 16:
                raise CodecError("range", f"{path} string too long")
            return x
        if isinstance(x, (bytes, bytearray)):
            if len(x) > MAX_EXT_BYTES:
                raise CodecError("range", f"{path} bytes too long")
            return bytes(x)
        if isinstance(x, (list, tuple)):
            return [walk(e, depth + 1, path) for e in x]
        if isinstance(x, dict):
            out = {}
            for k, e in x.items():
                if not isinstance(k, str) or len(k) > 64:
                    raise CodecError("type", f"{path} has a non-string or long key")
                out[k] = walk(e, depth + 1, f"{path}.{k}")
            return out
        raise CodecError("type", f"{path} has unsupported type {type(x).__name__}")

    return walk(v, 0, name)


F = _f()
ANGLE = _f(-1e3, 1e3)
TIME = _f(0.0, 1e11)
SEQ = _i(0, 2**53)
AGENT_ID = _i(0, MAX_ID)

_REGISTRY: dict[str, type] = {}


def message(_kind: str, **spec: Callable[[str, Any], Any]):
    """Class decorator: register a dataclass as wire message ``kind`` with per-field checks."""
    def wrap(cls):
        cls = dataclasses.dataclass(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        missing = set(names) ^ set(spec)
        if missing:
            raise TypeError(f"{cls.__name__}: spec and fields differ on {sorted(missing)}")
        required = {f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
        cls.KIND = _kind
        cls.SPEC = spec
        cls.FIELDS = tuple(names)
        cls.REQUIRED = frozenset(required)
        cls.FAST = _compile_fast(cls, names, spec)
        if _kind in _REGISTRY:
            raise TypeError(f"message kind {_kind!r} registered twice")
        _REGISTRY[_kind] = cls
        return cls
    return wrap


def _compile_fast(cls, names, spec):
    """A fast path for the common case, generated once per message class: every field
    present, each of exactly the expected type and in range, checked inline. It accepts a
    subset of what the per-field checks accept (never more) and returns None for anything
    else, which ``decode`` then runs through the precise checks for the exact reason."""
    env: dict = {"cls": cls, "CodecError": CodecError}
    body = [f"    if len(d) != {len(names)}: return None", "    try:"]
    body += [f"        v{k} = d[{n!r}]" for k, n in enumerate(names)]
    body += ["    except KeyError:", "        return None"]
    for k, n in enumerate(names):
        shape = getattr(spec[n], "shape", ("call",))
        v = f"v{k}"
        if shape[0] == "f":
            body.append(f"    if {v}.__class__ is not float or not ({shape[1]!r} <= {v} <= "
                        f"{shape[2]!r}): return None")
        elif shape[0] == "i":
            body.append(f"    if {v}.__class__ is not int or not ({shape[1]!r} <= {v} <= "
                        f"{shape[2]!r}): return None")
        elif shape[0] == "l" and getattr(shape[1], "shape", ("call",))[0] in ("f", "i", "b"):
            item = shape[1].shape
            body.append(f"    if {v}.__class__ is not list or not ({shape[2]} <= len({v}) <= "
                        f"{shape[3]}): return None")
            if item[0] == "b":
                body.append(f"    for e in {v}:")
                body.append(f"        if e.__class__ is not bytes or len(e) > {item[1]}: "
                            "return None")
            else:
                typ = "float" if item[0] == "f" else "int"
                body.append(f"    for e in {v}:")
                body.append(f"        if e.__class__ is not {typ} or not ({item[1]!r} <= e <= "
                            f"{item[2]!r}): return None")
        else:                             # maps, strings, optionals: the field's own check
            env[f"C{k}"] = spec[n]
            body.append("    try:")
            body.append(f"        {v} = C{k}({n!r}, {v})")
            body.append("    except CodecError:")
            body.append("        return None")
    body.append(f"    return cls({', '.join(f'v{k}' for k in range(len(names)))})")
    src = "def fast(d):\n" + "\n".join(body) + "\n"
    exec(compile(src, f"<fast decode {cls.__name__}>", "exec"), env)
    return env["fast"]


def kinds() -> dict[str, type]:
    return dict(_REGISTRY)


def encode(msg: Any) -> bytes:
    """Message -> msgpack bytes (a map with ``v`` version and ``k`` kind)."""
    d = {"v": PROTOCOL_VERSION, "k": msg.KIND}
    for name in msg.FIELDS:
        d[name] = getattr(msg, name)
    return msgpack.packb(d, use_bin_type=True)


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
    try:
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise CodecError("type", f"payload must be bytes, got {type(data).__name__}")
        if len(data) > MAX_MESSAGE_BYTES:
            raise CodecError("oversize", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
        try:
            d = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True,
                                max_str_len=MAX_MESSAGE_BYTES, max_bin_len=MAX_MESSAGE_BYTES,
                                max_array_len=MAX_EXT_ITEMS * 4, max_map_len=MAX_EXT_ITEMS)
        except Exception as e:  # msgpack raises many kinds of errors
            raise CodecError("malformed", f"not msgpack: {type(e).__name__}") from None
        if not isinstance(d, dict):
            raise CodecError("malformed", f"top level must be a map, got {type(d).__name__}")
        version = d.pop("v", None)
        if version != PROTOCOL_VERSION:
            raise CodecError("version", f"version {version!r} != {PROTOCOL_VERSION}")
        kind = d.pop("k", None)
        cls = _REGISTRY.get(kind) if isinstance(kind, str) else None
        if cls is None:
            raise CodecError("kind", f"unknown kind {kind!r}")
        if expect is not None:
            allowed = expect if isinstance(expect, tuple) else (expect,)
            if cls not in allowed:
                raise CodecError("kind", f"kind {kind!r} not accepted here")
        msg = cls.FAST(d)
        if msg is None:                 # something unusual: the precise checks say what
            fields = {}
            spec = cls.SPEC
            for name, value in d.items():
                check = spec.get(name) if isinstance(name, str) else None
                if check is None:
                    raise CodecError("schema", f"unknown field {name!r} in {kind}")
                fields[name] = check(name, value)
            absent = cls.REQUIRED - fields.keys()
            if absent:
                raise CodecError("schema", f"{kind} lacks {sorted(absent)}")
            msg = cls(**fields)
        if max_id is not None:
            for name in getattr(cls, "ID_FIELDS", ()):
                ids = getattr(msg, name)
                for i in (ids if isinstance(ids, list) else [ids]):
                    if i is not None and i >= max_id:
                        raise CodecError("unknown_id", f"{name}={i} not in this run (< {max_id})")
        return msg
    except CodecError:
        raise
    except Exception as e:  # last line of defence: never let odd input escape as a crash
        raise CodecError("malformed", f"{type(e).__name__}: {e}") from None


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
