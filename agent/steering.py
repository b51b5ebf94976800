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


def scan_push_ahead(scan: list[float], safe: float, near: float,
                    heading: float) -> tuple[float, float]:
    """``scan_repulsion`` for an agent that flies ``heading``: a hit farther than ``near``
    pushes only as much as it lies ahead (the cosine of its bearing off the heading; nothing
    from abeam or behind). A flock bends away from what it would run into, not from a drone
    it is passing alongside or leaving behind: with the all-round push, flockmates passing a
    stalled drone 0.3 m off swerved 40-70 degrees and pushed it as it restarted. Within
    ``near`` every hit pushes, as before, so side-by-side drones still keep apart."""
    n = len(scan)
    rx = ry = 0.0
    for k, d in enumerate(scan):
        if d < safe:
            a = 2 * math.pi * k / n
            w = (safe - d) / safe
            if d >= near:
                w *= max(0.0, math.cos(a - heading))
            rx -= math.cos(a) * w
            ry -= math.sin(a) * w
    return rx, ry


def clamp_speed(vx: float, vy: float, vmax: float) -> tuple[float, float]:
    s = math.hypot(vx, vy)
    if s > vmax > 0:
        return vx * vmax / s, vy * vmax / s
    return vx, vy
