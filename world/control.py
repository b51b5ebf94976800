"""The world's side of chaos: control requests in, faults executed, detection measured.

Why: a fault must be injected by the one who owns the thing that fails. The world is the
supervisor of the agents it spawned, so it executes ``control/supervisor`` requests (kill =
SIGKILL, stop = SIGSTOP, cont = SIGCONT, respawn = kill and start again with the same id,
optionally with extra agent flags such as ``--byzantine fixed``) for agents it owns;
``control/radio`` requests are applied by the radio broker process (world/broker/process.py) as
time-windowed RadioEffects, with the same parser (``radio_effect``), and recorded here for
the summary. It never trusts a request: each is decoded and checked.

Signals and spawns run on the main thread (PR_SET_PDEATHSIG is per thread): requests arrive
through the world's bus facade and are executed in the next control tick, by the same
supervisor protocol the compose host launchers use (mesh/procs.py). The world then measures
what the swarm noticed: liveliness DELETE after a kill/stop (``latency_s``) and the last
neighbour that dropped the agent from its table (``neighbour_latency_s``, from the agents'
Status reports), and computes the mission figures over honest agents only.
"""

from __future__ import annotations

import collections
import logging
import math
import subprocess
import sys

import numpy as np

from mesh.codec import CodecError, to_dict
from mesh.messages import Control, FaultEvent
from mesh.procs import supervisor_requests
from mesh.geometry import circular_mean, wrap
from mesh.metrics import heading_of, order_parameter, steady_mean
from world.plugin import EndView, Plugin, TickView
from world.radio import RadioEffect

log = logging.getLogger("world.control")
SERIES_EVERY = 0.5          # s, honest order series sampling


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


