"""What a learned dispatcher decides: a target, chosen every decision period from a few
candidates, and the observation it chooses from. ONE pure numpy module for the twin and the
agent process.

Why targets and not velocities: allocation and flight are different problems. The agent's
own go-to, detour planner and ORCA already fly it safely (the same code the scripted swarm
flies); what learning is good at is the choice of *where to go*: which known task to take
given deadlines and teammates, and where to wait or patrol for tasks that have not appeared
yet. So the actor picks one of ``K_TASKS`` known open tasks, one of ``K_CELLS`` stale patrol
blocks, or "hold", every ``DECIDE_S`` seconds, and flies it until the next decision.

Why one module: the twin (``learn/``, batched over envs x agents) and the agent process
(``agent/dispatch.py``, one agent) must build the same candidates and the same numbers from
the same kind of belief, or the policy flown in the mesh is not the one trained. Both call
``decide_inputs``; only how they gather its inputs differs. Nothing here is ground truth:
the pose is the noisy fix, tasks are what the own sensor or a teammate's gossip reported
(with their deadlines), the coverage memory is the own + gossiped sweep times, and teammates
are what arrived over the radio (position, current target, message age).

Home sectors (``MacroSpec.sectors`` > 0): the arena is cut into that many rectangles, and
agent ``id`` owns sector ``id % sectors``. The first patrol candidate is then the best stale
block of the own sector; the others are the best blocks anywhere. Why: a greedy "stalest
near block" patrol lets teammates drift together and sweep the same ground, so a task that
arrives in a hole waits to be found (in-process, 9 of the 12 tasks a 15 s mission lost were
never seen by anyone). A fixed share of the ground, known to everyone from the id and
the arena alone, keeps every part swept on a period the size of a share, with no message.

The scripted rule on this observation (``teacher``): the nearest task that can still be
serviced in time and that no closer teammate is heading for; else the own sector's best
block (with sectors), or the best stale block nobody heads for; else hold. It is the imitation start, not the baseline: the baseline is
the scripted swarm itself (CBBA + persistent coverage + ORCA).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from agent.coverage import sector_grid, sector_of

K_TASKS = 4            # task candidates (nearest open known tasks)
K_CELLS = 4            # patrol candidates (best stale blocks)
N_ACTIONS = K_TASKS + K_CELLS + 1      # ... and hold (the last action, always valid)
HOLD = N_ACTIONS - 1
K_MATES = 4            # teammate slots (nearest heard)
BLOCK = 2.0            # m, side of a patrol block (4 x 4 cells of the 0.5 m memory)
POOL = 5               # pooled staleness window around the agent, POOL x POOL blocks
DECIDE_S = 0.5         # s between decisions (the default; DispatchParams.decide_s)
CLAIM_R = 0.5          # m: a teammate's target this close to a task heads for that task
TASK_F = 8             # features per task candidate
CELL_F = 6             # features per patrol candidate
MATE_F = 6             # features per teammate slot
SELF_F = 8
OBS_DIM = SELF_F + K_TASKS * TASK_F + K_CELLS * CELL_F + POOL * POOL + K_MATES * MATE_F


@dataclass(frozen=True)
class MacroSpec:
    """What is fixed for a mission: the arena, the cruise speed, the time scales that
    normalize the features, and the coverage memory's cell."""
    arena: tuple[float, float]
    speed: float = 1.0
    horizon: float = 120.0          # s, the mission's length
    deadline: float = 30.0          # s, a task's deadline after it arrives (time-left scale)
    revisit: float = 20.0           # s, staleness scale (a cell this old is due again)
    cell: float = 0.5               # m, the coverage memory's cell
    radio_range: float = 6.0
    sectors: int = 0                # home sectors (0: none; agent id % sectors owns one)

    def flown_by(self, header: dict | None) -> "MacroSpec":
        """The scales an exported actor sees on this mission: those it was trained with (its
        header) where it has them, the mission's elsewhere. Home sectors: an actor trained
        without any flies without; one trained with them gets no more than the mission hands
        out (at n < 12 agents the world cuts the arena into n), and a mission without any
        (e.g. the static ``service`` task) leaves it the count it was trained with. The agent
        and the twin both call this, so an actor sees the same numbers in both. ``None``: no
        actor (the teacher), the mission's scales."""
        if header is None:
            return self
        trained = int(header.get("sectors", 0))
        return replace(
            self, horizon=float(header.get("horizon_s", self.horizon)),
            deadline=float(header.get("deadline_scale_s", self.deadline)),
            revisit=float(header.get("revisit_s", self.revisit)),
            radio_range=float(header.get("mate_range_m", self.radio_range)),
            sectors=min(trained, self.sectors) if self.sectors > 0 else trained)

    @property
    def blocks(self) -> tuple[int, int]:
        """(rows, cols) of patrol blocks."""
        return (max(1, int(np.ceil(self.arena[1] / BLOCK))),
                max(1, int(np.ceil(self.arena[0] / BLOCK))))

    @property
    def cells(self) -> tuple[int, int]:
        """(rows, cols) of the coverage memory."""
        return (max(1, int(np.ceil(self.arena[1] / self.cell))),
                max(1, int(np.ceil(self.arena[0] / self.cell))))

    def sector_grid(self) -> tuple[int, int]:
        """(rows, cols) of the home sectors (``agent.coverage.sector_grid``)."""
        return sector_grid(self.arena, self.sectors)

    def block_sector(self) -> np.ndarray:
        """(rows * cols,) the home sector of each patrol block (by its centre), -1 without
        sectors."""
        c = self.block_centres()
        if self.sectors <= 0:
            return np.full(len(c), -1, dtype=np.int64)
        return sector_of(c[:, 0], c[:, 1], self.arena, self.sectors)

    def block_centres(self) -> np.ndarray:
        """(rows * cols, 2) centres of the patrol blocks, row-major, clipped to the arena."""
        r, c = self.blocks
        w, h = self.arena
        xs = np.minimum((np.arange(c) + 0.5) * BLOCK, w - 0.25)
        ys = np.minimum((np.arange(r) + 0.5) * BLOCK, h - 0.25)
        X, Y = np.meshgrid(xs, ys)
        return np.stack([X.ravel(), Y.ravel()], axis=1)


