"""The radio under load, for real: a dense flock where everyone hears nearly everyone, and
the antipodal crowd with CPU hogs on both cores beside the swarm. The radio must stay
timely (no queue turns into seconds of stale data) and stale data must cost speed, never a
collision."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import assert_no_orphans, cpu_ticks, load_summary, stolen_since

HOG = "import time\nend = time.time() + {s}\nwhile time.time() < end:\n    pass\n"


@pytest.mark.slow
@pytest.mark.quiet         # the other worker waits (tests/conftest.py: the suite on two workers)
def test_dense_flock_of_30_keeps_the_radio_timely(procs, tmp_path):
    """30 agents starting in an 8 x 8 m square (radio degree ~20, recorder and secure bus
    on): the radio's lag stays within a control period, nearly nothing is dropped as late,
    and the flock aligns.

    The p99 bound, measured (this test, seed 2027, on the project's 2-CPU AMD EPYC VM, 23 GB,
    alone under the heavy-job lock, the rest of the machine using <= 0.02 cores throughout):
    p99 25.8, 35.4, 27.6, 32.3, 27.2 ms (p50 13.2-14.3 ms, late 0-0.7 %). The bound is the
    quiet worst case 35.4 ms plus 40 %: 50 ms, one control period at 20 Hz. The milestone
    target, p99 <= 20 ms, is missed on every run.

    On 2026-12-24 it failed CI at p99 51.4 and 59.4 ms, then at 2.01 % late. The summary's
    per-second series (``latency_series_ms``) put all of it in the run's first 3-4 s
    (per-second p99 39-95 ms there, 25-42 ms after). The cause: Zenoh's shared memory, on
    by default, copied every message of 3 KB or more into a 16 MB pool per process, and each
    of the ~33 processes faulted the pools' pages in on first touch while the broker's pool
    wrapped once (~200 000 page faults a second across the agents). With it off
    (mesh/transport.py): whole-run p99 32.3 and 32.8 ms in two runs of the same command,
    then 29.3, 33.5 and 34.4 ms in three of this test (late 0.00-0.02 %), the first second
    at 41-53 ms and every later one like the rest. The bound is unchanged.

    On 2026-12-25 it failed CI at p99 69.0 ms with p50 23.0 ms, the whole run slow. The
    cause was the host: /proc/stat's steal column. Two runs of this test, back to back: 25 %
    of the box's CPU taken by the hypervisor, p99 83.0 ms (fail); 3 % taken, a pass. A
    2-CPU bound means nothing on a box that had 1.5, so a run with more than 10 % stolen is
    run once more, and the bounds apply to that run, with what was stolen in the message."""
    for attempt in (1, 2):
        before = cpu_ticks()
        p, summary, _, _ = procs.world("--agents", "30", "--scenario", "flock", "--duration",
                                       "15", "--seed", "2027",
                                       "--record", str(tmp_path / f"dense-{attempt}.mcap"))
        assert procs.wait(p, 180) == 0, procs.log(p)[-3000:]
        stolen = stolen_since(before)
        s = load_summary(summary)
        r = s["radio"]
        lat = r["latency_ms"]
        timely = (lat["p99"] is not None and lat["p99"] < 50.0
                  and r["late"]["total"] < 0.02 * r["delivered"]
                  and s["real_time_factor"] > 0.97)
        if timely or stolen <= 0.10:
            break
    assert s["agents_alive_end"] == 30
    assert r["mean_degree"] > 15                       # it is the dense case
    assert r["broker"]["final_account"] and r["broker"]["restarts"] == 0
    assert lat["p99"] is not None and lat["p99"] < 50.0, (lat, f"stolen {stolen:.1%}",
                                                          r["latency_series_ms"])
    assert r["late"]["total"] < 0.02 * r["delivered"], (r["late"], f"stolen {stolen:.1%}")
    # every packet and receiver is accounted for exactly once
    assert r["sent"] > 30 * 20 * 10
    assert r["broker"]["batches"] < r["delivered"] / 2   # batched: several packets per message
    assert s["order_parameter"]["steady_mean"] >= 0.95
    assert s["real_time_factor"] > 0.97, f"stolen {stolen:.1%}"
    assert_no_orphans(s["agent_pids"])


@pytest.mark.slow
@pytest.mark.quiet         # it fills both cores itself: what ran beside it would only starve
def test_antipodal_crowd_does_not_collide_with_cpu_hogs_beside_it(procs, tmp_path):
    """24 agents swap sides through the centre while two busy processes (at the swarm's own
    priority) compete for both CPUs: agents may run late and slow down, never collide."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG.format(s=120)]) for _ in range(2)]
    try:
        p, summary, _, _ = procs.world("--agents", "24", "--scenario", "antipodal", "--seed",
                                       "5", "--radio-loss", "0.1", "--radio-delay-ms", "50",
                                       "--no-record")
        assert procs.wait(p, 240) == 0, procs.log(p)[-3000:]
    finally:
        for h in hogs:
            h.kill()
            h.wait(timeout=10)
    s = load_summary(summary)
    a, c = s["avoidance"], s["collisions"]
    assert a["completed"], a
    assert c["judge_agent_agent"] == 0 and a["collisions"] == 0, a["events"][:5]
    assert a["min_separation"] > 0.0
    assert_no_orphans(s["agent_pids"])
