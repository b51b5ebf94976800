"""The radio broker: moves bytes between agents through the radio model, nothing more.

Every broadcast arrives on ``radio/tx/<id>``; the broker validates it (malformed, unknown or
spoofed senders are rejected and counted), asks the radio model who hears it against the latest
truth snapshot, and republishes the same bytes on ``radio/rx/<j>`` now or, when the channel
has a delay, at the scheduled time from a delivery thread.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time

import zenoh

from mesh.codec import CodecError, Rejections, decode
from mesh.keys import Keys
from mesh.messages import Heartbeat
from world.radio import RadioModel
from world.spatial import Snapshot

log = logging.getLogger("world.broker")
LATENCY_SAMPLES = 200_000


class RadioBroker:
    def __init__(self, session: zenoh.Session, keys: Keys, model: RadioModel, n_agents: int,
                 rejections: Rejections, clock):
        self.session = session
        self.keys = keys
        self.model = model
        self.n = n_agents
        self.rejections = rejections
        self.clock = clock                      # run time in seconds (for fault windows)
        self.snapshot: Snapshot | None = None   # replaced whole by the world each tick
        self.enabled = False                    # only route once the run has started
        self.latency_ms: list[float] = []       # sender stamp -> broker publish
        self.last_seq: dict[int, int] = {}
        self._lock = threading.Lock()
        self._heap: list = []
        self._cv = threading.Condition()
        self._tie = itertools.count()
        self._stop = False
        self._pubs = {j: session.declare_publisher(
            keys.radio_rx(j), congestion_control=zenoh.CongestionControl.DROP, express=True)
            for j in range(n_agents)}
        self._sub = session.declare_subscriber(keys.radio_tx("*"), self._on_tx)
        self._thread = threading.Thread(target=self._deliver_loop, name="radio-delivery",
                                        daemon=True)
        self._thread.start()

    def _on_tx(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        try:
            hb = decode(data, expect=Heartbeat, max_id=self.n)
        except CodecError as e:
            self.rejections.reject(e, key)
            return
        if hb.id != self.keys.agent_id_from(key):
            self.rejections.add("spoofed", f"packet says id {hb.id}", key)
            return
        snap = self.snapshot
        if snap is None or not self.enabled:
            return
        with self._lock:
            if not self.enabled:      # frozen while we waited: the run's counts are final
                return
            routes = self.model.route(hb.id, snap, self.clock())
            self.last_seq[hb.id] = hb.seq
        now = time.time()
        delayed = []
        for j, delay in routes:
            if delay <= 0.0:
                self._pubs[j].put(data)
            else:
                delayed.append((now + delay, next(self._tie), j, data))
        if routes and len(self.latency_ms) < LATENCY_SAMPLES:
            self.latency_ms.append((time.time() - hb.t) * 1000.0)
        if delayed:
            with self._cv:
                for item in delayed:
                    heapq.heappush(self._heap, item)
                self._cv.notify()

    def _deliver_loop(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (not self._heap or self._heap[0][0] > time.time()):
                    timeout = None if not self._heap else max(0.0, self._heap[0][0] - time.time())
                    self._cv.wait(timeout)
                if self._stop:
                    return
                due = []
                now = time.time()
                while self._heap and self._heap[0][0] <= now:
                    due.append(heapq.heappop(self._heap))
            for _, _, j, data in due:
                try:
                    self._pubs[j].put(data)
                except zenoh.ZError:
                    log.warning("delivery to %d failed", j)

    def freeze(self) -> dict[int, int]:
        """Stop routing (the run is over) and return the last routed sequence number per
        sender: the exact end of what the counters count, so a recording can recount them."""
        with self._lock:
            self.enabled = False
            return dict(self.last_seq)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=2)
        try:
            self._sub.undeclare()
        except zenoh.ZError:
            pass
