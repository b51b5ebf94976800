"""The evaluation's statistics (pure): bootstrap CIs cover the mean, shrink with more seeds,
and a paired comparison says a win only when the per-seed differences' CI is above zero."""

import numpy as np

from learn.stats import bootstrap_ci, describe, paired


def test_bootstrap_ci_brackets_the_mean_and_narrows_with_more_seeds():
    rng = np.random.default_rng(1)
    small, large = rng.normal(0.6, 0.1, 5), rng.normal(0.6, 0.1, 80)
    lo_s, hi_s = bootstrap_ci(small)
    lo_l, hi_l = bootstrap_ci(large)
    assert lo_s <= small.mean() <= hi_s and lo_l <= large.mean() <= hi_l
    assert hi_l - lo_l < hi_s - lo_s
    assert bootstrap_ci([0.5]) is None
    assert bootstrap_ci([0.2, 0.4], seed=3) == bootstrap_ci([0.2, 0.4], seed=3)


def test_describe_counts_missing_runs_instead_of_dropping_them():
    d = describe([0.5, None, 0.7, float("nan")])
    assert d["n"] == 2 and d["missing"] == 2 and d["mean"] == 0.6


def test_paired_difference_finds_a_consistent_win_that_unpaired_spread_hides():
    # per-seed difficulty varies a lot, the controller's edge is small and consistent
    base = {s: 0.3 + 0.05 * s for s in range(10)}
    better = {s: v + 0.03 for s, v in base.items()}
    p = paired(better, base)
    assert p["ci_above_zero"] and p["ahead"] == 10 and p["seeds"] == 10
    assert abs(p["mean_diff"] - 0.03) < 1e-9
    # the unpaired CIs overlap: only pairing shows it
    lo_b, hi_b = bootstrap_ci(list(better.values()))
    lo_a, hi_a = bootstrap_ci(list(base.values()))
    assert lo_b < hi_a
    # no edge (wins and losses of the same size): not a win
    even = {s: v + (0.05 if s % 2 else -0.05) for s, v in base.items()}
    p0 = paired(even, base)
    assert not p0["ci_above_zero"] and p0["ahead"] == 5 and p0["behind"] == 5
    # a seed only one side has is named
    assert paired({1: 0.5, 2: 0.6}, {1: 0.4})["unpaired"] == [2]


def test_a_partial_evaluation_with_one_paired_seed_is_written_without_a_ci():
    """learn eval saves its table after every mesh run: one paired seed has a difference but
    no CI, and the table says so instead of failing."""
    from learn.evaluate import derive, markdown
    run = {"J": 0.8, "collisions_aa": 0, "collisions_ao": 1, "wait_p50_s": 6.0}
    res = {"scenario": "learn/scenarios/dispatch.toml",
           "mesh": {"scripted": {"9001": dict(run, J=0.75), "9002": dict(run, J=0.7)},
                    "learned_dr": {"9001": run}}}
    res["derived"] = derive(res)
    d = res["derived"]["vs_scripted"]["learned_dr"]
    assert d["seeds"] == 1 and d["ci"] is None
    md = markdown(res)
    assert "learned_dr +0.050 [no CI: < 2 seeds]" in md, md
