"""The world's side of chaos: control requests in, faults executed, detection measured.

Why: a fault must be injected by the one who owns the thing that fails. The world is the
supervisor of the agents it spawned, so it executes ``control/supervisor`` requests (kill =
SIGKILL, stop = SIGSTOP, cont = SIGCONT, respawn = kill and start again with the same id,
optionally with extra agent flags such as ``--byzantine fixed``) for agents it owns;
``control/radio`` requests are applied by the radio broker process (world/broker.py) as
time-windowed RadioEffects, with the same parser (``radio_effect``), and recorded here for
the summary. It never trusts a request: each is decoded and checked.

Signals and spawns run on the main thread (PR_SET_PDEATHSIG is per thread): requests are
queued by the Zenoh callback and executed in the next control tick. The world then measures
what the swarm noticed: liveliness DELETE after a kill/stop (``latency_s``) and the last
neighbour that dropped the agent from its table (``neighbour_latency_s``, from the agents'
Status reports), and computes the mission figures over honest agents only.
"""

from __future__ import annotations

import collections
import logging
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from mesh.codec import CodecError, decode, to_dict
from mesh.keys import Keys
from mesh.messages import Control, FaultEvent
from mesh.metrics import circ_mean, heading_of, order_parameter, steady_mean, wrap
from world.radio import RadioEffect

log = logging.getLogger("world.control")
SUPERVISOR_OPS = ("kill", "stop", "cont", "respawn")
SERIES_EVERY = 0.5          # s, honest order series sampling
DECODE_FAILS = ("oversize", "malformed", "version", "kind", "schema", "type", "nonfinite",
                "range", "unknown_id")


