"""Policy improvement by rollouts in the twin: what each choice is worth, measured.

Why: after imitation the actor is its teacher, and PPO never leaves it. Its samples are the
teacher's choice almost every time, and one agent's 0.5 s choice moves the team's return
by less than the return's noise, so the advantage of an alternative is never measured
(docs/MILESTONES.md). Here it is measured directly, the textbook rollout step of policy
iteration (Bertsekas): from a visited state, for each acting agent and each of its valid
choices, a copy of the env flies that choice as a commitment (the agent keeps the target
until it is serviced, gone or reached, at most ``commit_s``) while every other decision is
the base policy's, for ``horizon_s``. The choice's value is the team's tasks serviced in
time in that window, averaged over ``reps`` futures. The first future is the env's own;
each of the others draws the arrivals that have not happened yet from another seed, so a
value does not hinge on where the next task happens to appear. Every choice of one state
shares each future's arrivals and radio draws (common random numbers), so the differences
are what the choice did.

The improved policy is the argmax of those values (``improved_labels``); what it is worth
is scored on a future it was not chosen on (``heldout_gain``). ``bench/rollout_headroom.py``
measures that along the teacher's episodes. Pure numpy on the twin's arrays; no torch.
"""

from __future__ import annotations

import numpy as np

from agent import macro

# the twin's arrays that are not per env, and those whose env axis is the second
STATIC = frozenset(("body", "radius", "sense_r", "ranges", "edges", "owner", "corners",
                    "corner_dist"))
AXIS1 = frozenset(("cmd_q", "lagq", "hb_tick", "hb_pos", "hb_tgt", "hb_t"))


def env_arrays(tw):
    """(name, env axis) of every per-env array of a DispatchTwin."""
    for k, v in vars(tw).items():
        if isinstance(v, np.ndarray) and k not in STATIC:
            yield k, (1 if k in AXIS1 else 0)


def copy_env(dst, di, src, si: int) -> None:
    """Env ``si`` of ``src`` into env(s) ``di`` of ``dst`` (same scenario and agents): every
    per-env array, so the copy flies on exactly as the original would."""
    for k, ax in env_arrays(src):
        a, b = getattr(dst, k), getattr(src, k)
        if ax == 0:
            a[di] = b[si]
        else:
            a[:, di] = b[:, si, None] if np.ndim(di) else b[:, si]
    dst.kg = src.kg


def resample_future(tw, e: int, donor_seed: int) -> None:
    """Env ``e``'s arrivals still to come replaced by those of the world run of
    ``donor_seed`` after the same instant (the past and the open tasks are kept)."""
    now = float(tw.now()[e])
    _, ts = tw.draws.draw(int(donor_seed))
    arr = np.asarray(ts.arrive, dtype=float)
    later = np.nonzero(arr > now)[0]
    slots = np.nonzero(tw.arrive[e] > now)[0]
    m = min(len(later), len(slots))
    for s, j in zip(slots[:m], later[:m]):
        t = ts.tasks[j]
        tw.task_xy[e, s] = t[0], t[1]
        tw.service[e, s] = t[2]
        tw.arrive[e, s] = ts.arrive[j]
        tw.expire[e, s] = ts.expire[j]
    tw.arrive[e, slots[m:]] = np.inf
    tw.expire[e, slots[m:]] = np.inf


def _held(inp, b: int, kind: int, tid: int, xy: np.ndarray) -> int:
    """The candidate index of row ``b`` that is still the committed choice, else -1."""
    if kind == 2:
        return macro.HOLD
    if kind == 0:
        hit = np.nonzero(inp.mask[b, :macro.K_TASKS] & (inp.task_id[b, :macro.K_TASKS] == tid))[0]
        return int(hit[0]) if len(hit) else -1
    c = np.arange(macro.K_TASKS, macro.HOLD)
    ok = inp.mask[b, c] & (np.abs(inp.target[b, c] - xy).sum(-1) < 1e-6)
    hit = c[ok]
    return int(hit[0]) if len(hit) else -1


