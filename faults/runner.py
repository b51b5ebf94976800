"""The chaos process shell: Zenoh session, the run's clock, and the plan's execution.

It never touches another process directly: crashes, hangs and restarts are requests to the
supervisors on ``control/supervisor`` (whoever owns the agent acts), radio faults are requests
to the world's radio model on ``control/radio``, and each injected fault is announced as a
FaultEvent on ``faults/event`` (recorded). Run time is the world's simulated clock, read from
its 1 Hz telemetry and extrapolated in between with the reported real-time factor.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import zenoh

from faults.fuzz import OVERSIZE_EVERY, breaks, corpus
from faults.plan import Fault, Plan, Step, pick_victims, schedule
from mesh.codec import CodecError, decode, encode
from mesh.keys import Keys
from mesh.messages import Control, FaultEvent, Heartbeat, Status, Telemetry
from mesh.rng import stream
from mesh.transport import Credentials, Transport, undeclare_quietly

log = logging.getLogger("faults")
AGENT_INPUTS = ("radio_rx", "obs", "mission")
SPOOF_SEQ = 2**50          # Status seq marking an impostor probe (real ones count from 1)
OPS = {"crash": "kill", "hang": "stop", "restart": "respawn", "byzantine": "respawn"}


class RunClock:
    """Run seconds from telemetry: last sim_t plus wall time since, scaled by the RTF."""

    def __init__(self):
        self.sim_t: float | None = None
        self.wall: float = 0.0
        self.rtf: float = 1.0

    def update(self, tel: Telemetry, now: float) -> None:
        self.sim_t, self.wall = tel.sim_t, now
        self.rtf = min(2.0, max(0.1, tel.rtf)) if tel.rtf > 0 else 1.0

    def now(self, wall: float) -> float | None:
        if self.sim_t is None:
            return None
        return self.sim_t + (wall - self.wall) * self.rtf


class FaultsRunner:
    def __init__(self, plan: Plan, transport: Transport, run: str,
                 cred_dir: str | None = None):
        self.plan = plan
        self.transport = transport
        self.keys = Keys(run)
        self.clock = RunClock()
        self.alive: set[int] = set()
        self.headings: dict[int, float] = {}
        self.seen_ids: set[int] = set()
        self.used: set[int] = set()
        self.seq = 0
        self.done = threading.Event()
        self.stop_event = threading.Event()
        self.log: list[dict] = []          # what was injected (also printed at the end)
        self._lock = threading.Lock()
        self._pub_lock = threading.Lock()
        self.cred_dir = cred_dir            # the run's credentials (impostor probes)
        self.spoof_heard: set[int] = set()  # seq marks of spoof probes that got through
        self._pubs: dict[str, zenoh.Publisher] = {}
        self.threads: list[threading.Thread] = []   # fuzz floods still running

    # ---------------------------------------------------------------- callbacks
    def _on_tel(self, sample) -> None:
        try:
            tel = decode(sample.payload.to_bytes(), expect=Telemetry)
        except CodecError:
            return
        with self._lock:
            self.clock.update(tel, time.time())

    def _on_alive(self, sample) -> None:
        i = self.keys.agent_id_from(str(sample.key_expr))
        if i is None:
            return
        with self._lock:
            self.seen_ids.add(i)
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(i)
            else:
                self.alive.discard(i)

    def _on_status(self, sample) -> None:
        try:
            s = decode(sample.payload.to_bytes(), expect=Status)
        except CodecError:
            return
        with self._lock:
            self.headings[s.id] = s.heading
            if s.seq >= SPOOF_SEQ:
                self.spoof_heard.add(s.seq)

    def _on_summary(self, sample) -> None:
        self.done.set()

    # ---------------------------------------------------------------- publishing
    def _put(self, key: str, data: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            with self._pub_lock:          # the fuzz thread and the plan thread both publish
                pub = self._pubs.get(key)
                if pub is None:
                    pub = self._pubs[key] = self.session.declare_publisher(
                        key, congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(data)

    def _next_seq(self) -> int:
        with self._pub_lock:
            self.seq += 1
            return self.seq

    def control(self, op: str, agents: list[int], args: dict | None = None) -> None:
        target = "radio" if op == "radio" else "supervisor"
        self._put(self.keys.control(target), encode(Control(
            seq=self._next_seq(), t=time.time(), op=op, agents=list(agents), args=args or {},
            origin="faults")))

    def event(self, kind: str, agents: list[int], args: dict, phase: str = "start") -> None:
        self._put(self.keys.fault_event, encode(FaultEvent(
            seq=self._next_seq(), t=time.time(), kind=kind, agents=list(agents), args=args,
            phase=phase)))
        self.log.append({"kind": kind, "agents": list(agents), "phase": phase,
                         "run_t": round(self.clock.now(time.time()) or 0.0, 3), **{
                             k: v for k, v in args.items() if k in ("strategy", "sent", "refused")}})
        log.warning("fault %s %s %s %s", kind, phase, agents, args)

    # ---------------------------------------------------------------- main
    def run(self, wait_s: float = 120.0) -> int:
        self.session = self.transport.open(retry_s=30.0)
        k = self.keys
        subs = [self.session.declare_subscriber(k.telemetry, self._on_tel),
                self.session.declare_subscriber(k.status("*"), self._on_status),
                self.session.declare_subscriber(k.summary, self._on_summary),
                self.session.liveliness().declare_subscriber(k.alive("*"), self._on_alive,
                                                             history=True)]
        try:
            deadline = time.time() + wait_s
            while self.clock.now(time.time()) is None:
                if time.time() > deadline or self.stop_event.is_set():
                    log.error("no telemetry from run %s after %.0f s", k.run, wait_s)
                    return 2
                time.sleep(0.05)
            pending: list[tuple[float, object]] = [(s.t, s) for s in schedule(self.plan)]
            step_no = 0
            while pending and not self.stop_event.is_set() and not self.done.is_set():
                pending.sort(key=lambda x: x[0])
                now = self.clock.now(time.time())
                while pending and pending[0][0] <= now:
                    _, item = pending.pop(0)
                    if isinstance(item, Step):
                        step_no += 1
                        pending += self._fire(item, step_no, now)
                    else:
                        pending += item() or []
                self.stop_event.wait(0.02)
            for th in self.threads:       # a flood ends by itself, on stop or at the summary
                while th.is_alive():
                    th.join(0.1)
            log.warning("plan done: %d injections", len(self.log))
            self.done.wait(timeout=1.0)
            return 0
        finally:
            undeclare_quietly(subs)
            self.session.close()

    def _fire(self, step: Step, step_no: int, now: float) -> list:
        f: Fault = self.plan.faults[step.fault]
        with self._lock:
            alive = sorted(self.alive)
        if step.agents is not None:
            victims = list(step.agents)
        elif f.kind in ("crash", "hang", "restart", "byzantine", "radio") and step.pick:
            victims = pick_victims(self.plan.seed, step_no, alive, self.used, step.pick)
        else:
            victims = []
        if f.kind in OPS:         # one fault per victim: a plan's faults stay distinguishable
            self.used.update(victims)
        later = []
        if f.kind in OPS:
            if not victims:
                log.warning("fault %s at %.1f: no live victim left", f.kind, now)
                return []
            args = {}
            if f.kind == "restart":
                args = {"agent_args": list(f.agent_args)}
            elif f.kind == "byzantine":
                extra = ["--byzantine", f.strategy, *f.agent_args]
                if f.bid is not None:
                    extra += ["--byzantine-bid", f.bid]
                value = f.value
                if f.strategy == "collude" and value is None:
                    value = self._collude_target(victims)
                if value is not None:
                    extra += ["--byzantine-value", f"{value:.6f}"]
                args = {"agent_args": extra}
            self.control(OPS[f.kind], victims, args)
            self.event(f.kind, victims, {"strategy": f.strategy,
                                         **({"bid": f.bid} if f.bid is not None else {}), **args}
                       if f.kind == "byzantine" else args)
            if f.kind == "hang" and f.duration > 0:
                def resume(v=victims):
                    self.control("cont", v)
                    self.event("hang", v, {}, phase="end")
                later.append((now + f.duration, resume))
        elif f.kind == "radio":
            partition = f.partition if f.partition is not None else \
                (f.loss == 0 and f.delay_ms == 0 and f.range == 1.0)
            args = {"start": now, "end": now + f.duration, "partition": partition,
                    "loss": f.loss, "delay_ms": f.delay_ms, "range": f.range}
            if f.region is not None:
                args["region"] = [float(x) for x in f.region]
            self.control("radio", victims, args)
            self.event("radio", victims, args)
            later.append((now + f.duration,
                          lambda v=victims, a=args: self.event("radio", v, a, phase="end")))
        elif f.kind == "fuzz":
            self.event("fuzz", [], {"messages": f.messages, "rate": f.rate,
                                    "targets": list(f.targets)})
            th = threading.Thread(target=self._fuzz, args=(f, step_no), daemon=True,
                                  name="fuzz")
            th.start()
            self.threads.append(th)
        elif f.kind == "impostor":       # takes ~2 s: off the schedule's thread
            th = threading.Thread(target=self._impostor, daemon=True, name="impostor")
            th.start()
            self.threads.append(th)
        return later

    def _collude_target(self, victims: list[int]) -> float:
        """The heading colluders push: opposite-ish to what the others report now."""
        with self._lock:
            hs = [h for i, h in self.headings.items() if i not in victims]
        if not hs:
            return float(stream(self.plan.seed, "faults", "collude").uniform(-math.pi, math.pi))
        mean = math.atan2(sum(math.sin(h) for h in hs), sum(math.cos(h) for h in hs))
        return math.atan2(math.sin(mean + 2.2), math.cos(mean + 2.2))

    # ---------------------------------------------------------------- fuzz
    def _fuzz(self, f: Fault, step_no: int) -> None:
        rng = stream(self.plan.seed, "faults", "fuzz", step_no)
        with self._lock:
            n = max(self.seen_ids) + 1 if self.seen_ids else 1
            alive = set(self.alive)
        pool = corpus(f.targets, n, rng)
        key_of = {"radio_rx": self.keys.radio_rx, "obs": self.keys.obs,
                  "mission": self.keys.mission, "radio_tx": self.keys.radio_tx,
                  "cmd": self.keys.cmd, "status": self.keys.status}
        # an agent's inputs only while it lives (nobody would hear, or count, the rest); the
        # world hears its inputs for every id
        slots = sorted(s for s in pool if s[0] not in AGENT_INPUTS or s[1] in alive)
        keys = {s: key_of[s[0]](s[1]) for s in slots}
        sent: dict[str, int] = {}
        cats: dict[str, int] = {}
        t0 = time.monotonic()
        for m in range(f.messages):
            if self.stop_event.is_set() or self.done.is_set():
                break
            slot = slots[int(rng.integers(len(slots)))]
            if m % OVERSIZE_EVERY == OVERSIZE_EVERY - 1:
                cat, data = "oversize", breaks(slot[0], slot[1], n, "oversize", rng)
            else:
                cat, data = pool[slot][int(rng.integers(len(pool[slot])))]
            self._put(keys[slot], data)
            sent[slot[0]] = sent.get(slot[0], 0) + 1
            cats[cat] = cats.get(cat, 0) + 1
            if m % 500 == 499:
                delay = t0 + (m + 1) / f.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        total = sum(sent.values())
        self.event("fuzz", [], {"sent": total, "by_target": sent, "by_category": cats,
                                "agents": sorted(alive),
                                "seconds": round(time.monotonic() - t0, 3)}, phase="end")

    # ---------------------------------------------------------------- impostors
    def _impostor(self) -> None:
        """Probe the door: join without credentials, with a wrong password and as an unknown
        user (each must be refused: ``refused``); then, holding a real agent's credentials
        (a compromised agent, if the run's credentials directory is at hand), speak as
        another agent and read ground truth. The router has no counter to ask, so this
        probe counts what it saw: a spoof the faults session did not hear is ``dropped``."""
        ep = self.transport.connect
        tries = [None, Credentials("agent-0", "wrong-password"),
                 Credentials("mallory", "guess")]
        refused, accepted = 0, 0
        for cred in tries:
            t = Transport(mode="client", connect=list(ep), credentials=cred)
            try:
                s = t.open(retry_s=0.0)
            except ConnectionError:
                refused += 1
                continue
            accepted += 1
            try:
                s.put(self.keys.radio_tx(0), encode(Heartbeat(
                    id=0, seq=2**40, t=time.time(), x=0.0, y=0.0, vx=0.0, vy=0.0, heading=3.0)))
                time.sleep(0.1)
            finally:
                s.close()
        args = {"attempts": len(tries), "refused": refused, "accepted": accepted}
        args.update(self._spoof_probe())
        self.event("impostor", [], args, phase="start")
        self.event("impostor", [], args, phase="end")

    def _spoof_probe(self) -> dict:
        """As agent ``me`` (its real credentials): put a Status as agent ``other`` on
        other's key, and subscribe to ground truth. Returns counts (empty without creds)."""
        import os
        with self._lock:
            alive = sorted(self.alive)
        if not self.cred_dir or len(alive) < 2:
            return {}
        me, other = alive[0], alive[1]
        path = os.path.join(self.cred_dir, f"agent-{me}.cred")
        if not os.path.exists(path):
            return {}
        t = Transport(mode="client", connect=list(self.transport.connect),
                      credentials=Credentials.load(path))
        try:
            s = t.open(retry_s=2.0)
        except ConnectionError:
            return {"spoof_attempts": 0, "spoof_error": "agent credentials refused"}
        truth = []
        mark = SPOOF_SEQ + self._next_seq()
        try:
            sub = s.declare_subscriber(self.keys.truth, lambda smp: truth.append(1))
            for _ in range(5):
                s.put(self.keys.status(other), encode(Status(
                    id=other, seq=mark, t=time.time(), neighbours=[], rejected={}, lat_ms=[],
                    heading=3.0)))
                time.sleep(0.1)
            time.sleep(0.5)
            sub.undeclare()
        finally:
            s.close()
        with self._lock:
            heard = mark in self.spoof_heard
        return {"spoof_as": [me, other], "spoof_attempts": 1,
                "spoof_dropped": 0 if heard else 1, "truth_heard": len(truth)}