def radio_effect(ctrl: Control, now: float) -> RadioEffect:
    """A RadioEffect from a ``radio`` control request (raises CodecError if args are bad).

    args: ``start``/``end`` (run seconds; default now .. now + ``duration``), ``region``
    [x0, y0, x1, y1], ``partition`` (bool), ``loss`` (0..1), ``delay_ms`` (>= 0), ``range``
    (multiplier, 0..10); ``ctrl.agents`` is the agent set (empty = none / whole swarm).
    """
    a = ctrl.args

    def num(name, default, lo, hi):
        v = a.get(name, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or not lo <= v <= hi:
            raise CodecError("range", f"radio {name}={v!r} outside [{lo}, {hi}]")
        return float(v)
    start = num("start", now, 0.0, 1e9)
    end = num("end", start + num("duration", 1e9, 0.0, 1e9), 0.0, 1e9)
    region = a.get("region")
    if region is not None:
        if not (isinstance(region, list) and len(region) == 4 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in region)):
            raise CodecError("schema", "radio region must be [x0, y0, x1, y1]")
        x0, y0, x1, y1 = (float(x) for x in region)
        region = (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
    partition = a.get("partition", False)
    if not isinstance(partition, bool):
        raise CodecError("type", "radio partition must be a bool")
    return RadioEffect(start=start, end=end,
                       agents=frozenset(ctrl.agents) if ctrl.agents else None, region=region,
                       partition=partition, loss=num("loss", 0.0, 0.0, 1.0),
                       delay_ms=num("delay_ms", 0.0, 0.0, 60_000.0),
                       range=num("range", 1.0, 0.0, 10.0))


def detection(executed: list[dict], liveliness: list[dict], drops: dict) -> list[dict]:
    """Pure: per executed kill/stop, when the swarm noticed it.

    ``executed``: [{agent, op, t}] (wall time the signal was sent); ``liveliness``: the world's
    [{agent, event, t}]; ``drops``: {(reporter, agent): [wall times it dropped agent]}."""
    out = []
    hung = {}                   # reporter -> [(stop t, cont t)]: a stopped agent notices late
    for ex in executed:
        if ex["op"] == "stop":
            hung.setdefault(ex["agent"], []).append([ex["t"], float("inf")])
        elif ex["op"] in ("cont", "kill", "respawn") and hung.get(ex["agent"]):
            hung[ex["agent"]][-1][1] = min(hung[ex["agent"]][-1][1], ex["t"])

    def was_hung(rep, t):
        return any(a - 0.05 <= t <= b for a, b in hung.get(rep, []))
    for ex in executed:
        if ex["op"] not in ("kill", "stop", "respawn"):
            continue
        i, t = ex["agent"], ex["t"]
        downs = [e["t"] for e in liveliness if e["agent"] == i and e["event"] == "down"
                 and e["t"] >= t - 0.05]
        firsts = []
        for (rep, who), ts in drops.items():
            if who == i and rep != i and not was_hung(rep, t):
                after = [x for x in ts if x >= t - 0.05]
                if after:
                    firsts.append(min(after))
        kind = {"kill": "crash", "stop": "hang", "respawn": "restart"}[ex["op"]]
        if ex.get("byzantine"):
            kind = "byzantine"          # respawned as a liar
        d = {"agent": i, "kind": kind,
             "latency_s": round(min(downs) - t, 3) if downs else None,
             "neighbour_latency_s": round(max(firsts) - t, 3) if firsts else None,
             "neighbours_noticed": len(firsts)}
        if ex["op"] == "respawn":
            ups = [e["t"] for e in liveliness if e["agent"] == i and e["event"] == "up"
                   and e["t"] >= t]
            d["rejoin_s"] = round(min(ups) - t, 3) if ups else None
        out.append(d)
    return out


class ChaosControl:
    """Installed into a World: subscribes to control requests, executes them each tick,
    starts the faults process for ``--chaos PLAN``, and adds its figures to the summary."""

    def __init__(self, world, plan: str | None = None):
        self.world = world
        self.plan = plan
        self.keys: Keys = world.keys
        self.queue: collections.deque = collections.deque(maxlen=10_000)
        self.events: list[dict] = []             # FaultEvents heard on faults/event
        self.executed: list[dict] = []           # what this supervisor did: {agent, op, t}
        self.requests = 0
        self.radio_effects: list[dict] = []
        self.malicious: dict[int, str] = {}      # id -> strategy (from respawn requests)
        self.malicious_since: float | None = None
        self.extra_args: dict[int, list[str]] = {}
        self.drops: dict[tuple[int, int], list[float]] = {}
        self.cross_links: list[tuple[float, int]] = []   # (t, links across partition cuts)
        self.unauthorized = 0                    # joins refused (reported by the prober)
        self.spoofed_at_router = 0               # spoofs the router dropped (by the prober)
        self.fuzz_sent = 0                       # malformed messages the floods sent
        self.honest_series: list[tuple[float, float]] = []
        self.heading_series: list[tuple[float, float]] = []   # honest circular-mean heading
        self.heading_at_onset: float | None = None
        self.honest_heading: float | None = None
        self.reported_heading: float | None = None
        self.liar_reported: dict[int, float] = {}
        self._last_series = -1e9
        self._last_scan = 0.0
        self._lock = threading.Lock()
        self.faults_proc: subprocess.Popen | None = None
        self.subs = []
        world.on_start.append(self.start)
        world.hooks_tick.append(self.tick)
        world.hooks_end.append(self.end)
        world.agent_argv_extra.append(lambda i: list(self.extra_args.get(i, [])))

    # ---------------------------------------------------------------- start (main thread)
    def start(self, world) -> None:
        s = world.session
        self.subs = [s.declare_subscriber(self.keys.control("supervisor"), self._on_supervisor),
                     s.declare_subscriber(self.keys.control("radio"), self._on_radio),
                     s.declare_subscriber(self.keys.fault_event, self._on_fault_event)]
        if self.plan:
            self.faults_proc = self._start_faults(world)

    def _start_faults(self, world) -> subprocess.Popen:
        from world.supervisor import _die_with_parent
        argv = [world.cfg.python or sys.executable, "-m", "faults", "--plan", self.plan,
                "--run", self.keys.run, *world.child_link("faults")]
        out = subprocess.DEVNULL
        log_dir = getattr(world.supervisor, "log_dir", None)
        if log_dir is not None:
            out = open(log_dir / "faults.log", "ab")
        p = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        if out is not subprocess.DEVNULL:
            out.close()
        log.info("faults process pid %d with plan %s", p.pid, self.plan)
        return p

    # ---------------------------------------------------------------- zenoh callbacks
    def _decode(self, sample, cls):
        try:
            return decode(sample.payload.to_bytes(), expect=cls, max_id=self.world.n)
        except CodecError as e:
            self.world.rejections.reject(e, str(sample.key_expr))
            return None

    def _on_supervisor(self, sample) -> None:
        c = self._decode(sample, Control)
        if c is None:
            return
        if c.op not in SUPERVISOR_OPS:
            self.world.rejections.add("range", f"control op {c.op!r}", str(sample.key_expr))
            return
        self.queue.append(c)

    def _on_radio(self, sample) -> None:
        c = self._decode(sample, Control)
        if c is None:
            return
        if c.op != "radio":
            self.world.rejections.add("range", f"radio op {c.op!r}", str(sample.key_expr))
            return
        try:
            e = radio_effect(c, self.world.run_time())
        except CodecError as err:
            self.world.rejections.reject(err, str(sample.key_expr))
            return
        # the broker process applies the same request itself (it hears control/radio too);
        # here it is kept for the summary and the partition checks
        with self._lock:
            self.radio_effects.append({"start": e.start, "end": e.end,
                                       "agents": sorted(e.agents) if e.agents else None,
                                       "region": list(e.region) if e.region else None,
                                       "partition": e.partition, "loss": e.loss,
                                       "delay_ms": e.delay_ms, "range": e.range})
        log.info("radio effect %s", e)

    def _on_fault_event(self, sample) -> None:
        ev = self._decode(sample, FaultEvent)
        if ev is None:
            return
        with self._lock:
            if len(self.events) < 10_000:
                self.events.append(to_dict(ev))
            if ev.kind == "impostor" and ev.phase == "end":
                self.unauthorized += _count(ev.args.get("refused"))
                self.spoofed_at_router += _count(ev.args.get("spoof_dropped"))
            if ev.kind == "fuzz" and ev.phase == "end":
                self.fuzz_sent += _count(ev.args.get("sent"))

    # ---------------------------------------------------------------- each tick (main thread)
    def tick(self, world, snap) -> None:
        while self.queue:
            self._execute(world, self.queue.popleft())
        now = time.time()
        if now - self._last_scan >= 0.5:
            self._scan_status(world)
            self._last_scan = now
        if world.sim_t - self._last_series >= SERIES_EVERY - 1e-9:
            self._last_series = world.sim_t
            honest = [k for k, i in enumerate(snap.ids) if i not in self.malicious]
            vel = snap.vel[honest] if honest else np.zeros((0, 2))
            self.honest_series.append((round(world.sim_t, 3), round(order_parameter(vel), 4)))
            h = heading_of(vel)
            self.honest_heading = h
            if h is not None:
                self.heading_series.append((round(world.sim_t, 3), round(h, 4)))
            if self.malicious and self.heading_at_onset is None and h is not None:
                self.heading_at_onset = h
            with world._lock:
                reported = [s.heading for i, s in world.status.items() if i not in self.malicious]
                self.liar_reported = {i: round(s.heading, 4) for i, s in world.status.items()
                                      if i in self.malicious}
            self.reported_heading = circ_mean(reported)

    def _execute(self, world, c: Control) -> None:
        sup = world.supervisor
        self.requests += 1
        for i in c.agents:
            owned = i in sup.procs or i in sup.exits      # agents this world spawned
            if not owned:
                continue        # another supervisor's agent (compose host launchers)
            t = time.time()
            if c.op == "kill":
                ok = sup.signal(i, signal.SIGKILL)
            elif c.op == "stop":
                ok = sup.signal(i, signal.SIGSTOP)
            elif c.op == "cont":
                ok = sup.signal(i, signal.SIGCONT)
            else:
                ok = self._respawn(world, i, c.args)
            if ok:
                self.executed.append({"agent": i, "op": c.op, "t": t,
                                      "sim_t": round(world.sim_t, 3),
                                      **({"byzantine": self.malicious[i]}
                                         if c.op == "respawn" and i in self.malicious else {})})
                log.info("executed %s on agent %d", c.op, i)

    def _respawn(self, world, i: int, args: dict) -> bool:
        sup = world.supervisor
        p = sup.procs.get(i)
        if p is not None and p.poll() is None:
            sup.signal(i, signal.SIGCONT)
            sup.signal(i, signal.SIGKILL)
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                return False
        sup.poll()
        extra = args.get("agent_args", [])
        if not (isinstance(extra, list) and all(isinstance(a, str) and len(a) < 64
                                                for a in extra) and len(extra) < 32):
            world.rejections.add("schema", "respawn agent_args must be a list of strings")
            extra = []
        self.extra_args[i] = list(extra) + ["--rejoin"]     # listen before it speaks
        if "--byzantine" in extra:
            k = extra.index("--byzantine")
            self.malicious[i] = extra[k + 1] if k + 1 < len(extra) else "?"
            if self.malicious_since is None:
                self.malicious_since = world.sim_t
        else:
            self.malicious.pop(i, None)
        sup.spawn(i)
        return True

    def _scan_status(self, world) -> None:
        with world._lock:
            statuses = list(world.status.items())
        for rep, s in statuses:
            for item in s.ext.get("dropped", []) if isinstance(s.ext, dict) else []:
                if isinstance(item, list) and len(item) == 2 and isinstance(item[0], int) \
                        and isinstance(item[1], (int, float)):
                    ts = self.drops.setdefault((rep, item[0]), [])
                    if item[1] not in ts:
                        ts.append(float(item[1]))
        with self._lock:
            cuts = [set(e["agents"]) for e in self.radio_effects if e["partition"] and e["agents"]]
        if cuts:     # neighbour-table links across each partition's boundary, as agents see them
            live = set(world.alive)
            cross = sum(1 for rep, st in statuses if rep in live for j in st.neighbours
                        if any((rep in c) != (j in c) for c in cuts))
            self.cross_links.append((round(world.sim_t, 2), cross))

    # ---------------------------------------------------------------- end
    def end(self, world, summary: dict) -> None:
        self._scan_status(world)
        if self.faults_proc is not None and self.faults_proc.poll() is None:
            self.faults_proc.terminate()
            try:
                self.faults_proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.faults_proc.kill()
                self.faults_proc.wait(timeout=3)
        with world._lock:
            live = list(world.liveliness_events)
            statuses = dict(world.status)
        with self._lock:
            events = list(self.events)
            unauthorized = self.unauthorized
            spoofed_router = self.spoofed_at_router
            fuzz_sent = self.fuzz_sent
        detected = detection(self.executed, live, self.drops)
        for d in detected:          # a rejoin is clean when the others hear it again
            if d["kind"] == "restart":
                d["heard_by_at_end"] = sum(1 for j, st in statuses.items()
                                           if j != d["agent"] and j in world.alive
                                           and d["agent"] in st.neighbours)
        summary["faults"] = {
            "events": events,
            "executed": self.executed,
            "radio_effects": self.radio_effects,
            "detected": detected,
            "requests": self.requests,
            "fuzz_sent": fuzz_sent,
            "partition_cross_links": self.cross_links,
        }
        n_ids = range(world.n)
        honest = [i for i in n_ids if i not in self.malicious and i in world.alive]
        summary["honest_agents"] = honest
        series = self.honest_series
        summary["honest_order_parameter"] = {
            "final": series[-1][1] if series else None,
            "steady_mean": steady_mean(series),
            "series": series,
            "heading_series": self.heading_series,
        }
        if self.malicious:
            shift = None
            if self.heading_at_onset is not None and self.honest_heading is not None:
                shift = round(abs(wrap(self.honest_heading - self.heading_at_onset)), 4)
            summary["byzantine"] = {
                "agents": {str(i): s for i, s in sorted(self.malicious.items())},
                "onset_s": self.malicious_since,
                "honest_heading_at_onset": _r(self.heading_at_onset),
                "honest_heading_final": _r(self.honest_heading),
                "heading_shift_rad": shift,
                "reported_heading_final": _r(self.reported_heading),
                "liars_reported_final": {str(i): h for i, h in self.liar_reported.items()},
            }
        robust = [s.ext.get("robust") for i, s in statuses.items()
                  if i not in self.malicious and isinstance(s.ext, dict)
                  and isinstance(s.ext.get("robust"), dict)]
        if robust:
            degs = [r.get("degree", 0) for r in robust if isinstance(r.get("degree"), int)]
            summary["robustness"] = {
                "consensus": robust[0].get("consensus"), "F": robust[0].get("F"),
                "degree_min": min(degs) if degs else None,
                "degree_mean": round(float(np.mean(degs)), 2) if degs else None,
                "agents_locally_ok": sum(1 for r in robust if r.get("ok")),
                "agents_reporting": len(robust),
            }
        self._rejections(summary, unauthorized, spoofed_router)
        for sub in self.subs:
            try:
                sub.undeclare()
            except Exception:
                pass

    def _rejections(self, summary: dict, unauthorized: int, spoofed_router: int = 0) -> None:
        """Add totals by reason to ``summary['rejected']``: ``malformed`` (every decode
        failure), ``spoofed`` (sender id not the key's, caught by a receiver, plus spoofs the
        router dropped), ``unauthorized`` (refused joins), ``overflow`` (inbox full)."""
        rej = summary.setdefault("rejected", {})
        parts = [rej.get(who, {}) or {} for who in ("world", "agents", "broker")]

        def total(*names):
            return sum(int(d.get(k, 0)) for d in parts for k in names)
        rej["malformed"] = total(*DECODE_FAILS)
        rej["spoofed"] = total("spoofed") + spoofed_router
        rej["spoofed_at_router"] = spoofed_router
        rej["unauthorized"] = total("unauthorized") + unauthorized
        rej["overflow"] = total("overflow")
        rej["total"] = rej["malformed"] + rej["spoofed"] + rej["unauthorized"] + rej["overflow"]


def _count(x) -> int:
    """A count from a (never trusted) fault event: a small non-negative int, else 0."""
    return x if isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 10**9 else 0


def _r(x):
    return None if x is None else round(x, 4)


def install(world, plan: str | None = None) -> ChaosControl:
    return ChaosControl(world, plan)
