"""Adversaries against allocation and maps, and the hardening against them, as pure functions:
what each liar sends, what each check lets through, and each strategy against each
mechanism in the pure multi-agent harness (the attack breaks the plain mission, the
hardened one survives)."""

from __future__ import annotations


import numpy as np
import pytest

from agent.adversary import FULL, UNBEATABLE, Adversary, invert_tile, top_bid
from agent.cbba import (LOCKED, NONE, AgentClass, CbbaMsg, CbbaParams, CbbaState, Task,
                        build_bundle, decode_msg)
from agent.claim_guard import ClaimGuard, GuardParams
from agent.fusion import HEADER, L_CLAMP, MapFusion
from agent.harness import AllocConfig, MapConfig, run_allocation, run_mapping
from agent.robust_fusion import RobustParams, robust_fuse, source_weights

P = CbbaParams(capacity=2)


def liar_state(me=3):
    st = CbbaState(me, P)
    st.learn([Task(0, 1.0, 0.0, 1.0), Task(1, 5.0, 0.0, 1.0), Task(2, 0.0, 9.0, 1.0)])
    st.y[2], st.z[2] = LOCKED, 7                 # serviced by agent 7
    build_bundle(st, (0.0, 0.0))
    return st


# ------------------------------------------------------------------------------ the liars
def test_grab_claims_every_open_task_unbeatably_and_the_wire_carries_it():
    st = liar_state()
    a = Adversary("grab", agent_id=3)
    m = a.cbba_msg(st, (0.0, 0.0), 5.0)
    assert {j: (m.z[j], m.y[j]) for j in (0, 1)} == {0: (3, UNBEATABLE), 1: (3, UNBEATABLE)}
    assert (m.z[2], m.y[2]) == (7, LOCKED)       # a serviced task is left alone
    assert m.path == [0, 1] and m.s[3] == 5.0 and not a.services
    back = decode_msg(3, a.cbba_ext(st, (0.0, 0.0), 5.0))
    assert back.z == m.z and back.y == pytest.approx(m.y) and back.path == m.path
    assert st.bundle == [0, 1] and st.y[0] < 100.0           # its own state stays honest


def test_bid_variants_plausible_and_lock():
    st = liar_state()
    m = Adversary("grab", agent_id=3, bid="plausible").cbba_msg(st, (0.0, 0.0), 1.0)
    assert m.y[1] == pytest.approx(top_bid(100.0, 0.95, 1.0, (0, 0), st.tasks[1]))
    assert m.y[1] == pytest.approx(100.0 * 0.95 ** 5.0)
    m = Adversary("grab", agent_id=3, bid="lock").cbba_msg(st, (0.0, 0.0), 1.0)
    assert m.y[0] == m.y[1] == LOCKED
    with pytest.raises(ValueError):
        Adversary("grab", bid="huge")
    with pytest.raises(ValueError):
        Adversary("evil")


def test_flip_alternates_all_and_none_and_forge_stamps_the_future():
    st = liar_state()
    flip = Adversary("flip", agent_id=3)
    claims = [{j for j, w in flip.cbba_msg(st, (0, 0), float(t)).z.items() if w == 3}
              for t in range(4)]
    assert claims == [{0, 1}, set(), {0, 1}, set()]          # its honest bundle dropped too
    forge = Adversary("forge", agent_id=3, skew_s=1000.0)
    m = forge.cbba_msg(st, (0, 0), 2.0)
    assert m.s[3] == 1002.0 and m.z[0] == m.z[1] == 3


def test_invert_sends_its_own_tiles_flipped_and_relays_others_unchanged():
    arena = (8.0, 8.0)
    scan = [1.25 if k % 2 else 4.0 for k in range(8)]
    src, twin = MapFusion(5, arena, budget_bytes=10**5), MapFusion(5, arena, budget_bytes=10**5)
    other = MapFusion(1, arena, budget_bytes=10**5)
    other.integrate_scan(6.0, 6.0, scan, 4.0, 0.25, 0.0)
    relayed = other.outgoing(1.0)
    for f in (src, twin):
        f.integrate_scan(2.0, 2.0, scan, 4.0, 0.25, 0.0)
        f.receive(relayed)
    honest = twin.outgoing(2.0)
    lie = Adversary("invert", agent_id=5).map_payload(src, 2.0)
    h_recs, _ = twin.records(honest)
    l_recs, ok = src.records(lie)
    assert ok and [r[:3] for r in h_recs] == [r[:3] for r in l_recs]
    for (s, _, _, hd), (_, _, _, ld) in zip(h_recs, l_recs):
        h, lv = np.frombuffer(hd, np.int8), np.frombuffer(ld, np.int8)
        if s == 5:
            assert np.array_equal(lv, -np.sign(h) * FULL) and (h != 0).any()
        else:
            assert hd == ld
    assert invert_tile(bytes([0, 3, 253])) == bytes([0, 256 - FULL, FULL])


