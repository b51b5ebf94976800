"""``python -m recorder live``: the running swarm in Foxglove, over its WebSocket protocol.

Its own process and Zenoh client session (read-only: the ``observer`` role on a secure bus),
subscribed to what the scene is made of (``world/arena``, ``world/truth``, ``radio/log``,
the agents' ``status``, ``faults/event``, the agents' liveliness, and ``radio/tx`` once the
arena shows tasks, for the CBBA claims), folding it with the same ``SceneBuilder`` the
recorder writes into the MCAP file (``recorder/scene.py``), so a live view and a recording
show the same scene on the same topics. It serves them with the ``foxglove-sdk`` package's
WebSocket server (``pip install -e '.[live]'``), plus ``/world/telemetry`` as JSON for plots
(docs/foxglove-layout.json lays both out). The static arena is sent once and again to
every viewer that subscribes later (a viewer that connects mid-run gets the latest tasks and
coverage too). Open Foxglove, "Open connection", Foxglove WebSocket, ``ws://HOST:PORT``.

A receiver thread moves samples from Zenoh FIFO channels (filled by Zenoh's threads, no
GIL) to the main loop, so a slow viewer never stalls the router; the server drops what a
slow viewer cannot take. ``python -m world --live [PORT]`` starts this process for a run
(world/live.py).
"""

from __future__ import annotations

import collections
import logging
import threading
import time

import zenoh

from mesh.codec import CodecError
from mesh.keys import Keys
from mesh.messages import Telemetry
from mesh.transport import Transport, undeclare_quietly
from recorder import scene as scene_mod
from recorder.wire import ALIVE_TOPIC, family, fields_json, json_schema, structural_decode

log = logging.getLogger("recorder.live")
DEFAULT_PORT = 8765
FIFO = 1 << 16
FORWARDED = ("/world/telemetry",)       # JSON as it is, for Foxglove's plots


def scene_keys(keys: Keys) -> list[str]:
    """What the scene is made of (``radio/tx`` joins once the arena shows tasks)."""
    return [keys.arena, keys.truth, keys.radio_log, keys.status("*"), keys.fault_event,
            keys.telemetry, keys.summary]


class LiveServer:
    def __init__(self, run: str, transport: Transport, host: str = "127.0.0.1",
                 port: int = DEFAULT_PORT):
        self.keys = Keys(run)
        self.prefix = f"swarm/{run}"
        self.transport = transport
        self.host, self.port = host, port
        self.stop_event = threading.Event()
        self.scene = scene_mod.SceneBuilder()
        self.q: collections.deque = collections.deque(maxlen=FIFO)   # bounded: a live view drops, never grows
        self._resend: set = set()
        self._families: dict = {}
        self.sent: collections.Counter = collections.Counter()

    # -------------------------------------------------------------- foxglove side
    def _channels(self):
        import foxglove
        schema = foxglove.Schema(name=scene_mod.SCHEMA_NAME, encoding="jsonschema",
                                 data=scene_mod.SCHEMA)
        out = {tp: foxglove.Channel(tp, schema=schema, message_encoding="json")
               for tp in scene_mod.TOPICS}
        out["/world/telemetry"] = foxglove.Channel(
            "/world/telemetry", message_encoding="json",
            schema=foxglove.Schema(name="swarm.Telemetry", encoding="jsonschema",
                                   data=json_schema(Telemetry)))
        return out

    def _listener(self):
        import foxglove
        resend = self._resend

        class Listener(foxglove.ServerListener):
            def on_subscribe(self, client, channel):     # a late viewer: latched topics
                resend.add(channel.topic)
        return Listener()

    # -------------------------------------------------------------- bus side
    def _receiver(self, subs: list, stop: threading.Event) -> None:
        q, now = self.q, time.time_ns
        while not stop.is_set():
            got = 0
            for s in list(subs):
                for _ in range(64):
                    sample = s.try_recv()
                    if sample is None:
                        break
                    got += 1
                    q.append((now(), str(sample.key_expr), sample.payload.to_bytes()))
            if not got:
                time.sleep(0.002)

    def _on_alive(self, sample) -> None:
        self.q.append((time.time_ns(), str(sample.key_expr),
                       sample.kind == zenoh.SampleKind.PUT))

    def _handle(self, item, channels) -> None:
        t_ns, key, data = item
        if data is True or data is False:
            _, ident, rest = family(key, self.prefix)
            topic, f = ALIVE_TOPIC, {"key": rest, "agent": ident,
                                     "event": "up" if data else "down"}
        else:
            fam = self._families.get(key)
            if fam is None:
                fam = self._families[key] = family(key, self.prefix)
            topic = fam[0]
            try:
                _, f = structural_decode(data)
            except CodecError:
                return
            if topic in FORWARDED:
                try:
                    channels[topic].log(fields_json(Telemetry, f), log_time=t_ns)
                    self.sent[topic] += 1
                except ValueError:
                    pass
                return
        for tp, upd in self.scene.feed(topic, t_ns, f):
            channels[tp].log(upd, log_time=t_ns)
            self.sent[tp] += 1

    def run(self, duration: float | None = None) -> dict:
        import foxglove
        channels = self._channels()
        server = foxglove.start_server(name=f"swarm-mesh {self.keys.run}", host=self.host,
                                       port=self.port, server_listener=self._listener())
        session = self.transport.open(retry_s=30.0, should_stop=self.stop_event.is_set)
        subs = [session.declare_subscriber(k, zenoh.handlers.FifoChannel(FIFO))
                for k in scene_keys(self.keys)]
        alive = session.liveliness().declare_subscriber(self.keys.alive("*"), self._on_alive,
                                                        history=True)
        rx_stop = threading.Event()
        receiver = threading.Thread(target=self._receiver, args=(subs, rx_stop),
                                    name="zenoh-receiver", daemon=True)
        receiver.start()
        print(f"live: swarm/{self.keys.run} on ws://{self.host}:{server.port} "
              f"(Foxglove: Open connection, Foxglove WebSocket)", flush=True)
        t_end = time.monotonic() + duration if duration else None
        tx_sub = None
        try:
            while not self.stop_event.is_set():
                if t_end is not None and time.monotonic() >= t_end:
                    break
                try:
                    item = self.q.popleft()
                except IndexError:
                    self._latched(channels)
                    time.sleep(0.005)
                    continue
                self._handle(item, channels)
                if tx_sub is None and self.scene.state.board is not None:
                    tx_sub = session.declare_subscriber(self.keys.radio_tx("*"),
                                                        zenoh.handlers.FifoChannel(FIFO))
                    subs.append(tx_sub)         # the receiver takes it on its next pass
        finally:
            rx_stop.set()
            receiver.join(timeout=2.0)
            undeclare_quietly((*subs, alive))
            session.close()
            server.stop()
        return dict(self.sent)

    def _latched(self, channels) -> None:
        while self._resend:
            tp = self._resend.pop()
            upd = self.scene.latest.get(tp)
            if upd is not None:
                channels[tp].log(upd, log_time=time.time_ns())
