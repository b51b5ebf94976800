"""The learned policy's observation: ONE pure numpy function of an agent's local view.

Why one function: the twin (``learn/twin.py``, batched over E environments x N agents) and the
agent process (``agent/policy.py``, one agent) must feed the actor the same numbers from the
same kind of view, or the policy flown in the mesh is not the one trained. Both call
``build_obs``; only how they gather its inputs differs (arrays in the twin, the neighbour
table and the task sensor in the agent). Nothing here is ground truth: the pose is the noisy
fix, neighbours are what arrived over the radio (with its age), tasks are what the own task
sensor or a neighbour's gossip reported, coverage is the own + gossiped visited cells.

Layout of one observation (``OBS_DIM`` floats, float32):

- ``SELF_DIM`` own features: position in the arena scaled to [-1, 1], velocity / vmax,
  agent id / n (parameter sharing with an id feature), open known tasks / ``K_TASK``,
  heard neighbours / ``K_NBR`` and their mean message age / ``AGE_SCALE`` (the pooled
  neighbour set's count and age), the 8 scan rays / range, the ``K_TASK`` nearest open known
  tasks (dx, dy, distance scaled by ``TASK_SCALE``, valid flag), the coarse coverage map
  (``GRID`` x ``GRID`` visited bits) and the offset to the nearest unvisited cell;
- ``K_NBR`` x ``NBR_DIM`` neighbour slots, nearest first: relative position / radio range,
  relative velocity / vmax, message age / ``AGE_SCALE``, distance / radio range; empty slots 0;
- ``K_NBR`` slot mask (1 = a neighbour is there). The actor encodes each slot with one shared
  encoder and mean-pools over the mask: permutation-invariant, any neighbour count.
"""

from __future__ import annotations

import numpy as np

K_NBR = 6          # neighbour slots (nearest heard first)
NBR_DIM = 6        # per-neighbour features
K_TASK = 3         # nearest open known tasks in the observation
TASK_SCALE = 10.0  # m, scale of task offsets
AGE_SCALE = 0.5    # s, scale of message ages
GRID = 5           # coverage map cells per side (the arena split GRID x GRID)
N_RAYS = 8
SELF_DIM = 8 + N_RAYS + 4 * K_TASK + GRID * GRID + 3
OBS_DIM = SELF_DIM + K_NBR * NBR_DIM + K_NBR
MAX_TASKS = 64     # task slots an agent keeps (the agent side pads to this)


def cell_of(x, y, arena):
    """Coverage cell index (row-major, ``GRID`` x ``GRID``) of positions (any shape)."""
    w, h = arena
    cx = np.clip((np.asarray(x) / w * GRID).astype(np.int64), 0, GRID - 1)
    cy = np.clip((np.asarray(y) / h * GRID).astype(np.int64), 0, GRID - 1)
    return cy * GRID + cx


VISIT_R = 1.2      # m: a cell counts as visited once an agent was this close to its centre


