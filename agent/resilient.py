"""Resilient heading aggregation: mean, W-MSR and median, as pure functions.

Why: a plain mean lets one liar drag every honest neighbour to its value (a stubborn agent
wins a consensus). W-MSR (LeBlanc et al., IEEE JSAC 2013) has each agent drop the F most
extreme values on each side of its own before averaging, so up to F malicious neighbours
cannot pull it outside the honest values it hears; the median is a cheaper, F-free variant.
Headings are angles: extremes are ranked by signed angle difference to the agent's own
heading and the kept ones are averaged as unit vectors, never as raw angles.
"""

from __future__ import annotations

from dataclasses import dataclass

from mesh.geometry import circular_mean, wrap

METHODS = ("mean", "wmsr", "median")
LISTEN_MIN = 0.3     # s a restarted agent listens before it moves and speaks
LISTEN_MAX = 2.0     # s at most (alone: it starts from its own random heading)


def mean_heading(own: float, heard: list[float]) -> float:
    """Circular mean of own + heard headings (Vicsek's plain average)."""
    return circular_mean([own, *heard], own)


def wmsr_trim(own: float, heard: list[float], F: int) -> tuple[list[float], int]:
    """The heard headings W-MSR keeps, and how many it dropped.

    Rank by signed difference d = wrap(h - own). Drop the F largest d > 0 (fewer if fewer are
    above own) and the F smallest d < 0 (fewer if fewer are below); values equal to own stay.
    """
    if F <= 0 or not heard:
        return list(heard), 0
    diffs = sorted((wrap(h - own), h) for h in heard)
    below = [x for x in diffs if x[0] < 0]
    same = [x for x in diffs if x[0] == 0]
    above = [x for x in diffs if x[0] > 0]
    kept = below[min(F, len(below)):] + same + above[:max(0, len(above) - F)]
    return [h for _, h in kept], len(heard) - len(kept)


def wmsr_heading(own: float, heard: list[float], F: int) -> float:
    """W-MSR update: circular mean of own heading and the neighbour headings kept by the trim."""
    kept, _ = wmsr_trim(own, heard, F)
    return circular_mean([own, *kept], own)


def median_heading(own: float, heard: list[float]) -> float:
    """Circular median around own heading: own + median signed difference of all values
    (own included). Robust to any minority of outliers without knowing F."""
    d = sorted([0.0, *(wrap(h - own) for h in heard)])
    m = len(d)
    mid = d[m // 2] if m % 2 else 0.5 * (d[m // 2 - 1] + d[m // 2])
    return wrap(own + mid)


def aggregate(own: float, heard: list[float], method: str = "mean", F: int = 0) -> float:
    """Consensus heading before noise, by ``method`` in ``METHODS``."""
    if method == "mean":
        return mean_heading(own, heard)
    if method == "wmsr":
        return wmsr_heading(own, heard, F)
    if method == "median":
        return median_heading(own, heard)
    raise ValueError(f"unknown consensus method {method!r}; known: {METHODS}")


@dataclass
class LocalRobustness:
    """What one agent can see of its own resilience: W-MSR tolerates F malicious neighbours
    only where every honest agent keeps hearing enough honest ones. ``degree >= 2F + 1`` is
    the local necessary condition (r-robustness of the whole graph cannot be seen locally);
    ``f_max`` is the largest F this neighbourhood meets it for."""
    degree: int
    F: int
    trimmed: int
    ok: bool
    f_max: int

    def as_ext(self) -> dict:
        return {"degree": self.degree, "F": self.F, "trimmed": self.trimmed, "ok": self.ok,
                "f_max": self.f_max}


def local_robustness(degree: int, F: int, trimmed: int = 0) -> LocalRobustness:
    return LocalRobustness(degree=degree, F=F, trimmed=trimmed, ok=degree >= 2 * F + 1,
                           f_max=max(0, (degree - 1) // 2))


def consensus_step(own: float, heard: list[float], p, rng) -> tuple[float, float, dict]:
    """One flock heading update: (new consensus state, heading to fly, robustness report).

    Why two noise placements: W-MSR keeps each honest value inside the hull of the honest
    values it hears, but noise on the state widens that hull every tick and trimming F
    values on the honest side biases the kept mean toward the liars, so with state noise a
    stubborn liar still drags the swarm (measured: bench/chaos_milestones.py). With noise on
    the actuation only, the shared state is exactly W-MSR's and the guarantee holds.

    ``p`` is the flock's parameters (``mesh.params.FlockParams``: consensus, F, noise, eta)."""
    method, F, noise, eta = p.consensus, p.F, p.noise, p.eta
    trimmed = wmsr_trim(own, heard, F)[1] if method == "wmsr" else 0
    report = {"consensus": method, "noise": noise,
              **local_robustness(len(heard), F, trimmed).as_ext()}
    if noise == "state" and method == "mean":
        from agent.consensus import vicsek_heading      # the original Vicsek update
        h = vicsek_heading(own, heard, eta, rng)
        return h, h, report
    state = aggregate(own, heard, method, F)
    jitter = float(rng.uniform(-eta / 2, eta / 2)) if eta > 0 else 0.0
    if noise == "state":
        state = wrap(state + jitter)
        return state, state, report
    return wrap(state), wrap(state + jitter), report


def rejoin_heading(heard: list[float]) -> float | None:
    """Where a restarted agent starts: the circular median of what it hears (a liar among
    them cannot drag it far), or None if it hears nobody."""
    if not heard:
        return None
    ref = circular_mean(heard, 0.0)
    d = sorted(wrap(h - ref) for h in heard)
    m = len(d)
    mid = d[m // 2] if m % 2 else 0.5 * (d[m // 2 - 1] + d[m // 2])
    return wrap(ref + mid)