# ------------------------------------------------------------------------------ the checks
def guard(**kw):
    return ClaimGuard(0, GuardParams(**kw), P, {})


def msg(sender, claims, s=None, path=None, tasks=()):
    """A CBBA message in which ``sender`` gives ``claims`` {task: (winner, bid)}."""
    return CbbaMsg(sender, {j: y for j, (_, y) in claims.items()},
                   {j: w for j, (w, _) in claims.items()}, dict(s or {sender: 0.0}),
                   [t.wire() for t in tasks], list(path or []))


TASKS = [Task(0, 10.0, 0.0, 1.0), Task(1, 0.0, 10.0, 1.0, "lift", 2.0)]


def receiver():
    st = CbbaState(0, P)
    st.learn(TASKS)
    return st


def test_every_check_off_passes_the_messages_as_heard():
    st, m = receiver(), msg(4, {0: (4, 1e5)})
    out = guard().check(st, [m], 1.0)
    assert out == [m] and out[0] is m


def test_plausible_bounds_bids_by_top_speed_and_catches_a_liar_about_itself():
    g = guard(plausible=True)
    st = receiver()
    g.observe(4, 0.0, 0.0, 1.0)
    honest_max = 100.0 * 0.95 ** 10.0            # 10 m at 1 m/s
    ok = g.check(st, [msg(4, {0: (4, honest_max)})], 1.0)[0]
    assert ok.z[0] == 4 and not g.banned(4, 1.0)
    lie = g.check(st, [msg(4, {0: (4, 1e5)}, s={4: 50.0})], 1.1)[0]
    assert lie.z[0] == st.z.get(0, NONE) != 4 and g.banned(4, 1.1)   # caught, ignored
    assert lie.s == {}                            # a banned sender's timestamps are dropped
    assert g.counts["implausible_bid"] >= 1 and g.counts["caught"] == 1


def test_a_claimant_out_of_earshot_may_have_been_nearer_than_either_heard_point():
    """Heard at (0, 0) and, 16 s later, at (0, 10): both 10 m and 14 m from task 0 at (10, 0).
    In 16 s at 1 m/s it could have flown to within (10 + 14.1 - 16) / 2 = 4.1 m of it, so a
    bid as from 4.5 m is plausible; the same two points 2 s apart allow none better than from
    ~9 m."""
    honest = 100.0 * 0.95 ** (4.5 - 0.5)          # slack_m 0.5 (GuardParams' default)
    for gap, ok in ((16.0, True), (2.0, False)):
        g = guard(plausible=True, slack_m=0.5)
        st = receiver()
        g.observe(4, 0.0, 0.0, 1.0)
        g.observe(4, 0.0, 10.0, 1.0 + gap)
        out = g.check(st, [msg(4, {0: (4, honest)})], 1.0 + gap)[0]
        assert (out.z.get(0) == 4) is ok, (gap, g.counts)


def test_plausible_voids_relayed_lies_capabilities_and_future_stamps():
    g = ClaimGuard(0, GuardParams(plausible=True), P,
                   {6: AgentClass("scout", 2.0, frozenset({"survey"}), 0.0)})
    st = receiver()
    out = g.check(st, [msg(4, {0: (9, 150.0), 1: (6, 10.0)}, s={4: 1.0, 9: 99.0})], 1.0)[0]
    assert out.z == {0: NONE, 1: NONE}            # above R; a scout cannot lift
    assert out.s[9] == 1.0 and out.s[4] == 1.0 and g.counts["future_stamp"] == 1
    assert g.counts["capability"] == 1 and not g.banned(4, 1.0)   # a relay is not punished


