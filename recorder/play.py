"""``play FILE [--rate X] [--topics ...] [--loop] [--run NEW_ID]``: a recording back on Zenoh.

Every recorded message is put again on its original key (under ``swarm/NEW_ID/`` if asked)
at its original receive time, scaled by ``rate``, re-encoded exactly as the mesh codec wrote
it (``wire.to_wire``); messages the codec had rejected are put back byte for byte from the
raw channel, and liveliness changes become liveliness tokens again. Publishers use
``CongestionControl.BLOCK``: a player may be late under load, but it never drops. The
recorder's own channels (``/scene``, ``/recorder/stats``) are not played.

The radio: ``radio/tx``, ``radio/log`` and ``radio/stats`` are played as recorded, and the
per-receiver batches on ``radio/rx/<j>``, which the recorder does not keep, are rebuilt from
the broadcasts and the broker's log (``recorder/radio.py``) and played at the moment each
was due, so a listener on ``radio/rx/<j>`` hears what receiver j heard (every field but the
broker's flush stamp ``t``, which is that estimate). Rebuilding, rather than letting a live
broker route the played broadcasts again, keeps the recorded deliveries: a second broker
would draw its own losses against its own clock. So play onto a bus with no broker of the
same run id (``--run NEW_ID``), as for every other topic. ``--topics /radio/rx`` plays only
the rebuilt batches; a batch whose packets are not all in the recording is not played
(counted in ``rx_not_rebuilt``).
"""

from __future__ import annotations

import base64
import heapq
import itertools
import json
import logging
import time

import zenoh

from mesh.keys import Keys
from recorder.logfile import Log, LogError
from recorder.radio import RadioRebuild
from recorder.wire import ALIVE_TOPIC, RAW_TOPIC, SCENE_TOPIC, from_json, to_wire

log = logging.getLogger("recorder.play")
SKIP = {SCENE_TOPIC, "/recorder/stats"}     # and every /scene/... channel (SCENE_TOPIC + "/")
RX_TOPIC = "/radio/rx"          # not recorded: rebuilt from /radio/tx and /radio/log
LOOKAHEAD_NS = 1_000_000_000    # rebuilt batches are due up to ~0.1 s before their log entry


def key_for(topic: str, d: dict) -> str | None:
    """The bus key (after ``swarm/<run>/``) a recorded message came from.

    ``family`` took the first numeric chunk out of the key: it is the agent id of
    ``agent/<i>/...``, the last chunk of ``radio/tx/<i>`` and ``alive/<i>``."""
    parts = [p for p in topic.split("/") if p]
    ident = d.get("key_id", d.get("agent", d.get("id")))
    if not parts:
        return None
    if parts[0] == "agent" and ident is not None:
        return "/".join(["agent", str(ident)] + parts[1:])
    if parts[0] in ("radio", "alive") and ident is not None:
        return "/".join(parts + [str(ident)])
    return "/".join(parts)


def _match(topic: str, wanted: list[str] | None) -> bool:
    if not wanted:
        return True
    for w in wanted:
        w = "/" + w.strip("/")
        if topic == w or topic.startswith(w + "/"):
            return True
    return False


