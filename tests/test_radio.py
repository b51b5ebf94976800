"""The radio model and the broker without a network: range, loss vs distance, delay, fault
overlays, order-independent draws, per-receiver batching and late drops."""

import numpy as np
import pytest

from mesh.codec import decode, encode
from mesh.messages import Heartbeat, RadioBatch
from world.broker.core import BrokerCore
from world.config import RadioConfig
from world.radio import PerfectRadio, RadioEffect, RadioModel, RouteTable, counter_uniforms
from world.spatial import Snapshot


def line_snapshot(distances):
    """Agent 0 at the origin, agent k at (distances[k-1], 0)."""
    xs = [0.0] + list(distances)
    pos = np.array([[x, 0.0] for x in xs])
    return Snapshot(0.0, list(range(len(xs))), pos, np.zeros_like(pos))


def random_snapshot(n, side, seed=0):
    pos = np.random.default_rng(seed).uniform(0, side, (n, 2))
    return Snapshot(0.0, list(range(n)), pos, np.zeros_like(pos))


def test_out_of_range_never_delivered():
    cfg = RadioConfig(range=5.0, base_loss=0.0, edge_loss=0.0)
    m = RadioModel(cfg, seed=1)
    snap = line_snapshot([1.0, 4.99, 5.01, 30.0])
    d = m.route(np.zeros(2000, dtype=int), np.arange(2000), snap, 0.0)
    assert set(d.receiver.tolist()) == {1, 2}
    assert m.counters.dropped_range == 2 * 2000
    assert m.counters.delivered == 2 * 2000 == len(d)


def test_loss_grows_with_distance_as_configured():
    cfg = RadioConfig(range=10.0, base_loss=0.05, edge_loss=0.4)
    m = RadioModel(cfg, seed=2)
    snap = line_snapshot([0.5, 5.0, 9.5])
    trials = 20000
    d = m.route(np.zeros(trials, dtype=int), np.arange(trials), snap, 0.0)
    hits = np.bincount(d.receiver, minlength=4)
    for j, dist in ((1, 0.5), (2, 5.0), (3, 9.5)):
        expected = 1 - cfg.loss_at(dist)
        assert abs(hits[j] / trials - expected) < 0.015, (j, hits[j] / trials, expected)
    assert hits[1] > hits[2] > hits[3]
    c = m.counters
    assert c.delivered + c.dropped_loss + c.dropped_range + c.dropped_fault == 3 * trials


def test_delay_fixed_plus_jitter():
    cfg = RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0, delay_ms=20.0, jitter_ms=10.0)
    m = RadioModel(cfg, seed=3)
    snap = line_snapshot([1.0])
    delays = m.route(np.zeros(5000, dtype=int), np.arange(5000), snap, 0.0).delay_s * 1000
    assert delays.min() >= 20.0 and delays.max() <= 30.0
    assert abs(delays.mean() - 25.0) < 0.3


def test_draws_are_a_pure_function_of_seed_sender_seq_receiver():
    """Same seed: the same deliveries whatever order and batches the packets come in; another
    seed: other deliveries."""
    cfg = RadioConfig(range=6.0, base_loss=0.2, edge_loss=0.3, jitter_ms=5.0)
    snap = random_snapshot(40, 12.0)
    senders = np.repeat(np.arange(40), 25)
    seqs = np.tile(np.arange(25), 40)

    def deliveries(seed, order, chunks):
        m = RadioModel(cfg, seed=seed)
        out = set()
        for part in np.array_split(order, chunks):
            d = m.route(senders[part], seqs[part], snap, 0.0)
            out |= {(int(senders[part][k]), int(seqs[part][k]), int(r), round(float(t), 9))
                    for k, r, t in zip(d.packet, d.receiver, d.delay_s)}
        return out, m.counters.as_dict()
    rng = np.random.default_rng(5)
    a, ca = deliveries(7, np.arange(len(senders)), 1)
    b, cb = deliveries(7, rng.permutation(len(senders)), 37)      # shuffled, in 37 batches
    c, _ = deliveries(8, np.arange(len(senders)), 1)
    assert a == b and ca == cb
    assert len(a) > 1000 and a != c


