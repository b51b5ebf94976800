"""A heterogeneous team for real: `python -m world --agents 12 --scenario hetero` (scouts and
lifters, each its own process), judged from truth and from the MCAP recording: every task
serviced, lift tasks only by lifters, no capability violation and no double assignment; the
radio's links are asymmetric (a scout's 10 m reaches where a lifter's 6 m does not); the
recorded scene draws each agent in its class's colour and size."""

import bisect

import numpy as np
import pytest

from conftest import assert_no_orphans, load_summary

pytestmark = pytest.mark.slow


def read(path):
    from mcap.reader import make_reader
    from recorder.wire import from_json
    truth, logs, arena = [], [], None
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(log_time_order=True):
            if ch.topic == "/world/truth":
                truth.append(from_json(msg.data))
            elif ch.topic == "/radio/log":
                logs.append(from_json(msg.data))
            elif ch.topic == "/world/arena" and arena is None:
                arena = from_json(msg.data)
    return truth, logs, arena


@pytest.mark.timeout(200)
def test_hetero_mixed_team_services_by_capability_over_asymmetric_links(procs, tmp_path):
    mcap = tmp_path / "hetero.mcap"
    p, summary, _, _ = procs.world("--agents", "12", "--scenario", "hetero", "--seed", "3",
                                   "--record", str(mcap))
    assert procs.wait(p, 180) == 0, procs.log(p)[-3000:]
    s = load_summary(summary)
    a = s["allocation"]
    assert s["classes"]["scout"]["agents"] == list(range(6))
    assert s["classes"]["lifter"]["agents"] == list(range(6, 12))
    assert a["tasks"] == 12 and a["serviced"] == 12, a
    assert a["capability_violations"] == 0 and a["double_assigned"] == 0, a
    assert a["double_serviced"] == 0, a
    assert a["by_class"]["scout"]["claimed_unable"] == 0, a["by_class"]
    # tasks 6..11 are the depot's lift tasks (placed after the surveys): lifters only
    lifters = set(s["classes"]["lifter"]["agents"])
    by = {j: agent for j, agent, _ in a["serviced_by"]}
    assert all(by[j] in lifters for j in range(6, 12)), by
    # the scouts (faster) did the far surveys: they serviced most of them
    assert sum(1 for j in range(6) if by[j] not in lifters) >= 4, by
    assert a["by_class"]["scout"]["serviced"] + a["by_class"]["lifter"]["serviced"] == 12

    truth, logs, arena = read(mcap)
    ts = [t["t"] for t in truth]
    longest = {"scout": 0.0, "lifter": 0.0}
    for lg in logs:
        k = max(0, bisect.bisect_right(ts, lg["t"]) - 1)       # the snapshot it routed on
        tr = truth[k]
        at = {i: n for n, i in enumerate(tr["ids"])}
        for src, dst in zip(lg["src"], lg["dst"]):
            if src in at and dst in at:
                d = float(np.hypot(tr["x"][at[src]] - tr["x"][at[dst]],
                                   tr["y"][at[src]] - tr["y"][at[dst]]))
                who = "lifter" if src in lifters else "scout"
                longest[who] = max(longest[who], d)
    # 0.3 m: what a body moves between the snapshot routed on and the one recorded before it
    assert longest["lifter"] <= 6.0 + 0.3, longest
    assert longest["scout"] > 6.3, longest

    from recorder.legacy import run_config
    from recorder.scene import class_bodies
    bodies = class_bodies(run_config(arena["config"]).roster)
    assert bodies[0][1] == 0.2 and bodies[11][1] == 0.35
    assert bodies[0][0] != bodies[11][0] and bodies[0][2] == "scout"
    assert_no_orphans(s["agent_pids"])
