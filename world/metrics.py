"""Swarm metrics computed from ground truth (never from what agents claim)."""

from __future__ import annotations

import math

import numpy as np


def order_parameter(vel: np.ndarray, min_speed: float = 0.05) -> float:
    """Vicsek order phi = |sum of unit heading vectors| / N over agents that move.

    Headings are the directions of the true velocities; an agent slower than ``min_speed``
    has no heading and is left out (N counts only moving agents)."""
    if len(vel) == 0:
        return 0.0
    s = np.hypot(vel[:, 0], vel[:, 1])
    moving = s > min_speed
    if not moving.any():
        return 0.0
    u = vel[moving] / s[moving, None]
    return float(np.hypot(u[:, 0].sum(), u[:, 1].sum()) / moving.sum())


def mean_heading(vel: np.ndarray) -> float:
    """The circular mean of the velocity directions (radians)."""
    s = np.hypot(vel[:, 0], vel[:, 1])
    u = vel[s > 1e-9] / s[s > 1e-9, None]
    return float(math.atan2(u[:, 1].sum(), u[:, 0].sum())) if len(u) else 0.0


def percentiles(samples, qs=(50, 99)) -> dict[str, float | None]:
    if len(samples) == 0:
        return {f"p{q}": None for q in qs}
    a = np.asarray(samples, dtype=float)
    return {f"p{q}": round(float(np.percentile(a, q)), 4) for q in qs}


def steady_mean(series: list[tuple[float, float]], start_frac: float = 0.5) -> float | None:
    """Mean of a (t, value) series over its last (1 - start_frac) of time: the steady state."""
    if not series:
        return None
    t0, t1 = series[0][0], series[-1][0]
    cut = t0 + (t1 - t0) * start_frac
    vals = [v for t, v in series if t >= cut]
    return round(float(np.mean(vals)), 4) if vals else None
