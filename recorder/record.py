"""``python -m recorder record``: every message of a run into one MCAP file, crash-safe.

Its own process and Zenoh client session, subscribed to every key family of the run
(``Keys.recorded``: all but the per-receiver radio copies, which ``radio/tx`` and the
broker's ``radio/log`` determine, see ``recorder/radio.py``) and to the agents' liveliness.
Samples land in one Zenoh FIFO channel per subscription, filled by Zenoh's own threads
without Python's GIL: a Python callback would wait for the GIL on Zenoh's receive thread,
stall the socket and make the world's router drop express/DROP messages on their way to us.
A receiver thread moves ``(receive time, key, bytes)`` from those channels to a queue, so
the recorder never slows the swarm down; a writer thread decodes each message (its
structure by default: values are kept as sent, since receivers validate them and a replay
must feed them the same; ``--validate`` applies the full mesh codec), keeps what it rejects
byte for byte on ``/raw`` and counts it, writes the rest as JSON on its key family's channel
(log_time = receive time, publish_time = the sender's ``t``, sequence = the sender's
``seq``), counts everything in a ``Census`` (per topic, sequence gaps per sender, agents,
faults), builds the Foxglove scene from truth and the links the broker's log shows, and
closes a chunk at least every ``flush_every`` seconds, so a SIGKILL loses at most that much.
At the end the census is closed with the senders' final words (the summary, the broker's
final account), so what a stream lost after its last message counts too, and written as the
file's ``recording`` account (what ``info`` reads from the summary section). Once subscribed
it publishes a first account on ``recorder/stats`` (the world waits for one with its file's
path before it starts agents: a token alone could be another recorder's) and declares the
``recorder/alive`` token; then the account about once a second, and once more, ``final``,
when the file is complete.
"""

from __future__ import annotations

import base64
import collections
import json
import logging
import threading
import time
from pathlib import Path

import zenoh
from mcap.writer import CompressionType, Writer

from mesh import PROTOCOL_VERSION
from mesh.codec import CodecError, decode, encode
from mesh.keys import Keys
from mesh.messages import ArenaInfo, RecorderStats, Summary
from mesh.procs import settle_heap
from mesh.transport import Transport, undeclare_quietly
from recorder import VERSION
from recorder import scene as scene_mod
from recorder.fastwrite import FastWriter
from recorder.census import Census
from recorder.wire import (ALIVE_SCHEMA, ALIVE_TOPIC, RAW_SCHEMA, RAW_TOPIC,
                           family, fields_json, json_schema, scene_json,
                           structural_decode)

log = logging.getLogger("recorder")
SCENE_INPUTS = scene_mod.SceneBuilder.TOPICS
MAX_QUEUE = 4_000_000        # messages waiting for the writer before we must drop (and count)
FIFO = 1 << 20               # samples Zenoh may hold for the receiver thread (GIL-free)
RECEIVE_BATCH = 64           # samples taken from one channel before looking at the next


# the run's config and its summary: declared structs (mesh/runconfig.py, mesh/summary.py) that
# metrics, render and replay read back; rare, so always fully checked
VALUES_CHECKED = (ArenaInfo, Summary)


