"""One model of the world: the world core (pymunk physics, its scans, the broker's radio model,
the coordination plugin's placement and service judge) and the twin (E = 1) given the same
scenario, seed and states agree EVENT BY EVENT: the same starts and tasks from the seed, the
same heartbeat deliveries (who hears which heartbeat, with what delay), the same scans, the
same task sensor readings and the same service events (in process, no Zenoh).

Physics differs a little between pymunk and the twin's integrator, so the twin's models are
fed the world's truth each tick (the world core's trajectory), as the issue asks."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import need  # noqa: E402

need("numba")

from learn.layout import WorldDraws  # noqa: E402
from learn.twin import MAX_LAG, Twin, TwinSpec, link  # noqa: E402
from mesh.params import parse  # noqa: E402
from mesh.tasks import TaskBoard, can_service, tasks_summary  # noqa: E402
from world.config import PhysicsConfig, RadioConfig, RunConfig, Scenario  # noqa: E402
from world.core import WorldCore  # noqa: E402
from world.model.placement import run_tasks  # noqa: E402
from world.model.radio import radio_key  # noqa: E402
from world.params import TaskParams  # noqa: E402
from world.radio import RadioModel  # noqa: E402

CASES = [("learn/scenarios/service.toml", 12, 4), ("hetero", 12, 2),
         ("learn/scenarios/arrivals.toml", 12, 5)]


def world_run(name, n, seed):
    """The world's side: its core, its tasks as the coordination plugin places them and
    judges them, and the broker's radio model (a lossy, delayed radio)."""
    sc, phys = Scenario.load(name), PhysicsConfig()
    radio = RadioConfig(range=sc.radio_range, base_loss=0.05, edge_loss=0.4, delay_ms=20.0,
                        jitter_ms=70.0)
    core = WorldCore(RunConfig(agents=n, seed=seed, rate=20.0), sc, phys, radio)
    tp = parse(TaskParams, sc.params)
    ts = run_tasks(tp, n, core.spawn, core.arena.free_at, seed, sc.arena, sc.duration)
    ro = core.roster
    able = (lambda a, t: can_service(ro.of(a).capabilities, ro.of(a).payload, t)) \
        if ro.declared else None
    board = TaskBoard(ts.tasks, tp.task_sense_r, tp.service_tol, able=able, arrive=ts.arrive,
                      expire=ts.expire)
    return sc, core, ts, board, RadioModel(radio, seed), radio


def controller(core, board, rng):
    """Commands that fly each agent to a task it may do and hold it there (service events),
    with some noise."""
    ids, pos, _ = core.arena.state()
    t = core.sim_t
    open_ = np.flatnonzero(board.open_at(t))
    out = {}
    for k, i in enumerate(ids):
        mine = [j for j in open_ if j not in board.serviced
                and (board.able is None or board.able(i, board.tasks[j]))]
        if not mine:
            out[i] = tuple(rng.uniform(-1, 1, 2))
            continue
        j = mine[i % len(mine)]
        d = board.xy[j] - pos[k]
        dist = float(np.hypot(*d))
        v = d / dist * min(1.0, 2.0 * dist) if dist > 0.05 else np.zeros(2)
        out[i] = tuple(v + rng.normal(0, 0.05, 2))
    return out