def test_counter_uniforms_are_uniform_and_independent():
    s = np.arange(200_000) % 4096
    q = np.arange(200_000) // 4096
    u, v = counter_uniforms(11, s, q, 7)
    for x in (u, v):
        assert abs(x.mean() - 0.5) < 0.005 and abs(x.var() - 1 / 12) < 0.002
        assert x.min() >= 0.0 and x.max() < 1.0
    assert abs(np.corrcoef(u, v)[0, 1]) < 0.01
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01


def test_route_table_matches_brute_force():
    snap = random_snapshot(60, 15.0, seed=3)
    tab = RouteTable(snap, 4.0)
    want = {(a, b) for a in range(60) for b in range(60) if a != b
            and np.hypot(*(snap.pos[a] - snap.pos[b])) <= 4.0}
    assert set(zip(tab.src.tolist(), tab.dst.tolist())) == want
    pkt, link = tab.links(np.array([5, 5, 17]))
    assert sorted(tab.dst[link[pkt == 0]].tolist()) == sorted(b for a, b in want if a == 5)


def test_partition_and_burst_loss_effects_have_windows():
    cfg = RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0)
    m = RadioModel(cfg, seed=4)
    snap = line_snapshot([1.0, 2.0])
    m.effects.append(RadioEffect(start=1.0, end=2.0, agents=frozenset({2}), partition=True))
    assert {j for j, _ in m.route_one(0, 1, snap, 0.5)} == {1, 2}
    assert {j for j, _ in m.route_one(0, 2, snap, 1.5)} == {1}
    assert {j for j, _ in m.route_one(0, 3, snap, 2.5)} == {1, 2}
    m.effects.append(RadioEffect(start=3.0, end=4.0, loss=1.0))
    assert m.route_one(0, 4, snap, 3.5) == []
    assert m.counters.dropped_fault == 1 and m.counters.dropped_loss == 2


def test_perfect_radio_is_all_to_all_at_once():
    m = PerfectRadio(RadioConfig(), seed=0)
    snap = line_snapshot([1.0, 100.0, 1000.0])
    got = m.route_one(0, 1, snap, 0.0)
    assert sorted(j for j, _ in got) == [1, 2, 3] and all(t == 0.0 for _, t in got)
    assert m.route_one(9, 1, snap, 0.0) == []          # not in the snapshot: nobody hears it


def test_snapshot_degree_and_components():
    pos = np.array([[0, 0], [1, 0], [2, 0], [10, 0]], dtype=float)
    s = Snapshot(0.0, [0, 1, 2, 3], pos, np.zeros_like(pos))
    assert s.mean_degree(1.5) == pytest.approx(2 * 2 / 4)
    assert s.components(1.5) == 2
    assert sorted(j for j, _ in s.within(1, 1.5)) == [0, 2]


# ------------------------------------------------------------------------------ broker
def hb(i, seq, t):
    return encode(Heartbeat(id=i, seq=seq, t=t, x=0.0, y=0.0, vx=0.0, vy=0.0, heading=0.0))


def core(cfg=None, n=4, period=0.05, distances=(1.0, 2.0, 3.0)):
    c = BrokerCore(RadioModel(cfg or RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0),
                              seed=1), n, period)
    c.snapshot = line_snapshot(distances)
    return c


def batches(out):
    return {r: decode(data, expect=RadioBatch) for r, data in out}


def test_broker_batches_per_receiver_per_flush():
    c = core()
    now = 1000.0
    for i in range(4):
        assert c.accept(i, hb(i, 1, now), now)
    got = batches(c.flush(now + 0.001))
    assert sorted(got) == [0, 1, 2, 3]                 # one message per receiver ...
    for r, b in got.items():                           # ... carrying all it hears, in order
        ids = [decode(p, expect=Heartbeat).id for p in b.pk]
        assert ids == sorted(set(range(4)) - {r}) and b.to == r and b.delay == [0.0] * 3
    assert c.model.counters.sent == 4 and c.counters()["delivered"] == 12
    assert c.batches == 4
    log = c.take_log(now, force=True)[0]
    assert len(log.src) == 12 and set(log.dst) == {0, 1, 2, 3}
    assert c.flush(now + 0.002) == []


