"""What a recording holds, counted message by message: per-topic counts, bytes and times,
sequence gaps per sender, agents, liveliness changes, faults, rejected messages, and what
the senders' own final words say is missing at the end of their streams.

One accumulator for two places: the recorder fills it while it writes (and stores it as the
file's ``recording`` account, so ``info`` on a complete file reads the summary section
instead of every message), and ``info`` fills it by scanning a file that has no account (a
killed recorder's, a recovered one). Same rules, same numbers. Pure: no I/O.
"""

from __future__ import annotations

import math

from recorder.gaps import GapTracker
from recorder.wire import ALIVE_TOPIC, RAW_TOPIC, seq_stream

FAULT_TOPIC = "/faults/event"
MAX_FAULTS = 1000           # fault events listed in the account (all are counted)

# topics whose fields the census reads (all others: counted by size and time only)
NEEDS_FIELDS = {"/radio/tx", "/agent/cmd", "/agent/status", "/agent/obs", ALIVE_TOPIC,
                FAULT_TOPIC, RAW_TOPIC, "/radio/log", "/radio/stats", "/world/summary",
                "/world/arena"}


def needs_fields(topic: str) -> bool:
    return topic in NEEDS_FIELDS or topic.startswith("/control/")


class Census:
    def __init__(self):
        self.topics: dict[str, dict] = {}
        self.gaps = GapTracker()
        self.agents: set[int] = set()
        self.liveliness = {"up": 0, "down": 0}
        self.faults: list[dict] = []
        self.fault_count = 0
        self.rejected: dict[str, int] = {}
        self.messages = 0
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.deliveries_logged = 0
        self._radio_final: dict[int, int] = {}   # broker instance -> deliveries it counted
        self._radio_instance = 0
        self._radio_last_seq = 0
        self._radio_final_seen = False
        self.rate: float | None = None
        self.summary: dict | None = None
        self._away: set[int] = set()        # agents whose liveliness went down since

    def add(self, topic: str, log_time: int, nbytes: int, fields: dict | None = None,
            seq: int = 0) -> None:
        """One message as written: its channel topic, receive time (ns), payload size, and
        (for ``needs_fields`` topics) its JSON fields; ``seq`` its MCAP sequence number."""
        self.messages += 1
        p = self.topics.get(topic)
        if p is None:
            p = self.topics[topic] = {"messages": 0, "bytes": 0, "first_ns": log_time,
                                      "last_ns": log_time}
        p["messages"] += 1
        p["bytes"] += nbytes
        if log_time < p["first_ns"]:
            p["first_ns"] = log_time
        if log_time > p["last_ns"]:
            p["last_ns"] = log_time
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time
        if seq:
            st = seq_stream(topic, fields or {})
            if st is not None:
                stream, sender, from_one = st
                if topic == "/agent/obs" and sender in self._away:
                    self._away.discard(sender)      # the world sends no readings to an
                    self.gaps.resume(stream, sender, seq)   # agent it does not see alive
                else:
                    self.gaps.observe(stream, sender, seq, from_one)
                if isinstance(sender, int) and not isinstance(sender, bool):
                    self.agents.add(sender)
        if fields is None:
            return
        if topic == ALIVE_TOPIC:
            ev = fields.get("event")
            if ev in self.liveliness:
                self.liveliness[ev] += 1
            if isinstance(fields.get("agent"), int):
                self.agents.add(fields["agent"])
                if ev == "down":
                    self._away.add(fields["agent"])
        elif topic == FAULT_TOPIC:
            self.fault_count += 1
            if len(self.faults) < MAX_FAULTS:
                self.faults.append({k: fields.get(k) for k in ("t", "kind", "phase", "agents")})
        elif topic == RAW_TOPIC:
            r = str(fields.get("reason", "?"))
            self.rejected[r] = self.rejected.get(r, 0) + 1
        elif topic == "/radio/log":
            src = fields.get("src")
            self.deliveries_logged += len(src) if isinstance(src, list) else 0
        elif topic == "/radio/stats":
            self._radio_stats(fields, seq)
        elif topic == "/world/summary" and self.summary is None:
            data = fields.get("data")
            self.summary = data if isinstance(data, dict) else {}
        elif topic == "/world/arena" and self.rate is None:
            rate = ((fields.get("config") or {}).get("run") or {}).get("rate")
            if isinstance(rate, (int, float)) and rate > 0:
                self.rate = float(rate)

    def _radio_stats(self, f: dict, seq: int) -> None:
        """Deliveries each broker instance counted (a restarted broker numbers from 1)."""
        if seq and seq <= self._radio_last_seq:
            self._radio_instance += 1
        self._radio_last_seq = seq
        d = (f.get("counters") or {}).get("delivered")
        if isinstance(d, int):
            self._radio_final[self._radio_instance] = d
        if f.get("final") == 1:
            self._radio_final_seen = True

    # -- the senders' final words
    def close(self) -> dict:
        """Tails from the summary and the broker's accounts: heartbeats up to ``routed_upto``,
        truth up to the run's last tick, Status up to ``status_seq``; deliveries the broker
        counted that no radio/log entry names. Returns what it found (idempotent)."""
        s = self.summary or {}
        out = {}
        routed = (s.get("radio") or {}).get("routed_upto") or {}
        for k, v in routed.items():
            if _int(v) and str(k).isdigit():
                out.setdefault("/radio/tx", 0)
                out["/radio/tx"] += self.gaps.close("/radio/tx", int(k), v)
        for k, v in (s.get("status_seq") or {}).items():
            if _int(v) and str(k).isdigit():
                out.setdefault("/agent/status", 0)
                out["/agent/status"] += self.gaps.close("/agent/status", int(k), v)
        dur = s.get("duration_s")
        if isinstance(dur, (int, float)) and self.rate and math.isfinite(dur):
            out["/world/truth"] = self.gaps.close("/world/truth", None,
                                                  math.floor(dur * self.rate + 1e-6))
        return out

    @property
    def deliveries_counted(self) -> int | None:
        """Deliveries the broker counted, once its final account is in (else None)."""
        return sum(self._radio_final.values()) if self._radio_final_seen else None

    def as_dict(self) -> dict:
        counted = self.deliveries_counted
        return {"messages": self.messages, "start_ns": self.start_ns, "end_ns": self.end_ns,
                "topics": dict(sorted(self.topics.items())), "agents_seen": sorted(self.agents),
                "liveliness": dict(self.liveliness), "faults": list(self.faults),
                "fault_events": self.fault_count, "gaps": self.gaps.total_gaps,
                "streams": self.gaps.by_stream(), "rejected": sum(self.rejected.values()),
                "rejected_by_reason": dict(self.rejected),
                "radio": {"deliveries_logged": self.deliveries_logged,
                          "deliveries_counted": counted,
                          "deliveries_unknown": max(0, counted - self.deliveries_logged)
                          if counted is not None else None}}


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0
