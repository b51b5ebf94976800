"""Is a heard position possible? Checked against what the receiver can tell for itself.

Why: the claim checks (``agent/claim_guard.py``) measure a claimant's progress and bound its
bids over the positions it reports; a liar that also lies about its position can fake
progress towards a task while it sits still. Two things a receiver knows without trusting
anyone (the position verification of vehicular networks, Leinmueller et al. 2006):

- the radio's reach: a packet heard first-hand was sent from within the sender's radio
  range of the receiver's true position, so a reported position farther than that range
  (plus the two positions' noise) is a lie;
- its own range scan: a ray that left the receiver and ran on freely past where the sender
  says it is would have hit its body, so nobody is there (the ray must pass well inside the
  body's disc and run well past it; a drone hidden behind a wall stops the ray earlier and
  proves nothing).

The scan's verdict needs both positions filtered (a raw 5 cm fix each side puts a drone
that stands just beside a ray onto it now and then): the shell asks it only of senders on
their way to a task (their heartbeats carry their filtered estimate) and with its own
estimate. Pure: positions, the scan and the sender's body radius in, a verdict out. The
claim checks weigh the verdicts per sender (``ClaimGuard.position_lie``: a radio
contradiction twice, or scan misses with no scan hit between them).
"""

from __future__ import annotations

import math

PERP_MARGIN = 0.12    # m: the ray must pass this far inside the disc (4 sigma of two
                      # filtered positions' noise, and the lag)
FREE_MARGIN = 0.3     # m: and run on this far past where it would have hit
RANGE_SLACK = 0.5     # m beyond the radio's range: the two positions' noise and the lag
NEAR = 0.3            # m: a claimed body this close to the own (edge to edge) is not judged


def out_of_reach(me, claimed, reach: float, slack: float = RANGE_SLACK) -> bool:
    """Heard first-hand, yet said to be farther than the sender's radio reaches?"""
    return math.hypot(claimed[0] - me[0], claimed[1] - me[1]) > reach + slack


def scan_verdict(me, scan, scan_range: float, claimed, radius: float,
                 own_radius: float = 0.0) -> bool | None:
    """What the own scan (``scan[k]``: free distance from the own body's edge along angle
    ``2 pi k / n``, world frame, from ``me``) says of a body of ``radius`` at ``claimed``:
    True = a ray ran freely through the core of its disc (nobody there), False = a ray
    through the core stopped at it (somebody is), None = no ray tells (none through the
    core, or something nearer in the way, or too near or too far to judge)."""
    cx, cy = claimed[0] - me[0], claimed[1] - me[1]
    D = math.hypot(cx, cy)
    inner = radius - PERP_MARGIN
    if inner <= 0 or D - radius < own_radius + NEAR or D - radius > scan_range - FREE_MARGIN:
        return None
    n = len(scan)
    verdict = None
    for k, free in enumerate(scan):
        a = 2.0 * math.pi * k / n
        ux, uy = math.cos(a), math.sin(a)
        t = cx * ux + cy * uy
        if t <= 0:
            continue
        perp = abs(cx * uy - cy * ux)
        if perp > inner:
            continue
        enter = t - math.sqrt(radius * radius - perp * perp)
        hit = min(float(free), scan_range - own_radius) + own_radius   # from the own centre
        if hit > enter + FREE_MARGIN:
            return True
        if hit >= enter - FREE_MARGIN:
            verdict = False
    return verdict