def test_broker_latency_splits_into_the_way_to_it_and_its_own_time():
    """Sender stamp -> publish, and its two parts: -> the bus hands it over, -> publish."""
    c = core()
    sent = 1000.0
    assert c.accept(0, hb(0, 1, sent), sent + 0.004, heard=sent + 0.003)
    c.flush(sent + 0.009)
    lat = c.stats(1, sent + 0.01).latency_ms
    assert lat["n"] == 3 and abs(lat["p50"] - 9.0) < 0.01
    assert abs(lat["to_broker"]["p50"] - 3.0) < 0.01 and lat["to_broker"]["n"] == 3
    assert abs(lat["in_broker"]["p50"] - 6.0) < 0.01
    c = core()                                          # no hand-over time: accepted then
    assert c.accept(1, hb(1, 1, sent), sent + 0.002)
    c.flush(sent + 0.005)
    lat = c.stats(1, sent + 0.005).latency_ms
    assert abs(lat["to_broker"]["p50"] - 2.0) < 0.01 and abs(lat["in_broker"]["p50"] - 3.0) < 0.01


def test_broker_holds_delayed_packets_until_due():
    c = core(RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0, delay_ms=30.0))
    now = 500.0
    c.accept(0, hb(0, 1, now), now)
    assert c.flush(now + 0.010) == []                  # routed, not yet due
    assert c.pending() == 3
    got = batches(c.flush(now + 0.031))
    assert sorted(got) == [1, 2, 3] and got[1].delay == [30.0]
    assert c.pending() == 0


def test_broker_drops_late_packets_and_counts_them():
    c = core(RadioConfig(range=10.0, base_loss=0.0, edge_loss=0.0, delay_ms=30.0), period=0.05)
    now = 100.0
    assert not c.accept(0, hb(0, 1, now - 0.2), now)   # older than delay + period on arrival
    assert c.late_in == 1
    assert c.accept(1, hb(1, 1, now), now)
    c.flush(now)                                       # routed; due at now + 0.03
    assert c.flush(now + 0.5) == []                    # the broker ran 0.5 s late: stale
    assert c.late_out == 3 and c.counters()["delivered"] == 0
    assert c.pending() == 0


def test_broker_rejects_and_counts_bad_input():
    c = core()
    now = 10.0
    assert not c.accept(1, b"\xc1\x00", now)
    assert not c.accept(2, hb(1, 1, now), now)          # says 1 on 2's key
    assert not c.accept(9, hb(9, 1, now), now)          # no such agent in a 4-agent run
    assert c.rejections.snapshot() == {"malformed": 1, "spoofed": 1, "unknown_id": 1}
    assert c.accept(0, hb(0, 1, now), now)              # and still works
    assert len(c.flush(now)) == 3


def test_broker_splits_batches_below_the_message_limit():
    c = core(n=3, distances=(1.0, 2.0))
    c.batch_bytes = 300
    now = 50.0
    for q in range(10):
        c.accept(0, hb(0, q + 1, now), now)
    out = c.flush(now)
    to_1 = [b for r, b in batches_list(out) if r == 1]
    assert len(to_1) > 1 and sum(len(b.pk) for b in to_1) == 10
    assert [b.seq for b in to_1] == list(range(1, len(to_1) + 1))


def batches_list(out):
    return [(r, decode(data, expect=RadioBatch)) for r, data in out]


def test_broker_routes_nothing_before_a_snapshot_or_after_freeze():
    c = BrokerCore(RadioModel(RadioConfig(), seed=1), 4, 0.05)
    assert not c.accept(0, hb(0, 1, 1.0), 1.0) and c.unrouted == 1
    c.snapshot = line_snapshot([1.0])
    c.freeze()
    assert not c.accept(0, hb(0, 2, 1.0), 1.0) and c.unrouted == 2