def branch_values(src, e: int, branch, policy, horizon_s: float = 20.0,
                  commit_s: float = 10.0, reps: int = 2, seed: int = 0) -> np.ndarray:
    """Values of choices in env ``e`` of ``src`` at its current decision.

    ``branch``: a DispatchTwin with at least ``len(choices) * reps`` envs, reused as scratch.
    Returns (N, N_ACTIONS, reps) team tasks serviced in time within ``horizon_s``, NaN where
    the agent does not act now or the choice is not valid. ``policy(inp) -> (B,)`` makes
    every decision but the committed one (the base policy being improved)."""
    N, A = src.N, macro.N_ACTIONS
    inp0 = src.decide_inputs()
    rows = slice(e * N, (e + 1) * N)
    mask0 = inp0.mask[rows]
    acting = src.acting()[e]
    choices = [(i, a) for i in range(N) if acting[i] for a in range(A) if mask0[i, a]]
    out = np.full((N, A, reps), np.nan)
    if not choices:
        return out
    rng = np.random.default_rng(seed)
    donors = rng.integers(2**31 - 1, size=reps)
    per = branch.E // reps
    steps_h = max(1, int(round(horizon_s / (src.decide_every * src.spec.period))))
    steps_c = max(1, int(round(commit_s / (src.decide_every * src.spec.period))))
    left = int((src.spec.ticks - src.k[e]) // src.decide_every)
    steps_h = min(steps_h, left)
    for c0 in range(0, len(choices), per):
        chunk = choices[c0:c0 + per]
        n = len(chunk)
        for r in range(reps):
            d = np.arange(r * n, (r + 1) * n)
            copy_env(branch, d, src, e)
            if r:
                for di in d:
                    resample_future(branch, int(di), int(donors[r]))
        used = reps * n
        if used < branch.E:                        # idle scratch envs fly a copy too
            copy_env(branch, np.arange(used, branch.E), src, e)
        who = np.array([i for i, _ in chunk] * reps)
        act = np.array([a for _, a in chunk] * reps)
        # the commitment: the chosen task id, or the chosen block's centre, or hold
        tid0 = inp0.task_id[rows][who, np.minimum(act, macro.K_TASKS - 1)]
        kind = np.where(act < macro.K_TASKS, 0, np.where(act == macro.HOLD, 2, 1))
        xy0 = inp0.target[rows][who, act]
        live = np.ones(used, dtype=bool)
        total = np.zeros(branch.E)
        for s in range(steps_h):
            inp = branch.decide_inputs()
            a = np.asarray(policy(inp)).reshape(branch.E, N)
            acting_b = branch.acting()
            for b in range(used):
                if not live[b]:
                    continue
                row = b * N + who[b]
                if s == 0:
                    a[b, who[b]] = act[b]
                    continue
                if not acting_b[b, who[b]]:
                    continue                       # servicing: its own choice holds
                k = _held(inp, row, int(kind[b]), int(tid0[b]), xy0[b])
                hold_over = kind[b] == 2 and s * src.decide_every * src.spec.period >= 1.0
                if k < 0 or s >= steps_c or hold_over:
                    live[b] = False
                else:
                    a[b, who[b]] = k
            res = branch.step(inp, a)
            total += res["reward"]
        for r in range(reps):
            vals = total[r * n:(r + 1) * n]
            for (i, a_), v in zip(chunk, vals):
                out[i, a_, r] = v
    return out


def label(scenario: str, seeds: list[int], every: int = 10, horizon_s: float = 15.0,
          commit_s: float = 10.0, reps: int = 3, n_agents: int = 12, branch_envs: int = 144,
          log=print) -> dict:
    """Rollout values along the base policy's (the teacher's) own episodes, one state every
    ``every`` decisions per seed: per acting agent with two or more valid choices, its
    observation, mask, the teacher's choice and each choice's values (reps, NaN = invalid)."""
    from learn.dispatch_twin import DispatchTwin
    src = DispatchTwin(scenario, n_envs=len(seeds), n_agents=n_agents, seed=0)
    src.reset()
    for e, s in enumerate(seeds):
        src.set_seed(e, s)
    br = DispatchTwin(scenario, n_envs=branch_envs, n_agents=n_agents, seed=1)
    br.reset()
    N = n_agents
    out = {"obs": [], "mask": [], "teacher": [], "q": [], "seed": [], "t": []}
    n_dec = src.spec.ticks // src.decide_every
    for step in range(n_dec):
        inp = src.decide_inputs()
        teach = macro.teacher(inp)
        if step % every == every // 2:
            for e, s in enumerate(seeds):
                q = branch_values(src, e, br, macro.teacher, horizon_s=horizon_s,
                                  commit_s=commit_s, reps=reps, seed=s * 100003 + step)
                for i in range(N):
                    b = e * N + i
                    if (~np.isnan(q[i, :, 0])).sum() < 2:
                        continue
                    out["obs"].append(inp.obs[b])
                    out["mask"].append(inp.mask[b])
                    out["teacher"].append(teach[b])
                    out["q"].append(q[i])
                    out["seed"].append(s)
                    out["t"].append(float(src.now()[e]))
            log(f"decision {step}/{n_dec}: {len(out['obs'])} labelled")
        src.step(inp, teach.reshape(len(seeds), N))
    return {k: np.asarray(v) for k, v in out.items()}


def improved_labels(q: np.ndarray, teacher: np.ndarray, margin: float) -> np.ndarray:
    """The improved choice per row: the choice with the best mean value over the futures,
    where it beats the teacher's by at least ``margin`` tasks; the teacher's otherwise."""
    ok = ~np.isnan(q).any(-1)
    m = np.where(ok, np.where(ok[..., None], q, 0.0).mean(-1), -np.inf)
    best = np.argmax(m, axis=-1)
    rows = np.arange(len(q))
    return np.where(m[rows, best] - m[rows, teacher] >= margin, best, teacher)


def heldout_gain(q: np.ndarray, teacher: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """What the improved choice is worth where it was not chosen: per ordered pair of futures
    (a, b), the choice made on future a's values alone, scored on future b's against the
    teacher's choice; (pairs, rows). The in-sample gain (choose and score on the same
    futures) is biased up by the max over noisy values; this is not."""
    R = q.shape[-1]
    rows = np.arange(len(q))
    out = []
    for a in range(R):
        pick = improved_labels(q[..., a:a + 1], teacher, max(margin, 1e-9))
        for b in range(R):
            if b != a:
                out.append(q[rows, pick, b] - q[rows, teacher, b])
    return np.asarray(out)