def visited_cell(x: float, y: float, arena) -> int:
    """The coverage cell an agent at (x, y) marks visited, or -1: within ``VISIT_R`` of the
    centre of its cell (so the 2 m task sensor has swept most of it), as the twin does."""
    w, h = arena
    c = int(cell_of(x, y, arena))
    cx, cy = (c % GRID + 0.5) * w / GRID, (c // GRID + 0.5) * h / GRID
    return c if (x - cx) ** 2 + (y - cy) ** 2 <= VISIT_R ** 2 else -1


def cell_centres(arena) -> np.ndarray:
    """(GRID*GRID, 2) centres of the coverage cells."""
    w, h = arena
    k = np.arange(GRID * GRID)
    return np.stack([(k % GRID + 0.5) * w / GRID, (k // GRID + 0.5) * h / GRID], axis=1)


def build_obs(xy, v, id_frac, scan, nbr_rel, nbr_vel, nbr_age, nbr_valid, task_xy, task_open,
              visited, *, arena, vmax, radio_range, scan_range) -> np.ndarray:
    """Observation(s) from local views; every input has the same leading batch shape B.

    xy (B, 2) own position fix, m; v (B, 2) own velocity fix, m/s; id_frac (B,) agent id / n;
    scan (B, 8) free distances, m; nbr_rel (B, J, 2) heard neighbour position minus own, m;
    nbr_vel (B, J, 2) their heard velocities, m/s; nbr_age (B, J) message age, s;
    nbr_valid (B, J) bool, a neighbour is in this slot (J any, order free); task_xy (B, M, 2)
    task positions, m; task_open (B, M) bool, known and not known done; visited (B, GRID*GRID)
    bool. Returns (B, OBS_DIM) float32.
    """
    xy = np.asarray(xy, dtype=np.float64)
    B = xy.shape[:-1]
    w, h = arena
    v = np.asarray(v, dtype=np.float64)
    nbr_valid = np.asarray(nbr_valid, dtype=bool)
    task_open = np.asarray(task_open, dtype=bool)
    visited = np.asarray(visited, dtype=bool)

    # neighbours: the K_NBR nearest valid ones, nearest first
    rel = np.asarray(nbr_rel, dtype=np.float64)
    d = np.hypot(rel[..., 0], rel[..., 1])
    key = np.where(nbr_valid, d, np.inf)
    J = key.shape[-1]
    k = min(K_NBR, J)
    order = np.argsort(key, axis=-1, kind="stable")[..., :k]
    take = lambda a: np.take_along_axis(a, order, axis=-1)      # noqa: E731
    sel_valid = take(nbr_valid)
    sel_d = take(d)
    sel_age = take(np.asarray(nbr_age, dtype=np.float64))
    relx, rely = take(rel[..., 0]), take(rel[..., 1])
    nv = np.asarray(nbr_vel, dtype=np.float64)
    rvx, rvy = take(nv[..., 0]) - v[..., None, 0], take(nv[..., 1]) - v[..., None, 1]
    nb = np.stack([relx / radio_range, rely / radio_range, rvx / vmax, rvy / vmax,
                   sel_age / AGE_SCALE, sel_d / radio_range], axis=-1)
    nb = np.where(sel_valid[..., None], nb, 0.0)
    mask = sel_valid.astype(np.float64)
    if k < K_NBR:
        pad = K_NBR - k
        nb = np.concatenate([nb, np.zeros(B + (pad, NBR_DIM))], axis=-2)
        mask = np.concatenate([mask, np.zeros(B + (pad,))], axis=-1)
    count = mask.sum(-1)
    mean_age = (np.where(sel_valid, sel_age, 0.0).sum(-1) / np.maximum(count, 1.0))

    # tasks: the K_TASK nearest open known ones
    txy = np.asarray(task_xy, dtype=np.float64)
    tdx, tdy = txy[..., 0] - xy[..., None, 0], txy[..., 1] - xy[..., None, 1]
    td = np.hypot(tdx, tdy)
    tkey = np.where(task_open, td, np.inf)
    M = tkey.shape[-1]
    kt = min(K_TASK, M)
    if M:
        torder = np.argsort(tkey, axis=-1, kind="stable")[..., :kt]
        tt = lambda a: np.take_along_axis(a, torder, axis=-1)   # noqa: E731
        tvalid = tt(task_open)
        tk = np.stack([tt(tdx) / TASK_SCALE, tt(tdy) / TASK_SCALE, tt(td) / TASK_SCALE,
                       np.ones(tvalid.shape)], axis=-1)
        tk = np.where(tvalid[..., None], tk, 0.0)
    else:
        tk = np.zeros(B + (0, 4))
    if kt < K_TASK:
        tk = np.concatenate([tk, np.zeros(B + (K_TASK - kt, 4))], axis=-2)
    n_open = task_open.sum(-1) if M else np.zeros(B)

    # coverage: visited bits and the offset to the nearest unvisited cell centre
    cc = cell_centres(arena)
    cdx, cdy = cc[:, 0] - xy[..., None, 0], cc[:, 1] - xy[..., None, 1]
    ckey = np.where(visited, np.inf, np.hypot(cdx, cdy))
    ci = np.argmin(ckey, axis=-1)[..., None]
    any_left = np.isfinite(np.take_along_axis(ckey, ci, axis=-1))[..., 0]
    ux = np.where(any_left, np.take_along_axis(cdx, ci, axis=-1)[..., 0] / TASK_SCALE, 0.0)
    uy = np.where(any_left, np.take_along_axis(cdy, ci, axis=-1)[..., 0] / TASK_SCALE, 0.0)

    own = np.concatenate([
        np.stack([xy[..., 0] / w * 2 - 1, xy[..., 1] / h * 2 - 1, v[..., 0] / vmax,
                  v[..., 1] / vmax, np.asarray(id_frac, dtype=np.float64) * np.ones(B),
                  np.minimum(n_open, K_TASK) / K_TASK], axis=-1),
        np.stack([count / K_NBR, mean_age / AGE_SCALE], axis=-1),
        np.asarray(scan, dtype=np.float64) / scan_range,
        tk.reshape(B + (4 * K_TASK,)),
        visited.astype(np.float64),
        np.stack([ux, uy, any_left.astype(np.float64)], axis=-1),
    ], axis=-1)
    out = np.concatenate([own, nb.reshape(B + (K_NBR * NBR_DIM,)), mask], axis=-1)
    return out.astype(np.float32)
