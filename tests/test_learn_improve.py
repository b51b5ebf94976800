"""Rollout values in the twin (learn/improve.py): a copied env is the original, a resampled
future keeps the past, every valid choice of every acting agent is valued, the improved label
leaves the teacher only by the margin, and the held-out gain scores a choice on another future."""

import numpy as np

from tests.conftest import need

need("numba")

from agent import macro  # noqa: E402
from learn.dispatch_twin import DispatchTwin  # noqa: E402
from learn.improve import (branch_values, copy_env, heldout_gain, improved_labels,  # noqa: E402
                           resample_future)
from learn.twin import P  # noqa: E402

SCENARIO = "learn/scenarios/dispatch.toml"


def _quiet(tw):
    """No fix noise and no kicks: the only draws left are the counter-based radio's."""
    for k in ("gps_sigma", "vel_sigma", "kick"):
        tw.prm[:, P[k]] = 0.0
    tw.fix[:] = tw.pos
    tw.fix_v[:] = tw.vel


def _fly(tw, steps):
    got = np.zeros(tw.E)
    for _ in range(steps):
        inp = tw.decide_inputs()
        got += tw.step(inp, macro.teacher(inp).reshape(tw.E, tw.N))["reward"]
    return got


def test_a_copied_env_flies_as_the_original():
    src = DispatchTwin(SCENARIO, n_envs=2, seed=0)
    src.reset()
    src.set_seed(0, 11)
    src.set_seed(1, 12)
    _quiet(src)
    _fly(src, 40)                                   # 20 s in: tasks known, radio in flight
    dst = DispatchTwin(SCENARIO, n_envs=3, seed=5)
    dst.reset()
    copy_env(dst, np.arange(3), src, 1)
    _quiet(dst)
    a = _fly(src, 30)
    b = _fly(dst, 30)
    assert np.all(b == a[1])
    assert a[1] > 0                                 # the window serviced something
    for e in range(3):
        np.testing.assert_array_equal(dst.pos[e], src.pos[1])
        np.testing.assert_array_equal(dst.serviced_t[e], src.serviced_t[1])


def test_a_resampled_future_keeps_the_past():
    tw = DispatchTwin(SCENARIO, n_envs=2, seed=0)
    tw.reset()
    tw.set_seed(0, 21)
    tw.set_seed(1, 21)
    _fly(tw, 60)
    now = float(tw.now()[1])
    past = tw.arrive[1] <= now
    before = tw.task_xy[1].copy(), tw.arrive[1].copy()
    resample_future(tw, 1, donor_seed=22)
    np.testing.assert_array_equal(tw.task_xy[1][past], before[0][past])
    np.testing.assert_array_equal(tw.arrive[1][past], before[1][past])
    fut = np.isfinite(tw.arrive[1]) & ~past
    assert fut.any() and np.all(tw.arrive[1][fut] > now)
    assert not np.array_equal(tw.task_xy[1][fut][:3], before[0][~past][:3])
    np.testing.assert_array_equal(tw.arrive[0], before[1])     # the other env untouched


def test_values_cover_each_acting_agents_valid_choices():
    src = DispatchTwin(SCENARIO, n_envs=1, seed=0)
    src.reset()
    src.set_seed(0, 31)
    _fly(src, 30)
    br = DispatchTwin(SCENARIO, n_envs=48, seed=1)
    br.reset()
    mask = src.decide_inputs().mask
    acting = src.acting()[0]
    q = branch_values(src, 0, br, macro.teacher, horizon_s=3.0, commit_s=2.0, reps=2, seed=4)
    assert q.shape == (src.N, macro.N_ACTIONS, 2)
    want = mask & acting[:, None]
    np.testing.assert_array_equal(~np.isnan(q[..., 0]), want)
    np.testing.assert_array_equal(~np.isnan(q[..., 1]), want)
    assert np.nanmin(q) >= 0


def test_the_improved_label_leaves_the_teacher_only_by_the_margin():
    q = np.full((3, macro.N_ACTIONS, 2), np.nan)
    q[:, 0] = [[1, 1]] * 3
    q[:, 2] = [[2, 1], [3, 2], [1, 1]]
    teacher = np.array([0, 0, 0])
    # mean gains over the teacher: 0.5, 1.5, 0
    np.testing.assert_array_equal(improved_labels(q, teacher, margin=1.0), [0, 2, 0])
    np.testing.assert_array_equal(improved_labels(q, teacher, margin=0.5), [2, 2, 0])


def test_the_heldout_gain_scores_a_choice_on_a_future_it_was_not_chosen_on():
    """Choice 2 looks best on future 0 and is worse on future 1: in-sample it gains, held out
    it loses (what a fitted learner would get)."""
    q = np.full((1, macro.N_ACTIONS, 2), np.nan)
    q[0, 0] = [1.0, 1.0]                  # the teacher's choice
    q[0, 2] = [3.0, 0.0]
    g = heldout_gain(q, np.array([0]))
    # chosen on future 0 (choice 2) scored on 1: -1; chosen on future 1 (the teacher's): 0
    np.testing.assert_array_equal(g, [[-1.0], [0.0]])
