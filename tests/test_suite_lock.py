"""The lock that lets real-process tests run alone while the rest of the suite runs on two
workers (tests/conftest.py: SuiteLock): an exclusive holder overlaps nobody, shared holders
overlap each other, a waiting exclusive holder gets in while another worker keeps taking
the lock shared back to back, and nobody deadlocks. And the pure tests' CPU priority
(SCHED_IDLE beside the real ones) reaches every thread and child."""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
import threading
import time

import psutil

from tests.conftest import IDLE_OK, SuiteLock, requires, set_priority


def _worker(directory, plan, out):
    """Take the lock as ``plan`` says ([(mode, seconds), ...]); report each hold."""
    lock = SuiteLock(directory)
    for mode, hold in plan:
        lock.take(mode)
        t0 = time.monotonic()
        time.sleep(hold)
        t1 = time.monotonic()
        lock.drop()
        out.put((mode, t0, t1))


def _run(tmp_path, plans, timeout=30.0):
    ctx = mp.get_context("fork")
    out = ctx.Queue()
    ps = [ctx.Process(target=_worker, args=(str(tmp_path), plan, out)) for plan in plans]
    for p in ps:
        p.start()
    for p in ps:
        p.join(timeout)
    alive = [p for p in ps if p.is_alive()]
    for p in alive:
        p.kill()
    assert not alive, "a worker never got the lock (deadlock)"
    holds = [out.get(timeout=5) for _ in range(sum(len(p) for p in plans))]
    return holds


def test_alone_overlaps_nobody_and_shared_holders_overlap(tmp_path):
    plans = [[("shared", 0.3), ("alone", 0.2), ("shared", 0.3)],
             [("shared", 0.3), ("shared", 0.3), ("alone", 0.2), ("shared", 0.1)]]
    holds = _run(tmp_path, plans)
    alone = [(a, b) for m, a, b in holds if m == "alone"]
    assert len(alone) == 2
    for a0, a1 in alone:
        others = [(b0, b1) for m, b0, b1 in holds if (b0, b1) != (a0, a1)]
        assert all(b1 <= a0 + 1e-3 or b0 >= a1 - 1e-3 for b0, b1 in others), (a0, a1, holds)
    shared = sorted((a, b) for m, a, b in holds if m == "shared")
    assert any(s[0] < t[1] - 0.05 and t[0] < s[1] - 0.05 for s in shared for t in shared
               if s != t), "two shared holders never ran side by side"


def test_a_waiting_alone_holder_is_not_starved_by_back_to_back_shared_holds(tmp_path):
    hammer = [("shared", 0.05)] * 30                 # 1.5 s of shared holds, back to back
    holds = _run(tmp_path, [hammer, [("shared", 0.2), ("alone", 0.1)]])
    start = min(a for _, a, _ in holds)
    (a0, _), = [(a, b) for m, a, b in holds if m == "alone"]
    assert a0 - start < 1.0, f"the alone holder waited {a0 - start:.2f} s"


@requires(IDLE_OK, "needs root and SCHED_IDLE (the suite's priorities, tests/conftest.py)")
def test_the_pure_tests_priority_reaches_every_thread_and_child():
    """``set_priority(False)`` puts every thread of the worker (those started before it too,
    e.g. a kernel's pool) at SCHED_IDLE, and a process started then inherits it;
    ``set_priority(True)`` brings them all back."""
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    child = [sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"]
    idle = os.sched_getscheduler(0) == os.SCHED_IDLE          # this test's, as the suite set it
    try:
        set_priority(False)
        assert {os.sched_getscheduler(x.id) for x in psutil.Process().threads()} == \
            {os.SCHED_IDLE}
        assert int(subprocess.run(child, capture_output=True, text=True).stdout) == \
            os.SCHED_IDLE
        set_priority(True)
        assert {os.sched_getscheduler(x.id) for x in psutil.Process().threads()} == \
            {os.SCHED_OTHER}
        assert int(subprocess.run(child, capture_output=True, text=True).stdout) == \
            os.SCHED_OTHER
    finally:
        stop.set()
        t.join()
        set_priority(not idle)
