"""Tasks that arrive over the run and expire: the seeded arrival process, their placement, the
task sensor and the service judge seeing only open tasks, and the ``tasks`` summary (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mesh.params import parse
from mesh.tasks import TaskBoard, arrival_times, tasks_summary
from world.config import SCENARIO_DIR, PhysicsConfig, RadioConfig, RunConfig, Scenario
from world.core import WorldCore
from world.model.placement import run_tasks
from world.params import TaskParams
from world.spatial import Snapshot


def test_arrivals_are_a_seeded_poisson_process():
    a, b = arrival_times(0.5, 40.0, 7), arrival_times(0.5, 40.0, 7)
    assert np.array_equal(a, b) and not np.array_equal(a, arrival_times(0.5, 40.0, 8))
    assert (np.diff(a) > 0).all() and (a < 40.0).all() and (a > 0).all()
    counts = [len(arrival_times(0.5, 40.0, s)) for s in range(400)]
    assert np.mean(counts) == pytest.approx(20.0, abs=0.6)          # rate x time
    assert np.var(counts) == pytest.approx(20.0, rel=0.25)          # Poisson: var = mean
    assert len(arrival_times(0.0, 40.0, 1)) == 0 and len(arrival_times(1.0, 0.0, 1)) == 0


def test_default_params_place_no_arrivals_in_any_scenario():
    assert TaskParams().arrival_rate == 0.0
    for path in sorted(SCENARIO_DIR.glob("*.toml")):
        sc = Scenario.load(str(path))
        tp = parse(TaskParams, sc.params)
        if tp.arrival_rate:
            continue
        core = WorldCore(RunConfig(agents=8, seed=1), sc, PhysicsConfig(), RadioConfig())
        ts = run_tasks(tp, 8, core.spawn, core.arena.free_at, 1, sc.arena, sc.duration)
        assert not ts.arrive.any() and np.isinf(ts.expire).all(), path.name


def test_arriving_tasks_are_placed_on_free_ground_after_the_static_ones():
    sc = Scenario.load("learn/scenarios/arrivals.toml")
    tp = parse(TaskParams, sc.params)
    core = WorldCore(RunConfig(agents=12, seed=3), sc, PhysicsConfig(), RadioConfig())
    ts = run_tasks(tp, 12, core.spawn, core.arena.free_at, 3, sc.arena, sc.duration)
    times = arrival_times(tp.arrival_rate, tp.arrival_until_s, 3)
    assert len(ts) == 6 + len(times) and len(times) > 3
    assert np.array_equal(ts.arrive, np.concatenate([np.zeros(6), times]))
    assert np.array_equal(ts.expire[6:], times + tp.deadline_s) and np.isinf(ts.expire[:6]).all()
    xy = ts.xy
    gaps = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) + np.eye(len(xy)) * 9
    assert gaps.min() >= 1.0
    assert all(core.arena.free_at(x, y, 0.4) for x, y in xy)
    # the static tasks are what they were without arrivals (same draws)
    plain = run_tasks(parse(TaskParams, {**sc.params, "arrival_rate": 0.0}), 12, core.spawn,
                      core.arena.free_at, 3, sc.arena, sc.duration)
    assert plain.tasks == ts.tasks[:6]


def board_with_one_arrival():
    tasks = [(2.0, 2.0, 0.5), (6.0, 6.0, 0.5)]
    return TaskBoard(tasks, sense_r=1.0, tol=0.3, arrive=[0.0, 3.0], expire=[math.inf, 5.0])


def test_the_sensor_reports_a_task_only_between_arrival_and_deadline():
    b = board_with_one_arrival()
    at = (6.2, 6.0)
    assert b.sensed(at, now=2.95) == [] and [t[0] for t in b.sensed(at, now=3.0)] == [1]
    assert [t[0] for t in b.sensed(at, now=4.99)] == [1] and b.sensed(at, now=5.0) == []
    assert [t[0] for t in b.sensed(at)] == [1]               # no clock: as before (all)
    assert [t[0] for t in b.sensed((2.0, 2.5), now=0.0)] == [0]


def judge(b, pos, t0, t1, dt=0.05):
    snap = Snapshot(0.0, [0], np.array([pos]), np.zeros((1, 2)))
    for k in range(int(round((t1 - t0) / dt))):
        b.judge(snap, dt, round(t0 + (k + 1) * dt, 6))


def test_no_service_before_arrival_or_after_expiry_and_waits_are_counted():
    b = board_with_one_arrival()
    judge(b, (6.0, 6.0), 0.0, 2.9)                     # waiting where it will appear
    assert 1 not in b.serviced and not b.dwell
    judge(b, (6.0, 6.0), 2.9, 3.8)                     # it appears at 3.0: from then on,
    assert b.serviced[1][1] == pytest.approx(3.5)      # 11 ticks of 0.05 s (10 sum below 0.5)
    late = board_with_one_arrival()
    judge(late, (2.0, 2.0), 0.0, 1.0)                  # task 0, static: done at 0.55 s
    judge(late, (6.0, 6.0), 4.8, 6.0)                  # too late for task 1: it expired at 5
    assert 1 not in late.serviced and late.expired(6.0) == 1 and late.expired(4.9) == 0
    s = tasks_summary(late, 6.0)
    assert s == {"arrived": 2, "arriving": 1, "serviced_in_time": 1, "expired": 1,
                 "open_at_end": 0, "completion": 0.5, "wait_p50_s": 0.55, "wait_p90_s": 0.55,
                 "wait_mean_s": 0.55}
    s = tasks_summary(b, 3.8)
    assert s["serviced_in_time"] == 1 and s["wait_p50_s"] == pytest.approx(0.5)   # 3.0 -> 3.5
    assert tasks_summary(b, 2.0)["arrived"] == 1       # the arrival is not counted before


def test_summary_of_static_tasks():
    b = TaskBoard([(1.0, 1.0, 0.2), (5.0, 5.0, 0.2), (9.0, 9.0, 0.2)], sense_r=2.0, tol=0.3)
    judge(b, (1.0, 1.0), 0.0, 1.0)
    s = tasks_summary(b, 1.0)
    assert s["arrived"] == 3 and s["serviced_in_time"] == 1 and s["expired"] == 0
    assert s["completion"] == 0.3333 and s["wait_p50_s"] == pytest.approx(0.2)
    assert set(s) >= {"arrived", "serviced_in_time", "expired", "completion", "wait_p50_s",
                      "wait_p90_s"}
