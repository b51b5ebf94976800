"""``python -m recorder record``: every message of a run into one MCAP file, crash-safe.

Its own process and Zenoh client session, subscribed to ``swarm/<run>/**`` and to the agents'
liveliness. Samples land in a Zenoh FIFO channel, which is filled by Zenoh's own threads
without Python's GIL: a Python callback would wait for the GIL on Zenoh's receive thread,
stall the socket and make the world's router drop express/DROP messages on their way to us
(that was the "gaps" of early runs: real loss, 106 of 37k messages in a 12-agent run). A
receiver thread moves ``(receive time, key, bytes)`` from that channel to a queue, so the
recorder never slows the swarm down; a writer thread decodes each message (its structure by
default: values are kept as sent, since receivers validate them and a replay must feed them
the same; ``--validate`` applies the full mesh codec), keeps what it rejects byte for byte
on ``/raw`` and counts it, writes the rest as JSON on its key family's channel (log_time =
receive time, publish_time = the sender's ``t``, sequence =
the sender's ``seq``), accounts sequence gaps per sender, builds the Foxglove scene from truth
and closes a chunk at least every ``flush_every`` seconds, so a SIGKILL loses at most that
much. Once subscribed it publishes a first account on ``recorder/stats`` (the world waits for
one with its file's path before it starts agents: a token alone could be another recorder's)
and declares the ``recorder/alive`` token; then the account about once a second, and once
more, ``final``, when the file is complete.
"""

from __future__ import annotations

import collections
import base64
import json
import logging
import threading
import time
from pathlib import Path

import zenoh
from mcap.writer import CompressionType

from mesh import PROTOCOL_VERSION
from mesh.codec import CodecError, decode, encode
from mesh.keys import Keys
from mesh.messages import ArenaInfo, RecorderStats, Summary, Truth
from mesh.transport import Transport, undeclare_quietly
from recorder import VERSION
from recorder import scene as scene_mod
from recorder.fastwrite import FastWriter
from recorder.gaps import GapTracker
from recorder.wire import (ALIVE_SCHEMA, ALIVE_TOPIC, RAW_SCHEMA, RAW_TOPIC, SCENE_TOPIC,
                           SEQ_STREAMS, NOT_FROM_ONE, family, fields_json, json_schema,
                           structural_decode)

log = logging.getLogger("recorder")
MAX_QUEUE = 4_000_000        # messages waiting for the writer before we must drop (and count)
FIFO = 1 << 20               # samples Zenoh may hold for the receiver thread (GIL-free)
SCENE_EVERY = 0.1            # s of truth time between scene updates