def messages(path: str, topics: list[str] | None = None, stats: dict | None = None):
    """``(log_time ns, key after the run prefix, bytes | ("alive", up))`` in time order,
    the rebuilt radio batches among them."""
    lg = Log(path)
    radio = RadioRebuild() if _match(RX_TOPIC, topics) else None
    heap: list = []
    order = itertools.count()
    stats = stats if stats is not None else {}
    stats.setdefault("rx_not_rebuilt", 0)

    def push_batches(batches):
        for b in batches:
            data = b.data()
            if data is None:
                stats["rx_not_rebuilt"] += 1
                continue
            heapq.heappush(heap, (int(b.due * 1e9), next(order), f"radio/rx/{b.to}", data))
    for e in lg.messages():
        if radio is not None and e.topic == "/radio/tx":
            push_batches(radio.tx(e.log_time, e.data))
        elif radio is not None and e.topic == "/radio/log":
            push_batches(radio.log(e.log_time, json.loads(e.data)))
        item = _item(e) if (e.topic not in SKIP and not e.topic.startswith(SCENE_TOPIC + "/")
                            and _match(e.topic, topics)) else None
        if item is not None:
            heapq.heappush(heap, (e.log_time, next(order), *item))
        while heap and heap[0][0] <= e.log_time - LOOKAHEAD_NS:
            t, _, key, data = heapq.heappop(heap)
            yield t, key, data
    if radio is not None:
        push_batches(radio.finish())
    while heap:
        t, _, key, data = heapq.heappop(heap)
        yield t, key, data


def _item(e) -> tuple[str, object] | None:
    """(key, bytes or ("alive", up)) of one recorded message."""
    if e.topic == RAW_TOPIC:
        d = json.loads(e.data)
        return d["key"].strip("/"), base64.b64decode(d["data"])
    if e.topic == ALIVE_TOPIC:
        d = json.loads(e.data)
        return d["key"].strip("/"), ("alive", d["event"] == "up")
    d = from_json(e.data)
    key = key_for(e.topic, d)
    data = to_wire(d)
    if key is None or data is None:
        return None
    return key, data


def recorded_run(path: str) -> str:
    lg = Log(path)
    for _ in lg.records():          # the recorder's metadata comes first
        run = (lg.metadata.get("recorder") or {}).get("run")
        if run:
            return run
    raise LogError(f"{path}: no recorder metadata: which run is this?")


def play(path: str, transport, rate: float = 1.0, topics: list[str] | None = None,
         loop: bool = False, new_run: str | None = None, start_delay: float = 0.5) -> dict:
    if rate <= 0:
        raise ValueError("--rate must be > 0")
    keys = Keys(new_run or recorded_run(path))
    session = transport.open(retry_s=10.0)
    pubs: dict[str, zenoh.Publisher] = {}
    tokens: dict[str, object] = {}
    published = 0
    late_ms: list[float] = []
    stats: dict = {}
    time.sleep(start_delay)        # let subscribers' declarations reach us
    wall0 = time.monotonic()
    try:
        while True:
            t0 = None
            lap0 = time.monotonic()
            for log_t, key, data in messages(path, topics, stats):
                if t0 is None:
                    t0 = log_t
                due = lap0 + (log_t - t0) / 1e9 / rate
                delay = due - time.monotonic()
                if delay > 0.0005:
                    time.sleep(delay)
                elif delay < -0.001 and len(late_ms) < 1_000_000:
                    late_ms.append(-delay * 1000.0)
                full = f"{keys.base}/{key}"
                if isinstance(data, tuple):
                    up = data[1]
                    if up and full not in tokens:
                        tokens[full] = session.liveliness().declare_token(full)
                    elif not up and full in tokens:
                        tokens.pop(full).undeclare()
                    published += 1
                    continue
                pub = pubs.get(full)
                if pub is None:
                    pub = pubs[full] = session.declare_publisher(
                        full, congestion_control=zenoh.CongestionControl.BLOCK)
                pub.put(data)
                published += 1
            if not loop or t0 is None:
                break
            for tok in tokens.values():
                tok.undeclare()
            tokens.clear()
        wall = time.monotonic() - wall0
        time.sleep(0.2)            # let the last puts leave before the session closes
    finally:
        for tok in tokens.values():
            try:
                tok.undeclare()
            except zenoh.ZError:
                pass
        session.close()
    late_ms.sort()
    return {"published": published, "wall_s": wall, "run": keys.run, "late": len(late_ms),
            "late_p99_ms": late_ms[int(0.99 * (len(late_ms) - 1))] if late_ms else 0.0,
            "rx_not_rebuilt": stats.get("rx_not_rebuilt", 0)}