class McapLog:
    """The writing side: channels per (family, kind), JSON messages, time-bounded chunks."""

    def __init__(self, path: Path, run: str, flush_every: float = 0.5,
                 chunk_bytes: int = 2 * 1024 * 1024, validate: bool = False,
                 writer: type[Writer] = FastWriter):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.run = run
        self.prefix = f"swarm/{run}"
        self._f = open(self.path, "wb")
        self.w = writer(self._f, compression=CompressionType.ZSTD, chunk_size=chunk_bytes)
        self.w.start(profile="", library=f"swarm-mesh recorder {VERSION}")
        self.flush_every = flush_every
        self.validate = validate            # full value checks (mesh codec), ~2x slower
        self._last_flush = time.monotonic()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._names: dict[int, str] = {}            # channel id -> its topic in the file
        self._families: dict[str, tuple[str, int | None, str]] = {}
        self.census = Census()
        self.bytes_in = 0
        self.scene = scene_mod.SceneBuilder()       # the Foxglove scene, from what passes
        self.arena: dict | None = None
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
            self._names[ch] = name
        return ch

    @property
    def messages(self) -> int:
        return self.census.messages

    def _add(self, ch: int, log_time: int, data: bytes, publish_time: int, seq: int,
             fields: dict | None = None) -> None:
        self.w.add_message(ch, log_time=log_time, data=data, publish_time=publish_time,
                           sequence=seq & 0xFFFFFFFF)
        self.census.add(self._names[ch], log_time, len(data), fields, seq & 0xFFFFFFFF)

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
                if cls in VALUES_CHECKED:   # what readers read back typed: its values too
                    decode(data)            # (kept as sent; a bad one goes to /raw, counted)
            if ident is not None:
                if "id" not in cls.FIELDS:
                    extra = {"agent": ident}
                elif f.get("id") != ident:
                    extra = {"key_id": ident}       # says another id than its key
            payload = fields_json(cls, f, extra, None if self.validate else data)
        except (CodecError, ValueError) as e:
            reason = e.reason if isinstance(e, CodecError) else "nonfinite"
            ch = self._channel(RAW_TOPIC, "raw", "swarm.Raw", RAW_SCHEMA)
            raw = {"key": rest, "reason": reason, "detail": getattr(e, "detail", str(e))[:200],
                   "data": base64.b64encode(data).decode()}
            self._add(ch, t_ns, json.dumps(raw).encode(), t_ns, 0, raw)
            return
        ch = self._channels.get((topic, cls.KIND))
        if ch is None:
            spec = ({"agent": {"type": "integer"}} if ident is not None and "id" not in cls.FIELDS
                    else {"key_id": {"type": "integer"}} if ident is not None else None)
            ch = self._channel(topic, cls.KIND, f"swarm.{cls.__name__}", json_schema(cls, spec))
        sent_t = f.get("t", f.get("now"))
        try:
            pub_ns = int(sent_t * 1e9) if sent_t is not None else t_ns
            seq = int(f.get("seq") or 0)
        except (TypeError, ValueError, OverflowError):
            pub_ns, seq = t_ns, 0
        self._add(ch, t_ns, payload, pub_ns, seq, {**f, **extra} if extra else f)
        if topic in SCENE_INPUTS:
            self._scene(topic, t_ns, f)
        if cls is ArenaInfo or cls is Summary:
            try:
                self._special(t_ns, cls(**f))
            except Exception as e:       # odd values in a well-formed message: keep going
                log.warning("no metadata from %s: %s", cls.__name__, e)

    def _special(self, t_ns: int, msg) -> None:
        cls = type(msg)
        if cls is ArenaInfo and self.arena is None:
            self.arena = {"size": msg.size, "obstacles": msg.obstacles,
                          "radio_range": msg.radio_range, "radius": msg.radius}
            cfg = msg.config or {}
            self.w.add_metadata("config", {"json": json.dumps(cfg), **{
                k: json.dumps(cfg.get(k)) for k in ("run", "scenario", "physics", "radio",
                                                    "protocol") if k in cfg}})
        elif cls is Summary and not self.summary_seen:
            self.summary_seen = True
            self.w.add_metadata("summary", {"json": json.dumps(msg.data)})

    def _scene(self, topic: str, t_ns: int, f: dict) -> None:
        """The scene updates this message brings about (recorder/scene.py), on their
        channels; a truth tick's timestamps are its own."""
        try:
            out = self.scene.feed(topic, t_ns, f)
        except Exception as e:          # odd values in a well-formed message: keep going
            log.warning("no scene from %s: %s", topic, e)
            return
        for tp, upd in out:
            ch = self._channel(tp, "scene", scene_mod.SCHEMA_NAME, scene_mod.SCHEMA)
            ts = f.get("t") if topic == "/world/truth" else None
            pub = int(ts * 1e9) if isinstance(ts, (int, float)) else t_ns
            self._add(ch, t_ns, scene_json(upd), pub,
                      int(f.get("seq") or 0) if topic == "/world/truth" else 0)

    def liveliness(self, t_ns: int, key: str, up: bool) -> None:
        topic, ident, rest = family(key, self.prefix)
        ch = self._channel(ALIVE_TOPIC, "alive", "swarm.Alive", ALIVE_SCHEMA)
        d = {"key": rest, "agent": ident, "event": "up" if up else "down"}
        self._add(ch, t_ns, json.dumps(d).encode(), t_ns, 0, d)
        self._scene(ALIVE_TOPIC, t_ns, d)

    def maybe_flush(self, force: bool = False) -> bool:
        now = time.monotonic()
        if force or now - self._last_flush >= self.flush_every:
            self.w.flush()          # closes the chunk in progress and flushes the file
            self._last_flush = now
            return True
        return False

    def account(self, lost: int) -> dict:
        """The census so far (the final one once ``finish`` closed it) with our own losses."""
        acc = self.census.as_dict()
        acc.update(path=str(self.path), bytes=self.bytes_in, lost=lost)
        return acc

    def finish(self, lost: int, extra: dict | None = None) -> dict:
        self.census.close()
        acc = self.account(lost)
        meta = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in acc.items()}
        meta["per_sender"] = json.dumps(self.census.gaps.per_sender())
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

    def _receiver(self, subs) -> None:
        """Stamp and queue every sample from the Zenoh FIFOs (its own thread, never blocks),
        at most ``RECEIVE_BATCH`` from one before the next, so receive order holds across
        key families within a pass."""
        q, stop = self.q, self._rx_stop
        recvs, now = [s.try_recv for s in subs], time.time_ns
        nap = 0.00025
        while True:
            got = 0
            for try_recv in recvs:
                for _ in range(RECEIVE_BATCH):
                    sample = try_recv()
                    if sample is None:
                        break
                    got += 1
                    if len(q) >= MAX_QUEUE:
                        self.lost += 1
                        continue
                    q.append((now(), str(sample.key_expr), sample.payload.to_bytes()))
            if got:
                nap = 0.00025
                continue
            if stop.is_set():
                return
            time.sleep(nap)
            nap = min(0.002, nap * 2)          # idle: fewer wake-ups; busy: ~0.25 ms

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
        subs = [session.declare_subscriber(k, zenoh.handlers.FifoChannel(FIFO))
                for k in keys.recorded]
        receiver = threading.Thread(target=self._receiver, args=(subs,), name="zenoh-receiver",
                                    daemon=True)
        receiver.start()
        alive = [session.liveliness().declare_subscriber(k, self._on_alive, history=True)
                 for k in keys.recorded_tokens]
        pub = session.declare_publisher(keys.recorder_stats)
        self._account = {"messages": 0, "bytes": 0, "gaps": 0, "rejected": 0, "streams": {},
                         "rejected_by_reason": {}}   # (the writer thread owns mlog)
        settle_heap()
        self._publish(pub, 0, final=False)      # "subscribed": the world waits for its path
        token = session.liveliness().declare_token(keys.recorder_alive)
        log.info("recording %s to %s", ", ".join(keys.recorded), self.path)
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
            undeclare_quietly((*subs, *alive))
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