def block_staleness(spec: MacroSpec, seen: np.ndarray, now) -> np.ndarray:
    """(B, rows*cols) mean staleness of each patrol block in units of ``revisit`` (capped at
    3; a cell never swept counts as 3). ``seen``: (B, ny, nx) last sweep time per memory cell
    (-inf: never), ``now``: (B,) or a scalar, on the same clock."""
    seen = np.asarray(seen, dtype=np.float64)
    B = seen.shape[0]
    ny, nx = seen.shape[1:]
    age = np.minimum((np.asarray(now, dtype=np.float64).reshape(-1, 1, 1) - seen) / spec.revisit,
                     3.0)
    r, c = spec.blocks
    k = int(round(BLOCK / spec.cell))
    if (ny, nx) == (r * k, c * k):           # the blocks tile the memory exactly
        return age.reshape(B, r, k, c, k).mean(axis=(2, 4)).reshape(B, r * c)
    pad = np.full((B, r * k, c * k), np.nan)
    pad[:, :ny, :nx] = age
    return np.nanmean(pad.reshape(B, r, k, c, k), axis=(2, 4)).reshape(B, r * c)


@dataclass
class DecideInputs:
    """What the actor sees and may choose, for B agents."""
    obs: np.ndarray        # (B, OBS_DIM) float32
    mask: np.ndarray       # (B, N_ACTIONS) bool: valid actions (hold always)
    target: np.ndarray     # (B, N_ACTIONS, 2) where each action flies to (hold: own position)
    task_id: np.ndarray    # (B, N_ACTIONS) the task an action heads for (-1: none)
    homed: bool = False    # the first patrol candidate is the own home sector's best block


