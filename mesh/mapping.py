"""Scoring agents' occupancy maps against the truth the world knows (obstacle polygons).

Why: an agent's word about its map is not evidence of its quality; the world scores the map
each agent reports (``Status.ext["map"]``: its fused log-odds grid and the cells its own scans
touched) cell by cell. Truth per cell, from 4x4 sub-samples: *free* (no sub-sample within
``margin`` of an obstacle or wall), *occupied* (at least one sub-sample inside an obstacle or
wall), otherwise *mixed* and not scored (a 0.5 m cell that a surface crosses is both). A cell is
observed when its fused |log-odds| exceeds ``seen``; error = misclassified / scored observed.
In ``mesh`` because the world scores the reports live and ``python -m recorder metrics``
again from the recorded Status messages.
"""

from __future__ import annotations

import math

import numpy as np

from mesh.geometry import WALL, dist_to_edges, inside_polygon

SUB = 4


def truth_labels(arena, obstacles, cell: float, margin: float = 0.1,
                 wall: float = WALL) -> np.ndarray:
    """int8 grid: 0 free, 1 occupied, -1 mixed (not scored)."""
    nx, ny = int(math.ceil(arena[0] / cell)), int(math.ceil(arena[1] / cell))
    off = (np.arange(SUB) + 0.5) / SUB * cell
    xs = (np.arange(nx)[:, None] * cell + off[None, :]).ravel()
    ys = (np.arange(ny)[:, None] * cell + off[None, :]).ravel()
    px, py = np.meshgrid(xs, ys)                          # (ny*SUB, nx*SUB)
    occ = (px < wall) | (py < wall) | (px > arena[0] - wall) | (py > arena[1] - wall)
    near = (px < wall + margin) | (py < wall + margin) | (px > arena[0] - wall - margin) | \
           (py > arena[1] - wall - margin)
    for poly in obstacles:
        ins = inside_polygon(px, py, poly)
        occ |= ins
        near |= ins | (dist_to_edges(px, py, poly) < margin)
    occ_c = occ.reshape(ny, SUB, nx, SUB).any(axis=(1, 3))
    near_c = near.reshape(ny, SUB, nx, SUB).any(axis=(1, 3))
    lab = np.full((ny, nx), -1, dtype=np.int8)
    lab[~near_c] = 0
    lab[occ_c] = 1
    return lab


def score_map(report: dict, labels: np.ndarray, seen: float = 0.3) -> dict | None:
    """Error and observed fraction of one agent's reported map; None if malformed."""
    try:
        nx, ny, q = int(report["nx"]), int(report["ny"]), float(report["q"])
        if (ny, nx) != labels.shape:
            return None
        fused = np.frombuffer(report["fused"], dtype=np.int8).astype(float).reshape(ny, nx) * q
        own = np.unpackbits(np.frombuffer(report["self"], dtype=np.uint8))[:nx * ny]
        own = own.reshape(ny, nx).astype(bool)
    except (KeyError, TypeError, ValueError):
        return None
    scored = labels >= 0
    observed = (np.abs(fused) > seen) & scored
    wrong = observed & ((fused > 0) != (labels == 1))
    others_only = observed & ~own
    n_obs = int(observed.sum())
    return {"error": round(float(wrong.sum() / n_obs), 4) if n_obs else None,
            "observed_fraction": round(float(n_obs / scored.sum()), 4),
            "error_not_self": round(float((wrong & others_only).sum() / others_only.sum()), 4)
            if others_only.sum() else None,
            "from_others_fraction": round(float(others_only.sum() / max(1, n_obs)), 4),
            "occupied_recall": round(float((observed & (fused > 0) & (labels == 1)).sum() /
                                           max(1, (labels == 1).sum())), 4)}


def mapping_summary(reports: dict, labels: np.ndarray, bytes_map: int, bytes_total: int,
                    n: int, dur: float, adversaries=()) -> dict:
    """The ``mapping`` summary from each agent's last reported map (``reports[agent]`` =
    ``Status.ext["map"]``) and the map / all bytes the broadcasts carried over ``dur`` s;
    ``error_honest`` is the worst error among agents not in ``adversaries`` (a liar's own
    map is not what the attack is judged by)."""
    per_agent = {}
    for i, rep in reports.items():
        if isinstance(rep, dict):
            sc = score_map(rep, labels)
            if sc is not None:
                per_agent[i] = sc
    errs = [a["error"] for a in per_agent.values() if a["error"] is not None]
    obs = [a["observed_fraction"] for a in per_agent.values()]
    nself = [a["error_not_self"] for a in per_agent.values() if a["error_not_self"] is not None]
    honest = [a["error"] for i, a in per_agent.items()
              if a["error"] is not None and i not in set(adversaries)]
    return {
        "error": round(max(errs), 4) if errs else None,
        "error_honest": round(max(honest), 4) if honest else None,
        "error_honest_mean": round(float(np.mean(honest)), 4) if honest else None,
        "observed_fraction": round(min(obs), 4) if obs else None,
        "bytes_per_agent_s": round(bytes_map / n / dur, 1),
        "error_mean": round(float(np.mean(errs)), 4) if errs else None,
        "observed_fraction_mean": round(float(np.mean(obs)), 4) if obs else None,
        "error_not_self_max": round(max(nself), 4) if nself else None,
        "agents_scored": len(per_agent),
        "radio_bytes_per_agent_s": round(bytes_total / n / dur, 1),
        "per_agent": {str(k): v for k, v in sorted(per_agent.items())}}
