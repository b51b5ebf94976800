"""The radio channel's per-link math, once: reach, loss, delay and the counter-based draws.

``world/radio.py`` (the broker's channel) applies these to arrays of links of one truth
snapshot; the twin (learn/twin.py) compiles the same functions with numba and applies them
to every pair of every env. The draws are a pure function of (run key, sender, sender's
sequence number, receiver): splitmix64 keyed by the run, so a delivery does not depend on
arrival order, batching, or which of the two calls it. Every argument of ``link_draws`` is
uint64 (mixing int64 and uint64 turns numba's arithmetic into floats).
"""

from __future__ import annotations

import hashlib

import numpy as np

from mesh.geometry import elementwise, maximum, minimum, select

M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)
S12, S24, S27, S30, S31, S32 = (np.uint64(k) for k in (12, 24, 27, 30, 31, 32))
LOW32 = np.uint64(0xFFFFFFFF)
U32 = 1.0 / 4294967296.0


def radio_key(seed: int) -> int:
    """The 64-bit key of a run's radio draws (independent of every other stream)."""
    h = hashlib.blake2b(repr((int(seed), "world", "radio")).encode(), digest_size=8)
    return int.from_bytes(h.digest(), "little")


@elementwise
def mix64(x):
    """splitmix64's finaliser: a bijection of uint64 that scatters every input bit."""
    x = (x ^ (x >> S30)) * M1
    x = (x ^ (x >> S27)) * M2
    return x ^ (x >> S31)


@elementwise
def link_draws(key, sender, seq, receiver):
    """Two independent uniform [0, 1) draws (loss, jitter) of one (sender, seq, receiver)
    link under the run's ``key``. Ids are < 4096 and sequence numbers < 2**40, so they pack
    into one 64-bit counter without collisions; two keyed rounds of splitmix64 make it a
    random stream."""
    c = (seq << S24) | (sender << S12) | receiver
    h = mix64(mix64(c ^ key) + key)
    return (h >> S32) * U32, (h & LOW32) * U32


@elementwise
def in_reach(dist, reach):
    """Nothing is delivered beyond the sender's (effective) range."""
    return dist <= reach


@elementwise
def link_loss(dist, reach, base, edge):
    """Loss probability of a link: ``base + edge (d / range)^2``, at most 1."""
    scale = select(reach > 0, dist / maximum(reach, 1e-12), 0.0)
    return minimum(1.0, base + edge * scale * scale)


@elementwise
def with_extra_loss(p, touched, extra):
    """A fault effect's extra loss on the links it touches."""
    return select(touched, minimum(1.0, p + extra), p)


@elementwise
def delivered(u_loss, p):
    """The loss draw decides: delivered unless it falls below the loss probability."""
    return u_loss >= p


@elementwise
def link_delay_ms(delay_ms, jitter_ms, u_jitter):
    """Fixed delay (with any effect's extra already added) plus uniform jitter, in ms."""
    return delay_ms + select(jitter_ms > 0, jitter_ms * u_jitter, 0.0)


def as_u64(a) -> np.ndarray:
    """Ids and sequence numbers as the uint64 the draws take."""
    return np.asarray(a).astype(np.uint64)


@elementwise
def route_link(key, sender, seq, receiver, dist, reach, base, edge, delay_ms, jitter_ms):
    """One link with no fault effect, as ``RadioModel.route`` decides it: (delivered, delay
    ms). The twin routes every pair with it; the world applies the same steps to arrays with
    its effects between them."""
    u_loss, u_jitter = link_draws(key, sender, seq, receiver)
    ok = in_reach(dist, reach) & delivered(u_loss, link_loss(dist, reach, base, edge))
    return ok, link_delay_ms(delay_ms, jitter_ms, u_jitter)
