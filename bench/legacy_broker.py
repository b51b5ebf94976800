"""The per-packet radio broker this project ran before the batched one, kept only as the
baseline of bench/broker_alone.py.

What it did, per broadcast, inside a Zenoh callback: validate the Heartbeat, find the
receivers in range with a KD-tree query, draw loss and jitter per receiver from one seeded
generator in arrival order (so deliveries depended on arrival order), and publish the same
bytes once per receiver (one Zenoh put per delivery). Here it runs as its own process,
routing against ``world/truth`` like the new broker, so the two are compared on equal terms
(the original shared the world's interpreter, which only made it slower).

    python bench/legacy_broker.py --run R --agents N --connect tcp/127.0.0.1:PORT
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mesh.codec import CodecError, Rejections, decode, encode  # noqa: E402
from mesh.keys import Keys  # noqa: E402
from mesh.messages import Heartbeat, RadioStats, Truth  # noqa: E402
from mesh.rng import stream  # noqa: E402
from mesh.transport import add_transport_args, transport_from_args  # noqa: E402
from world.broker.core import lat_summary, snapshot_from_truth  # noqa: E402
from world.config import RadioConfig  # noqa: E402


class PerPacketBroker:
    def __init__(self, session, keys: Keys, cfg: RadioConfig, n: int, seed: int):
        self.session, self.keys, self.cfg, self.n = session, keys, cfg, n
        self.rng = stream(seed, "world", "radio")
        self.rejections = Rejections("legacy.rejected")
        self.snapshot = None
        self.sent = self.delivered = 0
        self.latency_ms: list[float] = []
        self._lock = threading.Lock()
        self._pubs = {j: session.declare_publisher(
            keys.radio_rx(j), congestion_control=zenoh.CongestionControl.DROP, express=True)
            for j in range(n)}
        self._subs = [session.declare_subscriber(keys.radio_tx("*"), self._on_tx),
                      session.declare_subscriber(keys.truth, self._on_truth)]

    def _on_truth(self, sample) -> None:
        try:
            t = decode(sample.payload.to_bytes(), expect=Truth, max_id=self.n)
        except CodecError:
            return
        self.snapshot = snapshot_from_truth(t)

    def _route(self, sender: int) -> list[tuple[int, float]]:
        snap, cfg = self.snapshot, self.cfg
        self.sent += 1
        if sender not in snap.index:
            return []
        out = []
        for j, d in snap.within(sender, cfg.range):
            if self.rng.random() < cfg.loss_at(d):
                continue
            delay = cfg.delay_ms + (self.rng.random() * cfg.jitter_ms if cfg.jitter_ms else 0.0)
            out.append((j, delay / 1000.0))
        self.delivered += len(out)
        return out

    def _on_tx(self, sample) -> None:
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        try:
            hb = decode(data, expect=Heartbeat, max_id=self.n)
        except CodecError as e:
            self.rejections.reject(e, key)
            return
        if hb.id != self.keys.agent_id_from(key) or self.snapshot is None:
            return
        with self._lock:
            routes = self._route(hb.id)
        for j, _ in routes:            # zero-delay channel in the benchmark
            self._pubs[j].put(data)
        if routes:
            self.latency_ms.append((time.time() - hb.t) * 1000.0)

    def stats(self, seq: int) -> RadioStats:
        lat = np.asarray(self.latency_ms, dtype=np.float32)
        return RadioStats(seq=seq, t=time.time(), sim_t=0.0, final=0,
                          counters={"sent": self.sent, "delivered": self.delivered},
                          latency_ms=lat_summary(lat), recent_ms={}, routed_upto={})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", default="main")
    p.add_argument("--agents", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--radio", default="{}")
    add_transport_args(p, role="client")
    args, _ = p.parse_known_args(argv)
    keys = Keys(args.run)
    session = transport_from_args(args, role="client").open(retry_s=30.0)
    b = PerPacketBroker(session, keys, RadioConfig(**json.loads(args.radio)), args.agents,
                        args.seed)
    pub = session.declare_publisher(keys.radio_stats)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    seq = 0
    while not stop.wait(0.5):
        seq += 1
        pub.put(encode(b.stats(seq)))
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
