"""A greedy rule on the policy's own observation, used only to warm-start the actor by
imitation before MAPPO (``Args.bc_samples``).

Go to the nearest open task it knows of (slowing on arrival), else to the nearest coverage
cell it knows unvisited; pushed off close scan hits and close heard neighbours. It reads
nothing but the observation (``agent.policy_obs`` layout), so the actor can represent it
exactly; MAPPO then improves on it (allocation among agents, avoidance, timing). Measured in
the twin (12 agents, nominal): see docs/MILESTONES.md.
"""

from __future__ import annotations

import numpy as np

from agent.policy_obs import (GRID, K_NBR, K_TASK, N_RAYS, NBR_DIM, SELF_DIM, TASK_SCALE,
                              cell_centres)

_SCAN = 8                                  # own features: 6 + count + age, then the rays
_TASK = _SCAN + N_RAYS
_UNV = _TASK + 4 * K_TASK + GRID * GRID
GAIN = 1.5                                 # 1/s: speed per m of offset near the target
SAFE = 0.35                                # fraction of the scan range that pushes
PUSH = 1.5
NBR_SAFE = 0.15                            # fraction of the radio range (0.9 m at 6 m)


def teacher_action(obs: np.ndarray, arena=(20.0, 20.0), radio_range: float = 6.0) -> np.ndarray:
    """(..., 2) actions in [-1, 1] from observations (..., OBS_DIM)."""
    o = np.asarray(obs, dtype=np.float64)
    nb = o[..., SELF_DIM:SELF_DIM + K_NBR * NBR_DIM].reshape(*o.shape[:-1], K_NBR, NBR_DIM)
    mask = o[..., SELF_DIM + K_NBR * NBR_DIM:]
    # the nearest of the K_TASK nearest open tasks that no heard neighbour is closer to (a
    # local auction on distance), else the nearest
    R = radio_range                                    # the neighbour features' scale
    tk = o[..., _TASK:_TASK + 4 * K_TASK].reshape(*o.shape[:-1], K_TASK, 4) * [TASK_SCALE,
                                                                               TASK_SCALE,
                                                                               TASK_SCALE, 1]
    nrx, nry = nb[..., 0] * R, nb[..., 1] * R          # (..., K_NBR)
    dn = np.hypot(tk[..., :, None, 0] - nrx[..., None, :], tk[..., :, None, 1] - nry[..., None, :])
    taken = ((dn < tk[..., :, None, 2] - 0.2) & (mask[..., None, :] > 0)).any(-1)
    ok = (tk[..., 3] > 0) & ~taken
    pick = np.where(ok.any(-1), np.argmax(ok, axis=-1), 0)
    sel = np.take_along_axis(tk, pick[..., None, None], axis=-2)[..., 0, :]
    tdx, tdy, tv = sel[..., 0], sel[..., 1], sel[..., 3]
    # exploration: the nearest unvisited cell in the own Voronoi region (no heard neighbour
    # closer to its centre), else the nearest unvisited one
    udx, udy = o[..., _UNV] * TASK_SCALE, o[..., _UNV + 1] * TASK_SCALE
    w_, h_ = arena
    px_, py_ = (o[..., 0] + 1) / 2 * w_, (o[..., 1] + 1) / 2 * h_
    cc = cell_centres(arena)                                           # (C, 2)
    vis = o[..., _TASK + 4 * K_TASK:_UNV] > 0.5                        # (..., C)
    cdx, cdy = cc[:, 0] - px_[..., None], cc[:, 1] - py_[..., None]    # (..., C)
    d_own = np.hypot(cdx, cdy)
    d_nb = np.hypot(cdx[..., None] - nrx[..., None, :], cdy[..., None] - nry[..., None, :])
    d_nb = np.where(mask[..., None, :] > 0, d_nb, np.inf).min(-1)
    mine = ~vis & (d_own <= d_nb)
    key = np.where(mine, d_own, np.inf)
    ci = np.argmin(key, axis=-1)[..., None]
    has = np.isfinite(np.take_along_axis(key, ci, axis=-1))[..., 0]
    udx = np.where(has, np.take_along_axis(cdx, ci, axis=-1)[..., 0], udx)
    udy = np.where(has, np.take_along_axis(cdy, ci, axis=-1)[..., 0], udy)
    gx = np.where(tv > 0, tdx, udx)
    gy = np.where(tv > 0, tdy, udy)
    d = np.hypot(gx, gy)
    s = np.minimum(1.0, GAIN * d) / np.maximum(d, 1e-6)
    ax, ay = gx * s, gy * s
    # scan push: rays closer than SAFE * range push away, harder the closer
    scan = o[..., _SCAN:_SCAN + N_RAYS]
    ang = 2 * np.pi * np.arange(N_RAYS) / N_RAYS
    w = np.clip((SAFE - scan) / SAFE, 0.0, 1.0)
    far = (d > 0.5)[..., None]                     # near the target: do not get pushed off it
    px = -(w * np.cos(ang)).sum(-1)
    py = -(w * np.sin(ang)).sum(-1)
    # close neighbours (heard): push away
    nd = nb[..., 5]
    wn = np.clip((NBR_SAFE - nd) / NBR_SAFE, 0.0, 1.0) * mask
    px -= (wn * nb[..., 0] / np.maximum(nd, 1e-6)).sum(-1)
    py -= (wn * nb[..., 1] / np.maximum(nd, 1e-6)).sum(-1)
    ax = ax + PUSH * px * far[..., 0]
    ay = ay + PUSH * py * far[..., 0]
    n = np.maximum(1.0, np.hypot(ax, ay))
    return np.stack([ax / n, ay / n], axis=-1)
