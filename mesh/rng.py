"""Seeded random streams derived from (run seed, process, purpose).

Each process and each purpose gets its own independent stream, so adding a draw in one
place never shifts the numbers another place sees, and a run is reproducible from its seed.
"""

from __future__ import annotations

import hashlib

import numpy as np


def stream(seed: int, *names: object) -> np.random.Generator:
    """``stream(7, "agent", 3, "noise")`` -> a Generator unique to those names."""
    h = hashlib.blake2b(repr((int(seed),) + tuple(str(n) for n in names)).encode(), digest_size=16)
    return np.random.Generator(np.random.PCG64(int.from_bytes(h.digest(), "little")))