def test_a_lock_must_have_been_earned_at_the_task():
    g = guard(plausible=True)
    st = receiver()
    for t in np.arange(0.1, 6.0, 0.1):            # agent 4 hovers 10 m from task 0
        g.observe(4, 0.0, 0.0, float(t))
    g.check(st, [msg(4, {0: (4, LOCKED)})], 6.0)
    assert st.z.get(0, NONE) != 4 and g.banned(4, 6.0) and g.counts["implausible_lock"] >= 1
    g2, st2 = guard(plausible=True), receiver()
    for t in np.arange(0.1, 6.0, 0.1):            # agent 5 flies to task 0 and stays 2 s
        g2.observe(5, min(10.0, 2.5 * t), 0.0, float(t))
    g2.check(st2, [msg(5, {0: (5, LOCKED)})], 6.0)
    assert not g2.banned(5, 6.0)
    st2b = receiver()
    step_out = g2.check(st2b, [msg(5, {0: (5, LOCKED)})], 6.1)[0]
    assert step_out.z[0] == 5 and step_out.y[0] == LOCKED


def test_progress_releases_a_claimant_that_does_not_fly():
    p = dict(progress=True, settle_s=1.0, bound_s=4.0)
    still, flying = guard(**p), guard(**p)
    for n in range(1, 100):
        t = n * 0.1
        still.observe(4, 0.0, 0.0, t)
        flying.observe(4, min(10.0, max(0.0, t - 1.5)), 0.0, t)
        for g in (still, flying):
            g.check(receiver(), [msg(4, {0: (4, 60.0)}, s={4: t}, path=[0])], t)
    assert still.banned(4, 9.9) and still.counts["bans"] == 1
    assert not flying.banned(4, 9.9) and flying.counts["bans"] == 0
    # released at settle + bound + service time of flying time without progress
    g = guard(**p)
    for n in range(1, 100):
        t = n * 0.1
        g.observe(4, 0.0, 0.0, t)
        g.check(receiver(), [msg(4, {0: (4, 60.0)}, s={4: t}, path=[0])], t)
        if g.banned(4, t):
            break
    assert 1.0 + 4.0 + 1.0 <= t <= 1.0 + 4.0 + 1.0 + 0.3


def test_progress_lets_claims_of_an_agent_nobody_hears_lapse():
    g = guard(progress=True, lease_s=5.0)
    st = receiver()
    st.y[0], st.z[0], st.s[9] = 60.0, 9, 1.0     # agent 9: last news at t = 1
    g.check(st, [], 4.0)
    assert st.z[0] == 9
    g.check(st, [], 6.5)
    assert st.z[0] == NONE and g.counts["lapsed"] == 1


def test_damping_suppresses_a_flipper_but_not_an_outbid_agent():
    g = guard(damping=True, suppress=4.0, half_life_s=4.0)
    for n in range(1, 30):                       # claims task 0, withdraws, claims ...
        t = n * 0.1
        claim = {0: (4, 60.0)} if n % 2 else {0: (NONE, 0.0)}
        g.check(receiver(), [msg(4, claim, s={4: t})], t)
    assert g.banned(4, 2.9) and g.counts["damped"] == 1
    h = guard(damping=True, suppress=4.0, half_life_s=4.0)
    for n in range(1, 30):                       # agent 4 holds task 0 ...
        t = n * 0.1
        winner = (5, 80.0) if n % 4 == 2 else (4, 60.0)   # ... loses it to 5's better bid
        h.check(receiver(), [msg(4, {0: winner}, s={4: t})], t)
    assert not h.banned(4, 2.9) and h.counts["damped"] == 0


# ------------------------------------------------------------------------------ robust maps
def test_robust_fusion_outvotes_and_mutes_a_source_that_inverts():
    rng = np.random.default_rng(0)
    truth = np.where(rng.random((16, 16)) < 0.3, 2.0, -2.0).astype(np.float32)
    own = np.where(rng.random((16, 16)) < 0.5, truth, 0.0).astype(np.float32)
    layers = {s: np.where(rng.random((16, 16)) < 0.6, truth, 0.0).astype(np.float32)
              for s in (1, 2, 3)}
    layers[9] = np.where(truth != 0, -np.sign(truth) * 4.0, 0.0).astype(np.float32)
    w = source_weights(own, layers, RobustParams())
    assert w[9] == 0.0 and min(w[s] for s in (1, 2, 3)) == 1.0
    fused, _ = robust_fuse(own, layers, RobustParams(), clamp=L_CLAMP)
    seen = np.abs(fused) > 0.3
    assert seen.mean() > 0.9 and (np.sign(fused[seen]) == np.sign(truth[seen])).all()
    plain = np.clip(own + sum(layers.values()), -4, 4)
    assert (np.sign(plain) != np.sign(truth)).mean() > 0.2      # the plain sum is fooled
    honest = {s: layers[s] for s in (1, 2, 3)}                   # no liar: nothing dropped
    assert np.allclose(robust_fuse(own, honest, RobustParams(), clamp=L_CLAMP)[0],
                       np.clip(own + sum(honest.values()), -4, 4))