class ChaosControl(Plugin):
    """Subscribes to control requests, executes them each tick, starts the faults process for
    ``--chaos PLAN``, and writes its figures to the summary."""

    name = "chaos"

    def __init__(self, plan: str | None = None):
        self.plan = plan
        self.ctx = None
        self.queue: collections.deque = collections.deque(maxlen=10_000)
        self.events: list[dict] = []             # FaultEvents heard on faults/event
        self.executed: list[dict] = []           # what this supervisor did: {agent, op, t}
        self.requests = 0
        self.radio_effects: list[dict] = []
        self.malicious: dict[int, str] = {}      # id -> strategy (from respawn requests)
        self.malicious_since: float | None = None
        self.drops: dict[tuple[int, int], list[float]] = {}
        self.cross_links: list[tuple[float, int]] = []   # (t, links across partition cuts)
        self.unauthorized = 0                    # joins refused (reported by the prober)
        self.spoofed_at_router = 0               # spoofs the router dropped (by the prober)
        self.fuzz_sent = 0                       # malformed messages the floods sent
        self.honest_series: list[tuple[float, float]] = []
        # per series sample: how close the nearest honest drone came to a frozen (hung) one
        # since the last sample (checked every tick: the closest pass falls between samples)
        self.near_frozen: list[tuple[float, float | None]] = []
        self._near_min: float | None = None
        self._still: set[int] = set()   # hung drones released but not yet under way again
        self.heading_series: list[tuple[float, float]] = []   # honest circular-mean heading
        self.heading_at_onset: float | None = None
        self.honest_heading: float | None = None
        self.reported_heading: float | None = None
        self.liar_reported: dict[int, float] = {}
        self._last_series = -1e9
        self._last_scan = 0.0
        self.faults_proc: subprocess.Popen | None = None

    def start(self, ctx) -> None:
        self.ctx = ctx
        keys = ctx.info.keys
        ctx.bus.subscribe(keys.control("supervisor"), Control, self._on_supervisor)
        ctx.bus.subscribe(keys.control("radio"), Control, self._on_radio)
        ctx.bus.subscribe(keys.fault_event, FaultEvent, self._on_fault_event)
        if self.plan:
            self.faults_proc = ctx.spawn("faults", [
                ctx.info.cfg.python or sys.executable, "-m", "faults", "--plan", self.plan,
                "--run", keys.run, *ctx.child_link("faults")])

    # ---------------------------------------------------------------- bus (main thread)
    def _on_supervisor(self, c: Control, key: str) -> None:
        try:
            acts = supervisor_requests(c, range(self.ctx.info.n))
        except CodecError as err:
            self.ctx.rejections.reject(err, key)
            return
        self.requests += 1
        self.queue.extend(acts)

    def _on_radio(self, c: Control, key: str) -> None:
        if c.op != "radio":
            self.ctx.rejections.add("range", f"radio op {c.op!r}", key)
            return
        try:
            e = radio_effect(c, self._sim_t)
        except CodecError as err:
            self.ctx.rejections.reject(err, key)
            return
        # the broker process applies the same request itself (it hears control/radio too);
        # here it is kept for the summary and the partition checks
        self.radio_effects.append(e.as_dict())
        log.info("radio effect %s", e)

    def _on_fault_event(self, ev: FaultEvent, key: str) -> None:
        if len(self.events) < 10_000:
            self.events.append(to_dict(ev))
        if ev.kind == "impostor" and ev.phase == "end":
            self.unauthorized += _count(ev.args.get("refused"))
            self.spoofed_at_router += _count(ev.args.get("spoof_dropped"))
        if ev.kind == "fuzz" and ev.phase == "end":
            self.fuzz_sent += _count(ev.args.get("sent"))

    _sim_t = 0.0

    # ---------------------------------------------------------------- each tick
    def on_tick(self, tick: TickView) -> None:
        self._sim_t = tick.sim_t
        while self.queue:
            self._execute(tick, *self.queue.popleft())
        now = self.ctx.wall()
        if now - self._last_scan >= 0.5:
            self._scan_status(tick)
            self._last_scan = now
        snap = tick.snap
        sample = tick.sim_t - self._last_series >= SERIES_EVERY - 1e-9
        watch = bool(self.ctx.agents.stopped or self._still)
        if not (sample or watch):
            return
        honest = [k for k, i in enumerate(snap.ids) if i not in self.malicious]
        if watch:
            d = self._near_frozen(snap, honest)
            if d is not None and (self._near_min is None or d < self._near_min):
                self._near_min = d
        if sample:
            self._last_series = tick.sim_t
            vel = snap.vel[honest] if honest else np.zeros((0, 2))
            self.honest_series.append((round(tick.sim_t, 3), round(order_parameter(vel), 4)))
            self.near_frozen.append((round(tick.sim_t, 3), self._near_min))
            self._near_min = None
            h = heading_of(vel)
            self.honest_heading = h
            if h is not None:
                self.heading_series.append((round(tick.sim_t, 3), round(h, 4)))
            if self.malicious and self.heading_at_onset is None and h is not None:
                self.heading_at_onset = h
            reported = [s.heading for i, s in tick.statuses.items() if i not in self.malicious]
            self.liar_reported = {i: round(s.heading, 4) for i, s in tick.statuses.items()
                                  if i in self.malicious}
            self.reported_heading = circular_mean(reported)

    def _near_frozen(self, snap, honest: list[int]) -> float | None:
        """Distance (m, centres) from the nearest honest moving drone to a frozen one. A hung
        drone stays an obstacle after its SIGCONT until it is under way again (half the
        movers' median speed): its process needs ~0.5 s to catch up and command it, and a
        flockmate that came up behind it swerved round it then (measured: 0.84 m at 9.1 s, the
        process resumed at 9.0 s, the drone moving again at 9.5 s)."""
        stopped = self.ctx.agents.stopped
        self._still |= set(stopped)
        held = [k for k, i in enumerate(snap.ids) if i in self._still]
        movers = [k for k in honest if snap.ids[k] not in self._still]
        if movers and self._still - set(stopped):
            speed = np.hypot(snap.vel[:, 0], snap.vel[:, 1])
            under_way = 0.5 * float(np.median(speed[movers]))
            for k in held:
                if snap.ids[k] not in stopped and speed[k] >= under_way:
                    self._still.discard(snap.ids[k])
            held = [k for k in held if snap.ids[k] in self._still]
        self._still &= set(snap.ids)            # a drone that left the arena is no obstacle
        if not held or not movers:
            return None
        d = snap.pos[movers][:, None, :] - snap.pos[held][None, :, :]
        return round(float(np.hypot(d[..., 0], d[..., 1]).min()), 3)

    def _execute(self, tick: TickView, op: str, i: int, extra: list[str]) -> None:
        agents = self.ctx.agents
        if i not in agents.procs and i not in agents.exits:
            return          # another supervisor's agent (compose host launchers)
        t = self.ctx.wall()
        if not agents.execute(op, i, extra):
            return
        if op == "respawn":
            if "--byzantine" in extra:
                k = extra.index("--byzantine")
                self.malicious[i] = extra[k + 1] if k + 1 < len(extra) else "?"
                if self.malicious_since is None:
                    self.malicious_since = tick.sim_t
            else:
                self.malicious.pop(i, None)
        liar = {}
        if op == "respawn" and i in self.malicious:
            liar["byzantine"] = self.malicious[i]
            if "--byzantine-bid" in extra[:-1]:
                liar["bid"] = extra[extra.index("--byzantine-bid") + 1]
        self.executed.append({"agent": i, "op": op, "t": t, "sim_t": round(tick.sim_t, 3),
                              **liar})
        log.info("executed %s on agent %d", op, i)

    def _scan_status(self, tick) -> None:
        for rep, s in tick.statuses.items():
            for item in s.ext.get("dropped", []) if isinstance(s.ext, dict) else []:
                if isinstance(item, list) and len(item) == 2 and isinstance(item[0], int) \
                        and isinstance(item[1], (int, float)):
                    ts = self.drops.setdefault((rep, item[0]), [])
                    if item[1] not in ts:
                        ts.append(float(item[1]))
        cuts = [set(e["agents"]) for e in self.radio_effects if e["partition"] and e["agents"]]
        if cuts:     # neighbour-table links across each partition's boundary, as agents see them
            cross = sum(1 for rep, st in tick.statuses.items() if rep in tick.alive
                        for j in st.neighbours if any((rep in c) != (j in c) for c in cuts))
            self.cross_links.append((round(tick.sim_t, 2), cross))

    # ---------------------------------------------------------------- end
    def _adversaries(self) -> list[dict]:
        """The agents respawned as liars, with their strategy (and an allocation liar's
        bid), from the respawn requests this supervisor executed."""
        out = []
        for ex in self.executed:
            if ex["op"] == "respawn" and "byzantine" in ex:
                d = {"agent": ex["agent"], "strategy": ex["byzantine"], "sim_t": ex["sim_t"]}
                if ex.get("bid"):
                    d["bid"] = ex["bid"]
                out.append(d)
        return out

    def rejected(self) -> dict:
        return {"router": {"unauthorized": self.unauthorized, "spoofed": self.spoofed_at_router}}

    def summary(self, end: EndView) -> dict:
        self._scan_status(end)
        if self.faults_proc is not None and self.faults_proc.poll() is None:
            self.faults_proc.terminate()
            try:
                self.faults_proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.faults_proc.kill()
                self.faults_proc.wait(timeout=3)
        statuses = end.statuses
        detected = detection(self.executed, list(end.liveliness), self.drops)
        for d in detected:          # a rejoin is clean when the others hear it again
            if d["kind"] == "restart":
                d["heard_by_at_end"] = sum(1 for j, st in statuses.items()
                                           if j != d["agent"] and j in end.alive
                                           and d["agent"] in st.neighbours)
        out = {"faults": {"events": self.events, "executed": self.executed,
                          "radio_effects": self.radio_effects, "detected": detected,
                          "requests": self.requests, "fuzz_sent": self.fuzz_sent,
                          "partition_cross_links": self.cross_links,
                          "adversaries": self._adversaries(),
                          "crashed": sorted({ex["agent"] for ex in self.executed
                                             if ex["op"] == "kill"})}}
        out["honest_agents"] = [i for i in range(self.ctx.info.n)
                                if i not in self.malicious and i in end.alive]
        series = self.honest_series
        out["honest_order_parameter"] = {"final": series[-1][1] if series else None,
                                         "steady_mean": steady_mean(series), "series": series,
                                         "heading_series": self.heading_series,
                                         "near_frozen_m": self.near_frozen}
        if self.malicious:
            shift = None
            if self.heading_at_onset is not None and self.honest_heading is not None:
                shift = round(abs(wrap(self.honest_heading - self.heading_at_onset)), 4)
            out["byzantine"] = {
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
            out["robustness"] = {
                "consensus": robust[0].get("consensus"), "F": robust[0].get("F"),
                "degree_min": min(degs) if degs else None,
                "degree_mean": round(float(np.mean(degs)), 2) if degs else None,
                "agents_locally_ok": sum(1 for r in robust if r.get("ok")),
                "agents_reporting": len(robust),
            }
        return out

    def stop(self) -> None:
        if self.faults_proc is not None and self.faults_proc.poll() is None:
            self.faults_proc.kill()
            self.faults_proc.wait(timeout=3)


def _count(x) -> int:
    """A count from a (never trusted) fault event: a small non-negative int, else 0."""
    return x if isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 10**9 else 0


def _r(x):
    return None if x is None else round(x, 4)