def decide_inputs(spec: MacroSpec, xy, v, now, t_m, task_xy, task_due, task_service,
                  task_id, task_valid, seen, mate_rel, mate_tgt_rel, mate_age, mate_valid,
                  agent_id=None) -> DecideInputs:
    """Candidates and observation for B agents (every input has the leading batch B).

    xy, v (B, 2): own position and velocity fixes; now (B,): the clock ``seen`` is on; t_m
    (B,): mission time (s); task_xy (B, M, 2), task_due (B, M) mission time of the deadline
    (inf: none), task_service (B, M) s, task_id (B, M) int, task_valid (B, M) bool: the known
    open tasks (any order); seen (B, ny, nx) last sweep time per memory cell; mate_rel (B, J,
    2) heard teammate position minus own, mate_tgt_rel (B, J, 2) its current target minus
    own (nan: none), mate_age (B, J) message age s, mate_valid (B, J) bool; agent_id (B,)
    int: whose home sector the first patrol candidate is in (with ``spec.sectors``).
    """
    xy = np.asarray(xy, dtype=np.float64)
    B = xy.shape[0]
    w, h = spec.arena
    diag = float(np.hypot(w, h))
    sp = max(spec.speed, 1e-6)
    t_m = np.broadcast_to(np.asarray(t_m, dtype=np.float64), (B,))
    obs = np.zeros((B, OBS_DIM), dtype=np.float32)
    mask = np.zeros((B, N_ACTIONS), dtype=bool)
    mask[:, HOLD] = True
    target = np.repeat(xy[:, None, :], N_ACTIONS, axis=1).copy()
    tid = np.full((B, N_ACTIONS), -1, dtype=np.int64)

    # teammates: the nearest K_MATES heard
    mrel = np.asarray(mate_rel, dtype=np.float64).reshape(B, -1, 2)
    mtgt = np.asarray(mate_tgt_rel, dtype=np.float64).reshape(B, -1, 2)
    mage = np.asarray(mate_age, dtype=np.float64).reshape(B, -1)
    mval = np.asarray(mate_valid, dtype=bool).reshape(B, -1)
    mate_pos = xy[:, None, :] + mrel                          # (B, J, 2)
    mate_goal = xy[:, None, :] + mtgt
    has_goal = mval & np.isfinite(mtgt).all(-1)

    # -- task candidates
    txy = np.asarray(task_xy, dtype=np.float64).reshape(B, -1, 2)
    M = txy.shape[1]
    tval = np.asarray(task_valid, dtype=bool).reshape(B, M)
    due = np.asarray(task_due, dtype=np.float64).reshape(B, M)
    serv = np.asarray(task_service, dtype=np.float64).reshape(B, M)
    ids = np.asarray(task_id, dtype=np.int64).reshape(B, M)
    d_me = np.hypot(txy[..., 0] - xy[:, None, 0], txy[..., 1] - xy[:, None, 1])   # (B, M)
    left = np.where(np.isfinite(due), due - t_m[:, None], spec.deadline * 3)
    slack = left - d_me / sp - serv                      # s to spare if I go straight there
    # teammates heading for each task, and the closest of them
    if mrel.shape[1]:
        g = np.hypot(mate_goal[:, None, :, 0] - txy[:, :, None, 0],
                     mate_goal[:, None, :, 1] - txy[:, :, None, 1])        # (B, M, J)
        heads = has_goal[:, None, :] & (g <= CLAIM_R)
        d_mate = np.hypot(mate_pos[:, None, :, 0] - txy[:, :, None, 0],
                          mate_pos[:, None, :, 1] - txy[:, :, None, 1])
        n_heads = heads.sum(-1)
        closest = np.where(heads, d_mate, np.inf).min(-1)
        nearest_mate = np.where(mval[:, None, :], d_mate, np.inf).min(-1)
    else:
        n_heads = np.zeros((B, M), dtype=np.int64)
        closest = np.full((B, M), np.inf)
        nearest_mate = np.full((B, M), np.inf)
    order = np.argsort(np.where(tval, d_me, np.inf), axis=1, kind="stable")[:, :K_TASKS]
    for k in range(min(K_TASKS, M)):
        j = order[:, k]
        b = np.arange(B)
        ok = tval[b, j]
        base = SELF_F + k * TASK_F
        rel = txy[b, j] - xy
        feats = np.stack([rel[:, 0] / w, rel[:, 1] / h, d_me[b, j] / diag,
                          np.clip(left[b, j] / spec.deadline, -1.0, 1.0),
                          np.clip(slack[b, j] / spec.deadline, -1.0, 1.0),
                          np.minimum(n_heads[b, j], 3) / 3.0,
                          np.clip((closest[b, j] - d_me[b, j]) / diag, -1.0, 1.0)
                          * np.isfinite(closest[b, j]),
                          np.clip(np.where(np.isfinite(nearest_mate[b, j]),
                                           nearest_mate[b, j], diag) / diag, 0.0, 1.0)], axis=1)
        obs[:, base:base + TASK_F] = np.where(ok[:, None], feats, 0.0)
        mask[:, k] = ok
        target[:, k] = np.where(ok[:, None], txy[b, j], xy)
        tid[:, k] = np.where(ok, ids[b, j], -1)

    # -- patrol candidates: the best stale blocks (staleness minus distance, in revisits)
    stale = block_staleness(spec, seen, now)                 # (B, nb)
    centres = spec.block_centres()                           # (nb, 2)
    d_b = np.hypot(centres[None, :, 0] - xy[:, None, 0], centres[None, :, 1] - xy[:, None, 1])
    score = stale - d_b / (sp * spec.revisit)
    b = np.arange(B)
    if spec.sectors > 0 and agent_id is not None:
        # the first candidate: the own home sector's best block; then the best anywhere
        home = np.asarray(agent_id, dtype=np.int64).reshape(B) % spec.sectors
        mine = spec.block_sector()[None, :] == home[:, None]
        first = np.argmax(np.where(mine, score, -np.inf), axis=1)
        rest = score.copy()
        rest[b, first] = -np.inf
        best = np.concatenate([first[:, None], np.argsort(-rest, axis=1, kind="stable")
                               [:, :K_CELLS - 1]], axis=1)
    else:
        best = np.argsort(-score, axis=1, kind="stable")[:, :K_CELLS]
    for k in range(min(K_CELLS, best.shape[1])):
        q = best[:, k]
        a = K_TASKS + k
        base = SELF_F + K_TASKS * TASK_F + k * CELL_F
        cq = centres[q]                                            # (B, 2)
        rel = cq - xy
        if mrel.shape[1]:                # teammates heading near it, and the nearest one
            gq = np.hypot(mate_goal[..., 0] - cq[:, None, 0], mate_goal[..., 1] - cq[:, None, 1])
            taken = (has_goal & (gq <= BLOCK)).any(-1)
            mq = np.where(mval, np.hypot(mate_pos[..., 0] - cq[:, None, 0],
                                         mate_pos[..., 1] - cq[:, None, 1]), np.inf).min(-1)
        else:
            taken, mq = np.zeros(B, dtype=bool), np.full(B, np.inf)
        obs[:, base:base + CELL_F] = np.stack([
            rel[:, 0] / w, rel[:, 1] / h, d_b[b, q] / diag, stale[b, q] / 3.0,
            taken.astype(np.float64),
            np.clip(np.where(np.isfinite(mq), mq, diag) / diag, 0.0, 1.0)], axis=1)
        mask[:, a] = True
        target[:, a] = cq

    # -- pooled staleness around the agent (POOL x POOL blocks; outside the arena: -1)
    r_, c_ = spec.blocks
    br = np.clip((xy[:, 1] / BLOCK).astype(np.int64), 0, r_ - 1)
    bc = np.clip((xy[:, 0] / BLOCK).astype(np.int64), 0, c_ - 1)
    off = np.arange(POOL) - POOL // 2
    rr = br[:, None, None] + off[None, :, None]
    cc = bc[:, None, None] + off[None, None, :]
    inside = (rr >= 0) & (rr < r_) & (cc >= 0) & (cc < c_)
    flat = np.clip(rr, 0, r_ - 1) * c_ + np.clip(cc, 0, c_ - 1)
    pooled = np.where(inside, np.take_along_axis(stale, flat.reshape(B, -1), 1).reshape(
        B, POOL, POOL) / 3.0, -1.0)
    base = SELF_F + K_TASKS * TASK_F + K_CELLS * CELL_F
    obs[:, base:base + POOL * POOL] = pooled.reshape(B, -1)

    # -- teammates, nearest first
    base += POOL * POOL
    if mrel.shape[1]:
        dm = np.where(mval, np.hypot(mrel[..., 0], mrel[..., 1]), np.inf)
        near = np.argsort(dm, axis=1, kind="stable")[:, :K_MATES]
        for k in range(near.shape[1]):
            j = near[:, k]
            ok = mval[b, j]
            gl = np.where(has_goal[b, j][:, None], mtgt[b, j], 0.0)
            f = np.stack([mrel[b, j, 0] / spec.radio_range, mrel[b, j, 1] / spec.radio_range,
                          gl[:, 0] / w, gl[:, 1] / h, has_goal[b, j].astype(np.float64),
                          np.minimum(mage[b, j], 2.0) / 2.0], axis=1)
            obs[:, base + k * MATE_F:base + (k + 1) * MATE_F] = np.where(ok[:, None], f, 0.0)

    # -- own features
    vv = np.asarray(v, dtype=np.float64)
    n_open = tval.sum(-1)
    obs[:, :SELF_F] = np.stack([
        xy[:, 0] / w * 2 - 1, xy[:, 1] / h * 2 - 1, vv[:, 0] / sp, vv[:, 1] / sp,
        np.clip(t_m / spec.horizon, 0.0, 1.5), np.minimum(n_open, 8) / 8.0,
        stale.mean(-1) / 3.0, np.minimum(mval.sum(-1), K_MATES) / K_MATES], axis=1)
    return DecideInputs(obs, mask, target, tid,
                        homed=bool(spec.sectors > 0 and agent_id is not None))


def teacher(inp: DecideInputs) -> np.ndarray:
    """The scripted rule on this observation, (B,) action indices: the nearest task that can
    still be serviced in time and that no closer teammate heads for; else, with home
    sectors (``inp.homed``), the own sector's best block (the first patrol candidate); else the
    stalest-nearest patrol block nobody heads for; else the best block; else hold."""
    B = inp.obs.shape[0]
    out = np.full(B, HOLD, dtype=np.int64)
    for b in range(B):
        o = inp.obs[b]
        for k in range(K_TASKS):
            base = SELF_F + k * TASK_F
            if inp.mask[b, k] and o[base + 4] > 0.0 and not (o[base + 5] > 0 and o[base + 6] < 0):
                out[b] = k
                break
        else:
            if inp.homed and inp.mask[b, K_TASKS]:
                out[b] = K_TASKS
                continue
            for k in range(K_CELLS):
                base = SELF_F + K_TASKS * TASK_F + k * CELL_F
                if inp.mask[b, K_TASKS + k] and o[base + 4] == 0.0:
                    out[b] = K_TASKS + k
                    break
            else:
                if inp.mask[b, K_TASKS]:
                    out[b] = K_TASKS
    return out
