"""Reactive steering from the range scan: keep off walls, obstacles and close neighbours.

The scan rays are in the world frame, ``scan[k]`` along angle 2*pi*k/len(scan).
"""

from __future__ import annotations

import math


def scan_repulsion(scan: list[float], safe: float) -> tuple[float, float]:
    """Sum of unit pushes away from every ray hit closer than ``safe``, weighted by how
    close it is (0 at ``safe``, 1 at contact)."""
    n = len(scan)
    rx = ry = 0.0
    for k, d in enumerate(scan):
        if d < safe:
            a = 2 * math.pi * k / n
            w = (safe - d) / safe
            rx -= math.cos(a) * w
            ry -= math.sin(a) * w
    return rx, ry


def clamp_speed(vx: float, vy: float, vmax: float) -> tuple[float, float]:
    s = math.hypot(vx, vy)
    if s > vmax > 0:
        return vx * vmax / s, vy * vmax / s
    return vx, vy
