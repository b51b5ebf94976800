"""The learned dispatcher's candidates and observation (pure): what it may choose, and the
scripted rule on the same observation."""

import numpy as np

from agent import macro
from agent.macro import HOLD, K_TASKS, MacroSpec, N_ACTIONS, OBS_DIM, decide_inputs, teacher


def _inputs(spec, xy, tasks, due, mates=(), mate_goals=(), seen=None, t_m=10.0):
    B = 1
    M = max(1, len(tasks))
    txy = np.zeros((B, M, 2))
    tdue = np.full((B, M), np.inf)
    tval = np.zeros((B, M), bool)
    for j, (p, d) in enumerate(zip(tasks, due)):
        txy[0, j], tdue[0, j], tval[0, j] = p, d, True
    J = max(1, len(mates))
    mrel = np.zeros((B, J, 2))
    mtgt = np.full((B, J, 2), np.nan)
    mval = np.zeros((B, J), bool)
    for k, (p, g) in enumerate(zip(mates, mate_goals)):
        mrel[0, k] = np.subtract(p, xy)
        if g is not None:
            mtgt[0, k] = np.subtract(g, xy)
        mval[0, k] = True
    ny, nx = spec.cells
    seen = np.full((B, ny, nx), 0.0) if seen is None else seen
    return decide_inputs(spec, np.array([xy], float), np.zeros((1, 2)), np.array([t_m]),
                         np.array([t_m]), txy, tdue, np.ones((B, M)), np.arange(M)[None],
                         tval, seen, mrel, mtgt, np.zeros((B, J)), mval)


def test_candidates_nearest_first_hold_always_valid_and_shapes():
    spec = MacroSpec(arena=(20.0, 20.0), deadline=30.0, revisit=20.0)
    inp = _inputs(spec, (5.0, 5.0), [(9.0, 5.0), (6.0, 5.0), (15.0, 15.0)], [40.0] * 3)
    assert inp.obs.shape == (1, OBS_DIM) and inp.mask.shape == (1, N_ACTIONS)
    assert inp.mask[0, HOLD] and inp.mask[0, :3].all() and not inp.mask[0, 3]
    assert list(inp.task_id[0, :3]) == [1, 0, 2]                     # nearest first
    assert np.allclose(inp.target[0, 0], (6.0, 5.0))
    assert np.allclose(inp.target[0, HOLD], (5.0, 5.0))
    assert inp.mask[0, K_TASKS:HOLD].all()                           # patrol blocks
    assert np.isfinite(inp.obs).all()


def test_teacher_skips_tasks_out_of_time_and_ones_a_closer_teammate_heads_for():
    spec = MacroSpec(arena=(20.0, 20.0), deadline=30.0, revisit=20.0)
    # the nearest task expires before I could service it: the next one
    inp = _inputs(spec, (5.0, 5.0), [(9.0, 5.0), (12.0, 5.0)], [12.0, 60.0], t_m=10.0)
    assert teacher(inp)[0] == 1
    # a teammate 0.5 m from the nearest task heads for it: mine is the other one
    inp = _inputs(spec, (5.0, 5.0), [(9.0, 5.0), (12.0, 5.0)], [60.0, 60.0],
                  mates=[(9.5, 5.0)], mate_goals=[(9.0, 5.0)])
    assert teacher(inp)[0] == 1
    # nothing known: the stalest block near me, never hold while a block is due
    ny, nx = spec.cells
    seen = np.full((1, ny, nx), 9.0)
    seen[0, :4, :4] = -np.inf                       # the block at (1, 1) was never swept
    inp = _inputs(spec, (3.0, 3.0), [], [], seen=seen)
    a = teacher(inp)[0]
    assert macro.K_TASKS <= a < HOLD and np.allclose(inp.target[0, a], (1.0, 1.0))


