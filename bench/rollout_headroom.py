"""Is the dispatcher's teacher improvable within its own choices? Rollout values in the twin.

    python bench/rollout_headroom.py                          # seeds 101-116: ~65 min, 2 CPUs
    python bench/rollout_headroom.py --save runs/headroom.npz # keep the values
    python bench/rollout_headroom.py --load runs/headroom.npz # the figures again, no rollouts

Along the teacher's own episodes, one state every ``--every`` decisions: for each acting
agent with two or more valid choices, every valid choice is flown as a commitment in a copy
of the env, the rest of the team on the teacher, and valued by the team's tasks serviced in
time within ``--horizon`` s, on ``--reps`` futures (the env's own and resampled arrivals:
``learn/improve.py``). It prints:
- ``in_sample_gain``: the best choice's value over the teacher's, chosen and scored on the
  same futures (biased up by the max over noisy values);
- ``heldout_gain``: the choice made on one future's values, scored on another's; per seed,
  then the mean over seeds with a bootstrap CI over seeds. This is what one step of policy
  improvement would buy per decision; if its CI holds 0, the teacher is the best rule the
  candidates allow as far as a one-step improvement can see, and no learner fitted to these
  values can beat it on them.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from learn.evaluate import seed_list  # noqa: E402
from learn.stats import describe  # noqa: E402


def _label(job):
    from learn.improve import label
    scenario, seeds, kw = job
    return label(scenario, seeds, log=lambda s: print(f"seeds {seeds[0]}-{seeds[-1]}: {s}",
                                                       flush=True), **kw)


def figures(res: dict, margin: float) -> dict:
    from learn.improve import heldout_gain, improved_labels
    q, t, seeds = res["q"], res["teacher"], res["seed"]
    ok = ~np.isnan(q[np.arange(len(q)), t]).any(-1)
    q, t, seeds = q[ok], t[ok], seeds[ok]
    rows = np.arange(len(q))
    lab = improved_labels(q, t, max(margin, 1e-9))
    m = np.where(np.isnan(q), 0.0, q).mean(-1)
    ho = heldout_gain(q, t, margin).mean(0)              # per row, over future pairs
    per_seed = [float(ho[seeds == s].mean()) for s in np.unique(seeds)]
    return {"rows": int(len(q)), "seeds": [int(s) for s in np.unique(seeds)],
            "teacher_choices": np.bincount(t, minlength=q.shape[1]).tolist(),
            "deviate_in_sample": round(float((lab != t).mean()), 4),
            "in_sample_gain": round(float((m[rows, lab] - m[rows, t]).mean()), 4),
            "heldout_gain_per_decision": describe(per_seed)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="learn/scenarios/dispatch.toml")
    p.add_argument("--seeds", default="101-116")
    p.add_argument("--every", type=int, default=10, help="decisions between labelled states")
    p.add_argument("--horizon", type=float, default=15.0, help="s each choice is valued over")
    p.add_argument("--commit", type=float, default=10.0, help="s a choice is held at most")
    p.add_argument("--reps", type=int, default=3, help="futures per state (>= 2)")
    p.add_argument("--margin", type=float, default=0.0,
                   help="tasks a choice must beat the teacher's by to be taken")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--save", default=None, help="write the values here (.npz)")
    p.add_argument("--load", default=None, help="report saved values, run nothing")
    a = p.parse_args(argv)
    if a.reps < 2:
        p.error("--reps must be >= 2 (a held-out future is needed)")
    t0 = time.time()
    if a.load:
        with np.load(a.load) as z:
            res = {k: z[k] for k in z.files}
    else:
        seeds = seed_list(a.seeds)
        chunks = [c.tolist() for c in np.array_split(seeds, max(1, a.workers)) if len(c)]
        kw = {"every": a.every, "horizon_s": a.horizon, "commit_s": a.commit, "reps": a.reps}
        with ProcessPoolExecutor(len(chunks)) as ex:
            parts = list(ex.map(_label, [(a.scenario, c, kw) for c in chunks]))
        res = {k: np.concatenate([p_[k] for p_ in parts]) for k in parts[0]}
        if a.save:
            Path(a.save).parent.mkdir(parents=True, exist_ok=True)
            np.savez(a.save, **res)
    out = figures(res, a.margin) | {"wall_s": round(time.time() - t0, 1),
                                    "settings": {k: v for k, v in vars(a).items()
                                                 if k not in ("save", "load")}}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
