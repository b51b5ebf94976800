"""The plugins' bus facade without a network: the same interface as the Zenoh shell's
(world/node.py: ``Bus``: ``subscribe``, ``tap``, ``take``, ``pump``, ``publish``), with the
in-process swarm publishing on it directly.

Messages to a ``subscribe`` handler are queued and delivered decoded and checked when the
runner pumps (the main thread, as in the shell); a ``tap`` keeps raw bytes in a ring the
plugin drains itself. Key expressions match as Zenoh's do: ``*`` is one chunk, ``**`` any
number of chunks.
"""

from __future__ import annotations

import collections

from mesh.codec import Rejections, encode, take
from mesh.keys import Keys


def matches(expr: str, key: str) -> bool:
    """Whether the concrete ``key`` is in the key expression ``expr``."""
    return _match(expr.split("/"), key.split("/"))


def _match(e: list[str], k: list[str]) -> bool:
    if not e:
        return not k
    if e[0] == "**":
        return any(_match(e[1:], k[j:]) for j in range(len(k) + 1))
    if not k:
        return False
    return (e[0] == "*" or e[0] == k[0]) and _match(e[1:], k[1:])


class Ring:
    """A bounded ring of raw samples (``InprocBus.tap``): the oldest lost when full."""

    def __init__(self, size: int):
        self.q: collections.deque = collections.deque(maxlen=size)

    def drain(self) -> list[tuple[str, bytes]]:
        out = list(self.q)
        self.q.clear()
        return out

    def close(self) -> None:
        self.q.clear()


class InprocBus:
    def __init__(self, keys: Keys, n: int, rejections: Rejections):
        self.keys, self.n, self.rejections = keys, n, rejections
        self._subs: list[tuple] = []         # (expr, queue, cls, handler, sender_in_key)
        self._taps: list[tuple[str, Ring]] = []
        self._route: dict[str, tuple[list, list]] = {}    # key -> (its subs, its taps)

    def subscribe(self, key: str, cls, handler, *, sender_in_key: bool = False,
                  size: int = 4096) -> None:
        self._subs.append((key, collections.deque(maxlen=size), cls, handler, sender_in_key))
        self._route.clear()

    def tap(self, key: str, size: int) -> Ring:
        ring = Ring(size)
        self._taps.append((key, ring))
        self._route.clear()
        return ring

    def take(self, key: str, data: bytes, cls, sender_in_key: bool = False):
        """Decode one message; None (counted) if bad or, with ``sender_in_key``, spoofed."""
        return take(data, cls, self.rejections, key, max_id=self.n,
                    sender=self.keys.agent_id_from(key) if sender_in_key else None)

    def _targets(self, key: str) -> tuple[list, list]:
        r = self._route.get(key)
        if r is None:
            r = self._route[key] = ([s for s in self._subs if matches(s[0], key)],
                                    [ring for expr, ring in self._taps if matches(expr, key)])
        return r

    def publish_raw(self, key: str, data: bytes) -> None:
        subs, taps = self._targets(key)
        for s in subs:
            q = s[1]
            if len(q) == q.maxlen:
                self.rejections.add("overflow", "plugin inbox full", key)
            q.append((key, data))
        for ring in taps:
            ring.q.append((key, data))

    def publish(self, key: str, msg) -> None:
        self.publish_raw(key, encode(msg))

    def pump(self) -> None:
        for _, q, cls, handler, own in self._subs:
            while q:
                key, data = q.popleft()
                m = self.take(key, data, cls, own)
                if m is not None:
                    handler(m, key)

    def close(self) -> None:
        self._subs.clear()
        self._taps.clear()
        self._route.clear()
