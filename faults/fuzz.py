"""Malformed payloads for the fuzz flood: every one must be rejected, none may crash anyone.

Why: nothing from the network is trusted (mesh/codec.py). The flood aims at each input of the
agents (``radio_rx``, ``obs``, ``mission``) and of the world (``radio_tx``, ``cmd``,
``status``) with: random bytes, truncated msgpack, non-map tops, wrong version or kind,
unknown or missing fields, wrong types, NaN/inf, out-of-range values, out-of-range and
unknown ids, ids spoofed against the key, and oversize payloads. Each payload is built from a
valid message of the topic's kind and then broken one way, so the flood exercises every
check, not only the msgpack parser. On ``radio_rx`` (where the broker's ``RadioBatch``
arrives) the broken packet travels inside a well-formed batch addressed to the receiver, so
the receiver's per-packet checks are exercised too; bytes that break the whole message
(random, truncated, not a map, oversize) are sent as they are. Pure and seeded: no Zenoh here.
"""

from __future__ import annotations

import math

import msgpack
import numpy as np

from mesh.codec import MAX_ID, MAX_MESSAGE_BYTES, encode
from mesh.messages import Cmd, Heartbeat, Mission, Obs, RadioBatch, Status

CATEGORIES = ("random_bytes", "truncated", "not_a_map", "version", "kind", "wrong_kind",
              "unknown_field", "missing_field", "wrong_type", "nan", "inf", "out_of_range",
              "id_out_of_range", "id_unknown", "spoofed", "oversize")
OVERSIZE_EVERY = 2000        # one oversize payload per this many (they are 300 KB each)
WHOLE_MESSAGE = ("random_bytes", "truncated", "not_a_map", "oversize")


def valid(target: str, i: int, n: int) -> object:
    """A valid message of the kind topic ``target`` of agent ``i`` carries."""
    if target in ("radio_rx", "radio_tx"):
        return Heartbeat(id=i, seq=1, t=1.0, x=1.0, y=1.0, vx=0.1, vy=0.1, heading=0.5)
    if target == "obs":
        return Obs(id=i, seq=1, t=1.0, sim_t=1.0, x=1.0, y=1.0, vx=0.0, vy=0.0,
                   scan=[4.0] * 8, scan_range=4.0, n=n)
    if target == "mission":
        return Mission(id=i, mode="flock", arena=[40.0, 40.0], obstacles=[], goal=None,
                       radius=0.25, vmax=0.5, params={})
    if target == "cmd":
        return Cmd(id=i, seq=1, t=1.0, vx=0.1, vy=0.1)
    if target == "status":
        return Status(id=i, seq=1, t=1.0, neighbours=[], rejected={}, lat_ms=[], heading=0.0)
    raise ValueError(target)


WRONG_KIND = {"radio_rx": "cmd", "radio_tx": "obs", "obs": "hb", "mission": "status",
              "cmd": "hb", "status": "mission"}
NUMBER_FIELD = {"radio_rx": "heading", "radio_tx": "x", "obs": "x", "mission": "vmax",
                "cmd": "vx", "status": "heading"}


def breaks(target: str, i: int, n: int, category: str, rng: np.random.Generator) -> bytes:
    """One payload for topic ``target`` of agent ``i`` broken in the way ``category`` says."""
    if target == "radio_rx" and category not in WHOLE_MESSAGE:
        packet = _broken(target, i, n, category, rng)
        return encode(RadioBatch(seq=1, t=1.0, to=i, pk=[packet], delay=[0.0]))
    return _broken(target, i, n, category, rng)


def _broken(target: str, i: int, n: int, category: str, rng: np.random.Generator) -> bytes:
    base = msgpack.unpackb(encode(valid(target, i, n)), raw=False)
    if category == "random_bytes":
        return rng.bytes(int(rng.integers(1, 200)))
    if category == "truncated":
        b = encode(valid(target, i, n))
        return b[:int(rng.integers(1, len(b) - 1))]
    if category == "not_a_map":
        return msgpack.packb([[1, 2, 3], "x", 7, None, 1.5][int(rng.integers(5))])
    if category == "version":
        base["v"] = 999
    elif category == "kind":
        base["k"] = "no-such-kind"
    elif category == "wrong_kind":
        other = WRONG_KIND[target]
        base = msgpack.unpackb(encode(valid({"cmd": "cmd", "obs": "obs", "hb": "radio_tx",
                                             "status": "status", "mission": "mission"}[other],
                                            i, n)), raw=False)
    elif category == "unknown_field":
        base["evil"] = 1
    elif category == "missing_field":
        del base["id"]
    elif category == "wrong_type":
        base[NUMBER_FIELD[target]] = "not a number"
    elif category == "nan":
        base[NUMBER_FIELD[target]] = math.nan
    elif category == "inf":
        base[NUMBER_FIELD[target]] = -math.inf if rng.random() < 0.5 else math.inf
    elif category == "out_of_range":
        base[NUMBER_FIELD[target]] = 1e12
    elif category == "id_out_of_range":
        base["id"] = int(rng.integers(MAX_ID + 1, 2**31))
    elif category == "id_unknown":
        base["id"] = int(rng.integers(max(n, 1) + 64, MAX_ID + 1))   # valid type, no such agent
    elif category == "spoofed":
        # a valid message that claims the wrong sender: another id for the agent's own
        # topics; for radio_rx, the receiver's own id (nobody else may speak as it)
        base["id"] = i if target == "radio_rx" else (i + 1 + int(rng.integers(max(1, n - 1)))) % max(n, 2)
        if base["id"] == i and target != "radio_rx":
            base["id"] = (i + 1) % MAX_ID
    elif category == "oversize":
        return b"\x00" * (MAX_MESSAGE_BYTES + 1 + int(rng.integers(1000)))
    return msgpack.packb(base, use_bin_type=True)


def corpus(targets, n: int, rng: np.random.Generator, per_key: int = 24):
    """{(target, i): [(category, payload)]}: a pool to cycle through for every input key.
    Oversize payloads are left out (``oversize()`` adds them sparingly)."""
    cats = [c for c in CATEGORIES if c != "oversize"]
    pool = {}
    for target in targets:
        for i in range(n):
            items = []
            for k in range(per_key):
                c = cats[(k + i) % len(cats)] if k < len(cats) else cats[int(rng.integers(len(cats)))]
                items.append((c, breaks(target, i, n, c, rng)))
            pool[(target, i)] = items
    return pool