def test_home_sectors_tile_the_blocks_and_the_first_patrol_candidate_is_the_own_sectors():
    spec = MacroSpec(arena=(20.0, 20.0), deadline=30.0, revisit=20.0, sectors=12)
    assert spec.sector_grid() == (3, 4)
    sec = spec.block_sector()
    assert sorted(set(sec.tolist())) == list(range(12))           # every sector has blocks
    ny, nx = spec.cells
    seen = np.full((1, ny, nx), 9.0)
    seen[0, :4, :4] = -np.inf                 # the block at (1, 1), sector 0, never swept
    for me in (5, 17):                         # ids 5 and 17 both own sector 5
        inp = decide_inputs(spec, np.array([[1.5, 1.5]]), np.zeros((1, 2)), np.array([10.0]),
                            np.array([10.0]), np.zeros((1, 1, 2)), np.full((1, 1), np.inf),
                            np.ones((1, 1)), np.zeros((1, 1), int), np.zeros((1, 1), bool),
                            seen, np.zeros((1, 1, 2)), np.full((1, 1, 2), np.nan),
                            np.zeros((1, 1)), np.zeros((1, 1), bool), agent_id=np.array([me]))
        first = inp.target[0, K_TASKS]
        q = np.argmin(np.hypot(*(spec.block_centres() - first).T))
        assert inp.homed and sec[q] == me % 12
        # the stale block next to me is still a candidate, just not the first
        assert any(np.allclose(inp.target[0, K_TASKS + k], (1.0, 1.0)) for k in range(1, 4))
        assert teacher(inp)[0] == K_TASKS          # nothing known: the own sector
    # without an id (or without sectors) the candidates are the best blocks anywhere
    inp = _inputs(spec, (1.5, 1.5), [], [], seen=seen)
    assert not inp.homed and np.allclose(inp.target[0, K_TASKS], (1.0, 1.0))


def test_a_task_without_a_deadline_reads_as_one_with_the_whole_scale_ahead():
    """Time left and slack saturate at the deadline scale: a task with no deadline (the
    static service task) reads as a fresh one, not as 3 scales ahead where no trained actor
    has ever looked (the one trained on 10 s deadlines departed from its teacher on 59.6 %
    of service decisions); the teacher still takes it, and tasks with a deadline inside the
    scale read as before."""
    spec = MacroSpec(arena=(20.0, 20.0), deadline=10.0, revisit=20.0)
    inp = _inputs(spec, (5.0, 5.0), [(9.0, 5.0)], [np.inf], t_m=10.0)
    left, slack = inp.obs[0, macro.SELF_F + 3], inp.obs[0, macro.SELF_F + 4]
    assert left == 1.0 and slack == 1.0
    assert teacher(inp)[0] == 0
    inp = _inputs(spec, (5.0, 5.0), [(9.0, 5.0)], [18.0], t_m=10.0)      # 8 s of 10 left
    left, slack = inp.obs[0, macro.SELF_F + 3], inp.obs[0, macro.SELF_F + 4]
    assert np.isclose(left, 0.8) and np.isclose(slack, (8.0 - 4.0 - 1.0) / 10.0)


def test_an_actor_sees_the_scales_it_was_trained_with():
    """``MacroSpec.flown_by``: the header's horizon, deadline scale, revisit and radio range
    replace the mission's; home sectors: min(trained, the mission's), the trained count
    where the mission hands out none, none for an actor trained without."""
    m = MacroSpec(arena=(20.0, 20.0), horizon=60.0, deadline=10.0, revisit=20.0, sectors=0)
    h = {"horizon_s": 150.0, "deadline_scale_s": 10.0, "revisit_s": 10.0, "mate_range_m": 6.0,
         "sectors": 12}
    s = m.flown_by(h)
    assert (s.horizon, s.revisit, s.sectors, s.arena, s.cell) == (150.0, 10.0, 12, m.arena, m.cell)
    assert m.flown_by(None) is m and m.flown_by({}).sectors == 0
    six = MacroSpec(arena=(20.0, 20.0), sectors=6)
    assert six.flown_by(h).sectors == 6 and six.flown_by({"horizon_s": 1.0}).sectors == 0
    assert six.flown_by({}).sectors == 0 and six.flown_by(None).sectors == 6
