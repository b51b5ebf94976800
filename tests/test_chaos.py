"""Chaos suite. Each run combines several faults and asserts the mission figure.

The mixed plan for real (world, agent processes, the chaos process, Zenoh over TCP, the
secure bus): impostors at the router, a fuzz flood at the receivers' codecs, crashes and a
hang detected by liveliness. Liars against consensus are an algorithm check: in-process
(inproc/: the world core, the broker core and every agent's own core; the faults runner's
own firing logic respawns the liars with the same flags)."""

from __future__ import annotations

import pytest

from inproc.cli import run as inproc
from tests.conftest import ROOT, assert_no_orphans, load_summary

OPEN = str(ROOT / "examples" / "chaos" / "scenarios" / "open.toml")
PLANS = ROOT / "examples" / "chaos"


def consensus(method: str, F: int) -> list[str]:
    args = ["--consensus", method, "--F", str(F), "--noise", "actuation"]
    return [f"--agent-arg={a}" for a in args]


def chaos_run(procs, plan, duration: float, method: str, F: int, agents: int = 12) -> dict:
    p, summary, _, _ = procs.world("--agents", str(agents), "--scenario", OPEN, "--duration",
                                   str(duration), "--no-record", "--chaos", str(plan),
                                   *consensus(method, F))
    rc = procs.wait(p, timeout=duration + 90)
    assert rc == 0, procs.log(p)[-3000:]
    s = load_summary(summary)
    assert_no_orphans(s["agent_pids"])
    return s


def chaos_inproc(plan, duration: float, method: str, F: int, agents: int = 12) -> dict:
    """As ``chaos_run``, the swarm in-process."""
    return inproc(["--agents", agents, "--scenario", OPEN, "--duration", duration,
                   "--chaos", plan, *consensus(method, F)])


def series_between(series, t0, t1):
    return [v for t, v in series if t0 <= t <= t1]


@pytest.mark.chaos
def test_partition_impostor_crash_hang_restart_fuzz(procs):
    """examples/chaos/mixed.toml on 12 agents with W-MSR F=1."""
    s = chaos_run(procs, PLANS / "mixed.toml", 18.0, "wmsr", 1)
    f = s["faults"]
    kinds = [(e["kind"], e["phase"]) for e in f["events"]]
    for k in ("radio", "impostor", "crash", "hang", "restart", "fuzz"):
        assert (k, "start") in kinds, kinds
    # partition 0-4 s: no agent hears across the cut (status reports lag up to ~2 s), after the
    # heal they do again, and the flock is one again
    hop = s["honest_order_parameter"]
    assert s["radio"]["dropped_fault"] > 0
    links = f["partition_cross_links"]
    # (window kept clear of both edges: neighbour timeout + status period after the cut, and
    # the heal at 4.0 s, so a loaded CI box does not flip it)
    assert [c for t, c in links if 3.0 <= t <= 3.8] and \
        all(c == 0 for t, c in links if 3.0 <= t <= 3.8), links
    assert max(c for t, c in links if t >= 6.0) > 0, links
    # One again from 8 s on, except while an honest drone passes close to the hung one: the
    # world holds it still in the flock's path for 3 s, and it stays put ~0.5 s after its
    # SIGCONT until its process catches up; a flockmate that comes up behind it sees it late
    # (8 rays) and swerves for about a second. Judged from truth: a sample is excused when an
    # honest drone was within 1 m of the still one since the sample before or in the second
    # before that (world/control.py near_frozen_m). 18 s: 20 samples from 8 s, up to 7 excused.
    near = [t for t, d in hop["near_frozen_m"] if d is not None and d <= 1.0]
    clear = [v for t, v in hop["series"] if 8.0 <= t <= 18.0
             and not any(0.0 <= t - tn <= 1.0 for tn in near)]
    assert len(clear) >= 12 and min(clear) >= 0.9, (hop["series"], hop["near_frozen_m"])
    assert hop["final"] >= 0.95 and hop["steady_mean"] >= 0.95
    # the door: 3 refused joins; a real agent's credentials cannot speak as another or see truth
    imp = next(e["args"] for e in f["events"] if e["kind"] == "impostor" and e["phase"] == "end")
    assert imp["refused"] == 3 and imp["accepted"] == 0
    assert imp["spoof_dropped"] == 1 and imp["truth_heard"] == 0
    assert s["rejected"]["unauthorized"] >= 3 and s["rejected"]["spoofed_at_router"] == 1
    # detection: liveliness and neighbour tables within ~1 s, for crash and hang alike
    det = f["detected"]
    crashes = [d for d in det if d["kind"] == "crash"]
    hangs = [d for d in det if d["kind"] == "hang"]
    restarts = [d for d in det if d["kind"] == "restart"]
    assert len(crashes) == 2 and len(hangs) == 1 and len(restarts) == 1, det
    for d in crashes + hangs:
        assert d["latency_s"] is not None and d["latency_s"] <= 1.5, d
        assert d["neighbour_latency_s"] is not None and d["neighbour_latency_s"] <= 1.5, d
    r = restarts[0]
    assert r["rejoin_s"] is not None and r["rejoin_s"] < 3.0 and r["heard_by_at_end"] >= 1, r
    assert s["agents_alive_end"] == 10 and r["agent"] in s["honest_agents"]
    # the flood: every malformed message counted as rejected by whoever received it
    rej = s["rejected"]
    assert f["fuzz_sent"] == 30000
    counted = rej["malformed"] + rej["spoofed"] - rej["spoofed_at_router"] + rej["overflow"]
    assert counted == f["fuzz_sent"], rej


@pytest.mark.timeout(120)
def test_byzantine_wmsr_holds_where_the_mean_fails(tmp_path):
    """examples/chaos/byzantine.toml (2 liars: fixed, collude) on 12 agents: W-MSR with F=2
    keeps the honest agents' heading; the plain mean is dragged by the same plan. And one
    stubborn liar against W-MSR with F=1. In-process (the consensus rules and the liars are
    the agents' own code; the process boundary is the mixed plan's test above)."""
    plan = PLANS / "byzantine.toml"
    w = chaos_inproc(plan, 16.0, "wmsr", 2)
    m = chaos_inproc(plan, 16.0, "mean", 2)
    one = tmp_path / "one.toml"
    one.write_text('seed = 11\n[[fault]]\nkind = "byzantine"\nat = 3.0\nagents = [3]\n'
                   'strategy = "fixed"\n')
    w1 = chaos_inproc(one, 14.0, "wmsr", 1)
    assert w1["byzantine"]["agents"] == {"3": "fixed"} and 3 not in w1["honest_agents"]
    assert w1["honest_order_parameter"]["final"] >= 0.95
    assert w1["byzantine"]["heading_shift_rad"] < 0.1, w1["byzantine"]
    assert [d["kind"] for d in w1["faults"]["detected"]] == ["byzantine"]
    for s in (w, m):
        assert s["byzantine"]["agents"] == {"3": "fixed", "9": "collude"}
        assert 3 not in s["honest_agents"] and 9 not in s["honest_agents"]
        assert s["honest_order_parameter"]["final"] >= 0.95
    assert w["robustness"]["consensus"] == "wmsr" and w["robustness"]["F"] == 2
    assert w["byzantine"]["heading_shift_rad"] < 0.1, w["byzantine"]
    assert m["byzantine"]["heading_shift_rad"] > 0.5, m["byzantine"]