class McapLog:
    """The writing side: channels per (family, kind), JSON messages, time-bounded chunks."""

    def __init__(self, path: Path, run: str, flush_every: float = 0.5,
                 chunk_bytes: int = 2 * 1024 * 1024, validate: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.run = run
        self.prefix = f"swarm/{run}"
        self._f = open(self.path, "wb")
        self.w = FastWriter(self._f, compression=CompressionType.ZSTD, chunk_size=chunk_bytes)
        self.w.start(profile="", library=f"swarm-mesh recorder {VERSION}")
        self.flush_every = flush_every
        self.validate = validate            # full value checks (mesh codec), ~2x slower
        self._last_flush = time.monotonic()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._families: dict[str, tuple[str, int | None, str]] = {}
        self.gaps = GapTracker()
        self.messages = 0
        self.bytes_in = 0
        self.rejected: dict[str, int] = {}
        self.per_topic: dict[str, int] = {}
        self.arena: dict | None = None
        self._last_scene_t = -1e18
        self.summary_seen = False
        self.w.add_metadata("recorder", {"run": run, "version": VERSION,
                                         "protocol": str(PROTOCOL_VERSION),
                                         "started": f"{time.time():.6f}", "path": str(path)})

    # -- channels
    def _schema(self, name: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._schemas[name] = self.w.register_schema(name, "jsonschema", data)
        return sid

    def _channel(self, topic: str, kind: str, schema_name: str, schema: bytes) -> int:
        ch = self._channels.get((topic, kind))
        if ch is None:
            taken = {t for t, _ in self._channels}
            name = topic if topic not in taken else f"{topic}:{kind}"
            ch = self.w.register_channel(name, "json", self._schema(schema_name, schema),
                                         {"run": self.run, "kind": kind})
            self._channels[(topic, kind)] = ch
        return ch

    def _add(self, ch: int, topic: str, log_time: int, data: bytes, publish_time: int,
             seq: int) -> None:
        self.w.add_message(ch, log_time=log_time, data=data, publish_time=publish_time,
                           sequence=seq & 0xFFFFFFFF)
        self.messages += 1
        self.per_topic[topic] = self.per_topic.get(topic, 0) + 1

    # -- one bus message
    def write(self, t_ns: int, key: str, data: bytes) -> None:
        fam = self._families.get(key)
        if fam is None:
            fam = self._families[key] = family(key, self.prefix)
        topic, ident, rest = fam
        self.bytes_in += len(data)
        extra = None
        try:
            if self.validate:           # the full mesh codec: values too
                msg = decode(data)
                cls, f = type(msg), {n: getattr(msg, n) for n in type(msg).FIELDS}
            else:
                cls, f = structural_decode(data)
            if ident is not None:
                if topic == "/radio/rx":
                    extra = {"receiver": ident}
                elif "id" not in cls.SPEC:
                    extra = {"agent": ident}
                elif f.get("id") != ident:
                    extra = {"key_id": ident}       # says another id than its key
            payload = fields_json(cls, f, extra)
        except (CodecError, ValueError) as e:
            reason = e.reason if isinstance(e, CodecError) else "nonfinite"
            self.rejected[reason] = self.rejected.get(reason, 0) + 1
            ch = self._channel(RAW_TOPIC, "raw", "swarm.Raw", RAW_SCHEMA)
            raw = json.dumps({"key": rest, "reason": reason,
                              "detail": getattr(e, "detail", str(e))[:200],
                              "data": base64.b64encode(data).decode()}).encode()
            self._add(ch, RAW_TOPIC, t_ns, raw, t_ns, 0)
            return
        ch = self._channels.get((topic, cls.KIND))
        if ch is None:
            spec = {"receiver": {"type": "integer"}} if topic == "/radio/rx" else (
                {"agent": {"type": "integer"}} if ident is not None and "id" not in cls.SPEC
                else {"key_id": {"type": "integer"}} if ident is not None else None)
            ch = self._channel(topic, cls.KIND, f"swarm.{cls.__name__}", json_schema(cls, spec))
        sent_t = f.get("t", f.get("now"))
        try:
            pub_ns = int(sent_t * 1e9) if sent_t is not None else t_ns
            seq = int(f.get("seq") or 0)
        except (TypeError, ValueError, OverflowError):
            pub_ns, seq = t_ns, 0
        self._add(ch, topic, t_ns, payload, pub_ns, seq)
        if seq and topic in SEQ_STREAMS:
            sender = f.get("id") if SEQ_STREAMS[topic] else None
            self.gaps.observe(topic, sender, seq, topic not in NOT_FROM_ONE)
        if cls is Truth or cls is ArenaInfo or cls is Summary:
            try:
                self._special(t_ns, cls(**f))
            except Exception as e:       # odd values in a well-formed message: keep going
                log.warning("no scene/metadata from %s: %s", cls.__name__, e)

    def _special(self, t_ns: int, msg) -> None:
        cls = type(msg)
        if cls is Truth:
            self._scene(t_ns, msg)
        elif cls is ArenaInfo and self.arena is None:
            self.arena = {"size": msg.size, "obstacles": msg.obstacles,
                          "radio_range": msg.radio_range, "radius": msg.radius}
            cfg = msg.config or {}
            self.w.add_metadata("config", {"json": json.dumps(cfg), **{
                k: json.dumps(cfg.get(k)) for k in ("run", "scenario", "physics", "radio",
                                                    "protocol") if k in cfg}})
        elif cls is Summary and not self.summary_seen:
            self.summary_seen = True
            self.w.add_metadata("summary", {"json": json.dumps(msg.data)})

    def _scene(self, t_ns: int, truth: Truth) -> None:
        if truth.sim_t - self._last_scene_t < SCENE_EVERY - 1e-9:
            return
        self._last_scene_t = truth.sim_t
        upd = scene_mod.scene_update(truth.t, {"ids": truth.ids, "x": truth.x, "y": truth.y,
                                               "vx": truth.vx, "vy": truth.vy}, self.arena)
        ch = self._channel(SCENE_TOPIC, "scene", scene_mod.SCHEMA_NAME, scene_mod.SCHEMA)
        self._add(ch, SCENE_TOPIC, t_ns, json.dumps(upd, separators=(",", ":")).encode(),
                  int(truth.t * 1e9), truth.seq)

    def liveliness(self, t_ns: int, key: str, up: bool) -> None:
        topic, ident, rest = family(key, self.prefix)
        ch = self._channel(ALIVE_TOPIC, "alive", "swarm.Alive", ALIVE_SCHEMA)
        payload = json.dumps({"key": rest, "agent": ident, "event": "up" if up else "down"})
        self._add(ch, ALIVE_TOPIC, t_ns, payload.encode(), t_ns, 0)

    def maybe_flush(self, force: bool = False) -> bool:
        now = time.monotonic()
        if force or now - self._last_flush >= self.flush_every:
            self.w.flush()          # closes the chunk in progress and flushes the file
            self._last_flush = now
            return True
        return False

    def account(self, lost: int) -> dict:
        return {"path": str(self.path), "messages": self.messages, "bytes": self.bytes_in,
                "gaps": self.gaps.total_gaps, "lost": lost,
                "rejected": sum(self.rejected.values()), "rejected_by_reason": dict(self.rejected),
                "streams": self.gaps.by_stream(), "topics": dict(self.per_topic)}

    def finish(self, lost: int, extra: dict | None = None) -> dict:
        acc = self.account(lost)
        meta = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in acc.items()}
        meta["per_sender"] = json.dumps(self.gaps.per_sender())
        meta["ended"] = f"{time.time():.6f}"
        for k, v in (extra or {}).items():
            meta[k] = v if isinstance(v, str) else json.dumps(v)
        self.w.add_metadata("recording", meta)
        now = time.time_ns()        # the account as a file too (and an attachment group, so
        self.w.add_attachment(now, now, "recording.json", "application/json",   # validators
                              json.dumps(acc, indent=1).encode())  # find no empty summary group)
        self.w.finish()
        self._f.close()
        acc["file_bytes"] = self.path.stat().st_size
        return acc


class Recorder:
    """The process shell: session, subscriptions, queue, writer thread, stats."""

    def __init__(self, run: str, path: str | Path, transport: Transport,
                 flush_every: float = 0.5, grace: float = 0.3, validate: bool = False):
        self.keys = Keys(run)
        self.path = Path(path)
        self.transport = transport
        self.flush_every = flush_every
        self.grace = grace
        self.validate = validate
        self.q: collections.deque = collections.deque()
        self.lost = 0
        self.stop_event = threading.Event()
        self._drain = threading.Event()
        self._rx_stop = threading.Event()
        self._account: dict = {}
        self._final: dict | None = None

    def _receiver(self, sub) -> None:
        """Stamp and queue every sample from the Zenoh FIFO (its own thread, never blocks)."""
        q, stop = self.q, self._rx_stop
        try_recv, now = sub.try_recv, time.time_ns
        nap = 0.00025
        while True:
            sample = try_recv()
            if sample is None:
                if stop.is_set():
                    return
                time.sleep(nap)
                nap = min(0.002, nap * 2)      # idle: fewer wake-ups; busy: ~0.25 ms
                continue
            nap = 0.00025
            if len(q) >= MAX_QUEUE:
                self.lost += 1
                continue
            q.append((now(), str(sample.key_expr), sample.payload.to_bytes()))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self.q.append((time.time_ns(), str(sample.key_expr),
                       sample.kind == zenoh.SampleKind.PUT))

    def _writer(self, mlog: McapLog) -> None:
        q = self.q
        pop = q.popleft
        try:
            while True:
                try:
                    item = pop()
                except IndexError:
                    if self._drain.is_set():
                        break
                    if mlog.maybe_flush():
                        self._account = mlog.account(self.lost)
                    time.sleep(0.002)
                    continue
                data = item[2]
                if data is True or data is False:
                    mlog.liveliness(item[0], item[1], data)
                else:
                    mlog.write(item[0], item[1], data)
                if mlog.messages % 256 == 0 and mlog.maybe_flush():
                    self._account = mlog.account(self.lost)
        except Exception:
            log.exception("writer failed; finishing the file with what it has")
            self.lost += len(q)
            q.clear()
        self._final = mlog.finish(self.lost)

    def run(self, duration: float | None = None) -> dict:
        keys = self.keys
        session = self.transport.open(retry_s=30.0)
        mlog = McapLog(self.path, keys.run, self.flush_every, validate=self.validate)
        writer = threading.Thread(target=self._writer, args=(mlog,), name="mcap-writer",
                                  daemon=True)
        writer.start()
        sub = session.declare_subscriber(keys.all, zenoh.handlers.FifoChannel(FIFO))
        receiver = threading.Thread(target=self._receiver, args=(sub,), name="zenoh-receiver",
                                    daemon=True)
        receiver.start()
        alive = session.liveliness().declare_subscriber(keys.alive("*"), self._on_alive,
                                                        history=True)
        pub = session.declare_publisher(keys.recorder_stats)
        self._account = {"messages": 0, "bytes": 0, "gaps": 0, "rejected": 0, "streams": {},
                         "rejected_by_reason": {}}   # (the writer thread owns mlog)
        self._publish(pub, 0, final=False)      # "subscribed": the world waits for its path
        token = session.liveliness().declare_token(keys.recorder_alive)
        log.info("recording %s to %s", keys.all, self.path)
        seq = 0
        t_end = time.monotonic() + duration if duration else None
        try:
            while not self.stop_event.wait(1.0):
                seq += 1
                self._publish(pub, seq, final=False)
                if t_end is not None and time.monotonic() >= t_end:
                    break
        finally:
            time.sleep(self.grace)          # what is in flight still lands
            token.undeclare()
            self._rx_stop.set()             # the receiver empties the FIFO, then ends
            receiver.join()
            undeclare_quietly((sub, alive))
            self._drain.set()
            writer.join()
            seq += 1
            self._publish(pub, seq, final=True)
            time.sleep(0.1)
            session.close()
        return self._final or {}

    def _publish(self, pub, seq: int, final: bool) -> None:
        acc = self._final if final else self._account
        if not acc:
            return
        msg = RecorderStats(seq=seq, t=time.time(), path=str(self.path)[:4096],
                            messages=acc["messages"], bytes=acc["bytes"], gaps=acc["gaps"],
                            lost=self.lost, rejected=acc["rejected"], final=int(final),
                            ext={"streams": acc["streams"], "queue": len(self.q),
                                 "rejected_by_reason": acc["rejected_by_reason"],
                                 "file_bytes": acc.get("file_bytes", 0)})
        try:
            pub.put(encode(msg))
        except zenoh.ZError as e:
            log.warning("stats not published: %s", e)


def default_path(run: str) -> Path:
    return Path("runs") / f"{run}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
