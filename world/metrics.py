"""Swarm metrics computed from ground truth (never from what agents claim)."""

from __future__ import annotations

import math

import numpy as np

# the formulas the recorder re-scores a log with live in mesh (one place, same numbers)
from mesh.metrics import order_parameter, steady_mean  # noqa: F401  (re-exported)


def mean_heading(vel: np.ndarray) -> float:
    """The circular mean of the velocity directions (radians)."""
    s = np.hypot(vel[:, 0], vel[:, 1])
    u = vel[s > 1e-9] / s[s > 1e-9, None]
    return float(math.atan2(u[:, 1].sum(), u[:, 0].sum())) if len(u) else 0.0


def percentiles(samples, qs=(50, 99)) -> dict[str, float | None]:
    if len(samples) == 0:
        return {("max" if q == 100 else f"p{q}"): None for q in qs}
    a = np.asarray(samples, dtype=float)
    return {("max" if q == 100 else f"p{q}"): round(float(np.percentile(a, q)), 4) for q in qs}
