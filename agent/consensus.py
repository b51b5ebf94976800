"""Heading consensus (Vicsek alignment) from the headings heard over the radio.

Headings are averaged as unit vectors (atan2 of summed sin/cos), never as raw angles, and
uniform noise of width ``eta`` is added after averaging, as in Vicsek et al. 1995.
"""

from __future__ import annotations

import math

import numpy as np

from mesh.geometry import wrap


def vicsek_heading(own: float, neighbours: list[float], eta: float,
                   rng: np.random.Generator) -> float:
    """New heading: circular mean of own + neighbours' headings, plus U(-eta/2, eta/2)."""
    sx = math.cos(own) + sum(math.cos(h) for h in neighbours)
    sy = math.sin(own) + sum(math.sin(h) for h in neighbours)
    mean = math.atan2(sy, sx) if (sx or sy) else own
    noise = rng.uniform(-eta / 2, eta / 2) if eta > 0 else 0.0
    return wrap(mean + noise)
