"""A heterogeneous team: `--agents 12 --scenario hetero` (scouts and lifters), judged from
truth: every task serviced, lift tasks only by lifters, no capability violation and no
double assignment; the radio's links are asymmetric (a scout's 10 m reaches where a
lifter's 6 m does not); the scene draws each agent in its class's colour and size from the
config the world publishes in its arena message.

An algorithm check, so in-process (inproc/: the world core, the broker core routing with
the per-sender ranges, every agent's own core); each delivery is measured in the snapshot
the broker routed it on. The recorder's reading of an arena's roster: tests/test_typed.py."""

import numpy as np
import pytest

from inproc.cli import swarm_from_argv
from world.radio import RadioModel


@pytest.mark.timeout(200)
def test_hetero_mixed_team_services_by_capability_over_asymmetric_links(monkeypatch):
    routed = []                                     # (sender, receiver, distance) of each

    def route(self, senders, seqs, snap, now):
        d = route_of(self, senders, seqs, snap, now)
        src, dst = np.asarray(senders)[d.packet].tolist(), np.asarray(d.receiver).tolist()
        a = snap.pos[[snap.index[i] for i in src]].reshape(-1, 2)
        b = snap.pos[[snap.index[i] for i in dst]].reshape(-1, 2)
        routed.extend(zip(src, dst, np.hypot(*(a - b).T).tolist()))
        return d
    route_of = RadioModel.route
    monkeypatch.setattr(RadioModel, "route", route)
    swarm = swarm_from_argv(["--agents", "12", "--scenario", "hetero", "--seed", "3"])
    s = swarm.run()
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

    assert len(routed) >= s["radio"]["delivered"] > 0, "every delivery measured"
    longest = {"scout": 0.0, "lifter": 0.0}
    for src, _, d in routed:
        who = "lifter" if src in lifters else "scout"
        longest[who] = max(longest[who], d)
    # (a real run's test read the recording: 0.3 m for what a body moves between the
    # snapshot routed on and the one recorded before it; here the routed snapshot itself)
    assert longest["lifter"] <= 6.0 + 0.3, longest
    assert longest["scout"] > 6.3, longest

    from mesh.codec import decode, encode
    from mesh.messages import ArenaInfo
    from recorder.legacy import run_config
    from recorder.scene import class_bodies
    from world.node import resolved_config
    arena = decode(encode(ArenaInfo(
        t=1.0, size=list(swarm.sc.arena), obstacles=[], radio_range=6.0, radius=0.25,
        config=resolved_config(swarm.cfg, swarm.sc, swarm.phys, swarm.radio_cfg),
        starts=[list(p) for p in swarm.core.spawn])), expect=ArenaInfo)
    bodies = class_bodies(run_config(arena.config).roster)
    assert bodies[0][1] == 0.2 and bodies[11][1] == 0.35
    assert bodies[0][0] != bodies[11][0] and bodies[0][2] == "scout"