@pytest.mark.parametrize("name,n,seed", CASES)
def test_world_and_twin_agree_event_by_event(name, n, seed):
    sc, core, ts, board, model, radio = world_run(name, n, seed)
    spec = TwinSpec.from_scenario(sc, n_agents=n, radio=radio)
    tw = Twin(spec, 1, seed=0, auto_reset=False)
    tw.reset()
    tw.set_seed(0, seed)
    # the same draws from the seed: starts, every task (static, lift, arriving), radio key
    assert np.array_equal(tw.pos[0], np.asarray(core.spawn))
    assert tw.task_list[0] == ts.tasks and len(ts) <= tw.M
    assert np.array_equal(tw.task_arrive[0, :len(ts)], ts.arrive)
    assert np.array_equal(tw.task_expire[0, :len(ts)], ts.expire)
    assert int(tw.rkey[0]) == model.key == radio_key(seed)
    assert np.array_equal(tw.radius, core.arena.radii(range(n)))
    rng = np.random.default_rng(seed)
    core.membership(set(range(n)))
    rate = core.cfg.rate
    heard = serviced = sensed = hits = 0
    delays = []
    for tick in range(1, 601):                           # 30 s
        cmds = controller(core, board, rng) if tick % 4 == 1 else cmds
        for _ in range(core.steps_per_tick):
            for i, v in cmds.items():
                core.command(i, *v, core.sim_t)
            core.step(core.sim_t)
        out = core.tick(core.sim_t)
        snap, t = out.view.snap, out.view.sim_t
        # the twin gets the world's truth of this tick, and its clock
        tw.pos[0] = snap.pos
        tw.vel[0] = snap.vel
        tw.k[0] = core.k // core.steps_per_tick
        assert tw.now()[0] == t
        # scans and the task sensor
        tw.sense()
        scans = np.array([o.scan for o in out.obs])
        assert np.abs(scans - tw.scan_out[0]).max() <= 1e-9
        hits += int((scans < spec.phys.scan_range).sum())
        for i in range(n):
            r = core.roster.of(i).task_sense_r if core.roster.declared else None
            want = [row[0] for row in board.sensed(snap.pos[i], r, t)]
            got = np.flatnonzero(tw.seen[0, i]).tolist()
            assert got == want, (tick, i)
            sensed += len(want)
        # heartbeats: every agent sends its tick-th; the broker's model routes them against
        # this tick's truth, the twin's radio routes the same ones
        senders = np.arange(n)
        d = model.route(senders, np.full(n, tick), snap, t)
        tw.route()
        assert np.array_equal(tw.hb_seq[0], np.full(n, tick))
        world = {(int(senders[p]), int(r)): float(s) for p, r, s in
                 zip(d.packet, d.receiver, d.delay_s)}
        lagq = tw.lagq[tw.kg % MAX_LAG, 0]
        twin = {(i, j) for i in range(n) for j in range(n) if lagq[i, j] >= 0}
        assert twin == set(world), tick
        for (i, j), delay_s in world.items():
            dist = float(np.hypot(*(snap.pos[i] - snap.pos[j])))
            ok, ms = link(tw.rkey[0], np.uint64(i), np.uint64(tick), np.uint64(j), dist,
                          tw.ranges[i], radio.base_loss, radio.edge_loss, radio.delay_ms,
                          radio.jitter_ms)
            assert ok and ms / 1000.0 == delay_s
            assert lagq[i, j] == min(int(delay_s / spec.period), MAX_LAG - 2)
            delays.append(delay_s)
        heard += len(world)
        # the service judge
        before = dict(board.serviced)
        board.judge(snap, 1.0 / rate, t)
        tw.judge(np.array([t]))
        new_w = {j: v for j, v in board.serviced.items() if j not in before}
        new_t = {int(j): (int(tw.serviced_by[0, j]), round(float(tw.serviced_t[0, j]), 3))
                 for j in np.flatnonzero(tw.serviced_t[0] == t)}
        assert new_t == new_w, tick
        serviced += len(new_w)
        assert {(j, a) for j, a in zip(*np.nonzero(tw.violated[0]))} == board.violations
    # the run exercised every model
    assert heard > 1000 and len(set(delays)) > 100 and hits > 100 and sensed > 50
    assert serviced >= 3, serviced
    summary = tasks_summary(board, t)
    assert summary["serviced_in_time"] == int((tw.serviced_t[0] >= 0).sum())
    if name.endswith("arrivals.toml"):
        assert summary["arriving"] > 0 and summary["arrived"] > 6
    if name == "hetero":
        assert any(len(x) == 5 for x in ts.tasks)               # lift tasks at the depot


def test_evaluation_draws_are_the_worlds_placement_with_lift_tasks():
    """The evaluation's twin episodes are the world runs of their seeds (``set_seed``:
    ``learn.layout.WorldDraws`` with the scenario's roster), lift tasks included."""
    from world.classes import roster_for
    sc, phys = Scenario.load("hetero"), PhysicsConfig()
    wd = WorldDraws(sc, phys, 12, roster_for(sc, phys, 12))
    for seed in (0, 3):
        _, core, ts, *_ = world_run("hetero", 12, seed)
        starts, got = wd.draw(seed)
        assert np.array_equal(starts, np.asarray(core.spawn))
        assert got.tasks == ts.tasks and np.array_equal(got.xy, ts.xy) and len(got.xy) == 12
        assert any(len(x) == 5 for x in got.tasks)              # lift tasks at the depot


def test_world_draws_are_the_world_cores_for_every_layout():
    for name in ("mission", "dense", "antipodal", "learn/scenarios/arrivals.toml"):
        sc = Scenario.load(name)
        wd = WorldDraws(sc, PhysicsConfig(), 12)
        for seed in (1, 2):
            _, core, ts, *_ = world_run(name, 12, seed)
            starts, got = wd.draw(seed)
            assert np.array_equal(starts, np.asarray(core.spawn)) and got.tasks == ts.tasks
