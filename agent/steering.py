"""Reactive steering from the range scan: keep off walls, obstacles and close neighbours.

The scan rays are in the world frame, ``scan[k]`` along angle 2*pi*k/len(scan).
"""

from __future__ import annotations

import math


def scan_repulsion(scan: list[float], safe: float, heading: float | None = None,
                   near: float = 0.0) -> tuple[float, float]:
    """Sum of unit pushes away from every ray hit closer than ``safe``, weighted by how
    close it is (0 at ``safe``, 1 at contact).

    Given the ``heading`` it flies, a hit farther than ``near`` pushes only as much as it
    lies ahead (the cosine of its bearing off the heading; nothing from abeam or behind):
    a flock bends away from what it would run into, not from a drone it is passing
    alongside or leaving behind. With the all-round push, flockmates passing a stalled
    drone 0.3 m off swerved 40-70 degrees and pushed it as it restarted. Within ``near``
    every hit pushes, so side-by-side drones still keep apart."""
    n = len(scan)
    rx = ry = 0.0
    for k, d in enumerate(scan):
        if d < safe:
            a = 2 * math.pi * k / n
            w = (safe - d) / safe
            if heading is not None and d >= near:
                w *= max(0.0, math.cos(a - heading))
            rx -= math.cos(a) * w
            ry -= math.sin(a) * w
    return rx, ry


def clamp_speed(vx: float, vy: float, vmax: float) -> tuple[float, float]:
    s = math.hypot(vx, vy)
    if s > vmax > 0:
        return vx * vmax / s, vy * vmax / s
    return vx, vy
