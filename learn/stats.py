"""Statistics for comparing controllers over seeds: bootstrap confidence intervals of a mean
and of paired per-seed differences.

Why: a figure from one seed is an anecdote, and a 10 % difference between two swarms is
inside the run-to-run spread of a handful of seeds. Every comparison ``learn eval`` reports
is a mean with a percentile-bootstrap 95 % CI over seeds, and a claim that one controller
beats another rests on the CI of the *paired* differences (the same seed, so the same task
arrivals and starts, flown by both) lying above zero. Seeded, so a report is reproducible.
"""

from __future__ import annotations

import math

import numpy as np

N_BOOT = 10000


def bootstrap_ci(values, level: float = 0.95, n_boot: int = N_BOOT, seed: int = 0
                 ) -> tuple[float, float] | None:
    """Percentile-bootstrap CI of the mean of ``values`` (None for fewer than 2 values)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if len(x) < 2:
        return None
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(n_boot, len(x)))].mean(axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, (a, 1.0 - a))
    return float(lo), float(hi)


def describe(values, level: float = 0.95, seed: int = 0) -> dict:
    """Mean, median, spread and bootstrap CI of per-seed values (None entries count as
    missing, and are reported as such, never dropped silently)."""
    clean = [float(v) for v in values if v is not None and math.isfinite(v)]
    out = {"n": len(clean), "missing": len(values) - len(clean)}
    if not clean:
        return out | {"mean": None, "median": None, "min": None, "max": None, "ci": None}
    ci = bootstrap_ci(clean, level, seed=seed)
    return out | {"mean": round(float(np.mean(clean)), 4),
                  "median": round(float(np.median(clean)), 4),
                  "min": round(min(clean), 4), "max": round(max(clean), 4),
                  "ci": None if ci is None else [round(ci[0], 4), round(ci[1], 4)]}


def paired(a: dict, b: dict, level: float = 0.95, seed: int = 0) -> dict:
    """``a - b`` over the seeds both have (dicts seed -> value): the mean difference with its
    bootstrap CI, the relative difference of the means, and on how many seeds ``a`` is ahead.
    A seed one controller lacks is named in ``unpaired``, not dropped silently."""
    common = sorted(set(a) & set(b), key=str)
    d = [a[s] - b[s] for s in common]
    mb = float(np.mean([b[s] for s in common])) if common else None
    ma = float(np.mean([a[s] for s in common])) if common else None
    ci = bootstrap_ci(d, level, seed=seed)
    return {"seeds": len(common), "unpaired": sorted(set(a) ^ set(b), key=str),
            "mean_diff": round(float(np.mean(d)), 4) if d else None,
            "ci": None if ci is None else [round(ci[0], 4), round(ci[1], 4)],
            "relative": round((ma - mb) / mb, 4) if common and mb else None,
            "ahead": sum(1 for x in d if x > 0), "behind": sum(1 for x in d if x < 0),
            "ci_above_zero": ci is not None and ci[0] > 0}
