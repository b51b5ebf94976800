"""Map fusion that a lying source cannot take over: a median vote of the sources per cell,
and source weights from how well each agrees with the others.

Why: the plain fusion (``agent/fusion.py``) sums the sources' log-odds, so one source that
reports free cells as occupied and obstacles as free at full confidence outweighs honest
evidence wherever it reaches. The per-source layers that fusion keeps (to never double count)
are exactly what a robust combination needs. Two mechanisms, both on the receiver's side:

- ``combine = "median"``: per cell, the sign is the weighted median of the sources' opinions
  (one vote per source that is confident there, whatever its confidence), and the fused value
  sums only the sources on the majority side: the coordinate-wise median and trimmed mean of
  Yin et al. 2018 ("Byzantine-robust distributed learning"), on occupancy signs; a tie of
  confident opinions stays unknown. ``"sum"`` is the plain weighted sum.
- ``reputation``: each source's weight is its agreement with the leave-one-out vote of all
  the others (own layer included) on the cells both are confident about, re-estimated a few
  rounds: truth discovery (Li et al., SIGMOD 2014, "Resolving conflicts in heterogeneous data
  by truth discovery and source reliability estimation"). A source that agrees at most ``lo``
  counts for nothing, from ``hi`` on fully; a liar that inverts the map agrees ~never.

The own layer is first-hand evidence: it always votes with ``own_weight``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COMBINE = ("sum", "median")


@dataclass(frozen=True)
class RobustParams:
    combine: str = "median"
    reputation: bool = True
    seen: float = 0.3           # |log-odds| from which a source has an opinion on a cell
    lo: float = 0.6             # agreement at or below which a source's weight is 0
    hi: float = 0.85            # agreement from which its weight is 1
    own_weight: float = 1.0
    rounds: int = 3             # reputation re-estimates
    prior: float = 0.85         # agreement assumed of a source before any overlap is seen
    prior_n: float = 2.0        # ... worth this many cells

    def __post_init__(self):
        if self.combine not in COMBINE:
            raise ValueError(f"unknown combination {self.combine!r}; known: {COMBINE}")


def opinions(layer: np.ndarray, seen: float) -> np.ndarray:
    """+1 occupied, -1 free, 0 no confident opinion, per cell."""
    return np.where(layer > seen, 1, np.where(layer < -seen, -1, 0)).astype(np.int8)


def source_weights(own: np.ndarray, layers: dict[int, np.ndarray],
                   p: RobustParams) -> dict[int, float]:
    """Reputation of every other source: its agreement with the leave-one-out weighted vote
    on the cells where both have an opinion, with ``prior_n`` cells of ``prior`` agreement
    added (a source nobody can check yet is trusted; a few overlaps decide)."""
    ids = sorted(layers)
    if not ids:
        return {}
    ops = np.stack([opinions(layers[s], p.seen) for s in ids]).astype(np.float32)
    own_op = opinions(own, p.seen).astype(np.float32) * p.own_weight
    w = np.ones(len(ids), dtype=np.float32)
    for _ in range(max(1, p.rounds)):
        vote = own_op + np.tensordot(w, ops, axes=1)
        new = np.empty_like(w)
        for n in range(len(ids)):
            ref = np.sign(vote - w[n] * ops[n])
            both = (ops[n] != 0) & (ref != 0)
            agree = float(((ops[n] == ref) & both).sum())
            a = (agree + p.prior * p.prior_n) / (float(both.sum()) + p.prior_n)
            new[n] = np.clip((a - p.lo) / max(p.hi - p.lo, 1e-9), 0.0, 1.0)
        if np.array_equal(new, w):
            break
        w = new
    return {s: float(w[n]) for n, s in enumerate(ids)}


def robust_fuse(own: np.ndarray, layers: dict[int, np.ndarray], p: RobustParams, *,
                clamp: float) -> tuple[np.ndarray, dict[int, float]]:
    """(fused log-odds grid, weight per source) from the own layer and the others' layers;
    the fused log-odds are clamped to +-``clamp`` (the occupancy layers' own bound)."""
    weights = source_weights(own, layers, p) if p.reputation else {s: 1.0 for s in layers}
    vals = [own.astype(np.float32)] + [layers[s].astype(np.float32) for s in sorted(layers)]
    ws = [p.own_weight] + [weights[s] for s in sorted(layers)]
    total = sum(w * v for w, v in zip(ws, vals))
    if p.combine == "sum":
        return np.clip(total, -clamp, clamp), weights
    vote = sum(w * opinions(v, p.seen) for w, v in zip(ws, vals))
    side = np.sign(vote)
    kept = sum(w * np.where(np.sign(v) == side, v, 0.0) for w, v in zip(ws, vals))
    confident = sum(w * (opinions(v, p.seen) != 0) for w, v in zip(ws, vals)) > 0
    # a majority: its side only; confident opinions tied: unknown; no opinion: the weak sum
    fused = np.where(side != 0, kept, np.where(confident, 0.0, total))
    return np.clip(fused, -clamp, clamp).astype(np.float32), weights
