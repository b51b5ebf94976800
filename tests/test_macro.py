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