def test_map_fusion_reports_source_weights_only_when_robust():
    f = MapFusion(0, (8.0, 8.0))
    assert "source_weights" not in f.report()["map"]
    f.robust = RobustParams()
    assert f.report()["map"]["source_weights"] == {}
    bad = f.records(HEADER.pack(1, 0, 1) + b"x" * 10)
    assert bad == ([], False)


@pytest.mark.parametrize("k", [3, 5])
def test_inverting_mappers_break_the_plain_map_and_not_the_robust_one(k):
    r = run_mapping(MapConfig(seed=0, k=k))
    assert r.error_plain > 3 * r.error_robust        # the attack is real ...
    assert r.error_plain > 0.05 or k < 5             # ... and past the milestone at 5 of 12
    assert r.error_robust_max <= 0.05 and r.observed_robust > 0.8
    assert r.liar_weight == 0.0 and r.honest_weight > 0.95


# ------------------------------------------------------------------------------ in the swarm
ALL = GuardParams(progress=True, damping=True, plausible=True)


def alloc(strategy, bid, guard=GuardParams(), settle=False, k=2, seed=0):
    return run_allocation(AllocConfig(capacity=2, k=k, seed=seed, strategy=strategy, bid=bid,
                                      guard=guard, settle_on_bundle=settle))


def test_hardening_costs_nothing_without_adversaries():
    for seed in range(3):
        plain, hard = alloc("grab", "max", k=0, seed=seed), alloc("grab", "max", ALL, True, 0, seed)
        assert plain.honest_serviced == hard.honest_serviced == plain.honest_tasks
        assert hard.false_bans == 0 and hard.double_serviced == 0
        assert sum(hard.guard.values()) == 0            # not one claim voided or released


@pytest.mark.parametrize("strategy,bid", [("grab", "max"), ("grab", "lock"), ("flip", "max"),
                                          ("flip", "plausible")])
def test_each_attack_breaks_the_plain_mission(strategy, bid):
    r = alloc(strategy, bid)
    assert r.serviced_fraction <= 0.5, r.serviced_fraction
    assert r.capability_violations == 0


@pytest.mark.parametrize("strategy", ["grab", "forge"])
def test_a_liar_within_physics_takes_the_tasks_near_it(strategy):
    r = alloc(strategy, "plausible")
    assert r.serviced_fraction < 1.0 and r.final["unserviced"]


# which mechanism stops which attack (2 liars of 12, two seeds)
STOPS = [("plausible", GuardParams(plausible=True), ("grab", "max")),
         ("plausible", GuardParams(plausible=True), ("grab", "lock")),
         ("plausible", GuardParams(plausible=True), ("flip", "max")),
         ("progress", GuardParams(progress=True), ("grab", "plausible")),
         ("progress", GuardParams(progress=True), ("squat", "plausible")),
         ("damping", GuardParams(damping=True), ("flip", "max")),
         ("damping", GuardParams(damping=True), ("flip", "plausible")),
         ("all", ALL, ("forge", "plausible"))]


@pytest.mark.parametrize("name,g,attack", STOPS, ids=[f"{n}-{a[0]}-{a[1]}" for n, g, a in STOPS])
def test_each_mechanism_stops_its_attack(name, g, attack):
    for seed in (0, 1):
        r = alloc(*attack, guard=g, settle=True, seed=seed)
        assert r.honest_serviced == r.honest_tasks, (seed, r.final["unserviced"])
        assert r.double_serviced == 0 and r.capability_violations == 0


def test_a_liar_that_claims_more_than_a_bundle_holds_is_caught_by_that_alone():
    r = alloc("flip", "plausible", GuardParams(plausible=True), True)
    assert r.honest_serviced == r.honest_tasks and r.guard["over_capacity"] > 0


def test_plausibility_alone_does_not_stop_a_squatter_within_its_bundle():
    """It claims no more than an honest bundle holds, with the best bid physics allows:
    every message passes; only its lack of motion (the watchdog) can give it away."""
    r = alloc("squat", "plausible", GuardParams(plausible=True), True)
    assert r.serviced_fraction < 1.0 and r.guard["over_capacity"] == 0
    assert r.guard["implausible_bid"] == 0