def test_broker_batches_carry_each_packets_header_as_validated():
    """Every batch says, per packet, the sender, its sequence number and its send stamp, as
    the broker read them when it validated the packet (the receivers act on them)."""
    core = BrokerCore(RadioModel(RadioConfig(range=50.0, base_loss=0.0, edge_loss=0.0),
                                 seed=0), 4, 0.05)
    core.snapshot = random_snapshot(4, 10.0)
    now = 1000.0
    for i in range(4):
        for q in (1, 2):
            core.accept(i, encode(Heartbeat(id=i, seq=q, t=now + 0.001 * q + 0.0001 * i,
                                            x=0.0, y=0.0, vx=0.0, vy=0.0, heading=0.0)),
                        now + 0.003)
    out = [decode(d, expect=RadioBatch) for _, d in core.flush(now + 0.004)]
    assert len(out) == 4
    for b in out:
        assert len(b.src) == len(b.sseq) == len(b.sent) == len(b.pk) == 6
        for i, q, t, p in zip(b.src, b.sseq, b.sent, b.pk):
            hb = decode(p, expect=Heartbeat)
            assert (hb.id, hb.seq, hb.t) == (i, q, t) and i != b.to


def _hb(i, q, t):
    return encode(Heartbeat(id=i, seq=q, t=t, x=float(i), y=1.0, vx=0.0, vy=0.0,
                            heading=0.1 * i))


def _batch(seq, to, packets):
    """A RadioBatch of (sender, seq, stamp, bytes, delay ms) entries."""
    cols = list(zip(*packets))
    return encode(RadioBatch(seq=seq, t=1000.0, to=to, src=list(cols[0]), sseq=list(cols[1]),
                             sent=list(cols[2]), pk=list(cols[3]), delay=list(cols[4])))


def test_the_agent_drops_late_and_superseded_packets_from_the_header_without_decoding():
    """Late and superseded packets are dropped on the batch header alone: their bytes here
    are not even msgpack, and no rejection is counted, so none was decoded. Only the newest
    packet of each sender is decoded and heard; a packet under another sender's header and
    one claiming the receiver's own id are refused."""
    from agent.core import AgentConfig, AgentCore
    core = AgentCore(AgentConfig(id=0, rate=20.0))
    core.max_id = 8
    now = 1000.0
    junk = b"\xc1 never decoded"
    first = _batch(1, 0, [
        (1, 5, now - 1.0, junk, 0.0),             # late: older than delay + 2 periods
        (2, 2, now - 0.03, junk, 0.0),            # superseded by seq 3 below
        (2, 3, now - 0.02, _hb(2, 3, now - 0.02), 0.0),
        (3, 7, now - 0.50, junk, 450.0),          # old, but within its channel delay: kept
        (0, 4, now - 0.01, junk, 0.0),            # says it is us
    ])
    second = _batch(2, 0, [
        (2, 1, now - 0.04, junk, 0.0),            # older than what the first batch had
        (3, 8, now - 0.01, _hb(3, 8, now - 0.01), 0.0),   # newer than seq 7: 7 never decoded
        (4, 1, now - 0.01, _hb(5, 1, now - 0.01), 0.0),   # the bytes are another sender's
    ])
    core.drain_rx(now, [(now - 0.005, first), (now - 0.002, second)])
    assert core.rejections.snapshot() == {"spoofed": 2}
    acc = core.rx_account
    assert (acc["batches"], acc["packets"], acc["late"], acc["superseded"]) == (2, 8, 1, 3)
    assert {i: n.seq for i, n in core.neighbours.table.items()} == {2: 3, 3: 8}
    assert core.neighbours.table[3].delay == 0.0 and core.rx_taken == 8
    # a batch without the header (or with one of another length) is refused whole
    bare = encode(RadioBatch(seq=3, t=now, to=0, pk=[_hb(6, 1, now)], delay=[0.0]))
    core.drain_rx(now, [(now, bare)])
    assert core.rejections.snapshot() == {"spoofed": 2, "schema": 1}
    assert 6 not in core.neighbours.table and acc["batches"] == 2
