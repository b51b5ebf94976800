"""``metrics FILE``: re-score a run from its recording alone, stage by stage, and check it
against the live summary the world wrote for the same run.

Every figure is recomputed from what crossed the bus, with the code the world scores with
(``mesh.metrics``, ``mesh.coverage``, ``mesh.tasks``, ``mesh.mapping``):

- flock: order parameter, radio degree and connectivity from ``world/truth``; radio sends
  from ``radio/tx`` and deliveries from the broker's ``radio/log``, both cut at the broker's
  ``routed_upto``; pymunk contacts from truth; agents alive from liveliness.
- consensus (inside a mission): the order parameter over the flock phase.
- coverage: the truth coverage grid swept with every recorded truth tick.
- allocation: service judged from truth against the task layout (``world/arena``), the CBBA
  claims and winner vectors from the broadcasts the world's radio tap read (the summary's
  ``radio_tap`` says which), costs against the optimum.
- mapping: the maps in the Status reports the world scored (the summary's ``status_seq``),
  bytes from the same broadcasts.
- avoidance: goal arrivals from truth; the judge's minimum separation is bounded from the
  truth ticks.
- faults: the fault events, fuzz counts and control requests, the honest agents' order and
  heading (who lied, and from when, from the world's account of what it executed), the
  robustness the agents reported.

``compare`` puts each next to the summary's value. The rule: a key matches, or the output
says which recorded messages it depends on are missing (the same sequence accounting the
recorder keeps, ``recorder/census.py``). Keys that depend on the world's own clock at the
instant a packet reached it match within a stated tolerance; keys no recorded message
determines are listed as not re-derived, with the reason.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from mesh.codec import CodecError
from mesh.coverage import TruthCoverage
from mesh.geometry import wrap
from mesh.mapping import mapping_summary, truth_labels
from mesh.metrics import (Arrivals, components, consensus_summary, heading_of, mean_degree,
                          order_parameter, steady_mean)
from mesh.params import (AllocateParams, ConsensusScoreParams, CoverageParams, MapScoreParams,
                         TaskParams, optimum_capacity)
from mesh.tasks import (BroadcastTally, TaskBoard, able_from, allocation_summary, hop_diameter,
                        with_kinds)
from recorder.census import Census, needs_fields
from recorder.legacy import run_config
from recorder.logfile import Log
from recorder.scene import class_bodies
from recorder.wire import FAULTS_STREAM, from_json, to_wire

SERIES_EVERY = 0.5      # s of sim time between order-parameter samples (as the world samples)
TOL_ABS = 1.5e-3        # "same within rounding": the summary rounds to 3-4 decimals
SUPERVISOR_OPS = ("kill", "stop", "cont", "respawn")
# keys timed by the world's run clock at the instant its radio tap read a packet: no message
# carries that instant, the recording places it between the truth ticks around the packet
CLOCK_KEYS = {"allocation.converged_s": 0.11, "allocation.rounds": 2}
NOT_DERIVED = {
    "avoidance.min_separation": "judged with fcl after every 100 Hz physics step; the "
                                "recording's truth is the 20 Hz control tick: the closest "
                                "approach at those ticks bounds it from above",
    "avoidance.collisions, collision_rate, collisions.judge_*":
        "the same 100 Hz judge (the recorded pymunk contacts are compared)",
    "avoidance.decision_ms": "the agents' own timing reports, not a figure of the run",
    "faults.detected": "timed against the world's own signal times and liveliness callbacks",
    "byzantine.reported_heading_final, liars_reported_final":
        "the reports the world held at its last sample tick, which no message marks",
    "radio.late, dropped_*, latency_ms, agents_rx, rejected":
        "counted inside the broker, the agents and the world (their accounts are recorded "
        "on radio/stats and in Status, not re-derived)",
}


@dataclass
class Loaded:
    """What one pass over a recording gives the stages."""
    census: Census = field(default_factory=Census)
    arena: dict | None = None                   # the last world/arena before the summary
    truth: list = field(default_factory=list)   # (log ns, fields)
    tx: list = field(default_factory=list)      # (log ns, id, seq, JSON bytes)
    log_src: list = field(default_factory=list)     # per radio/log message: src, sseq
    log_sseq: list = field(default_factory=list)
    log_dst: list = field(default_factory=list)
    log_ns: list = field(default_factory=list)      # its log time
    radio_final: dict | None = None             # the broker's final counters
    status: dict = field(default_factory=dict)  # agent -> {seq: JSON bytes}
    alive: dict = field(default_factory=dict)
    alive_at_summary: dict | None = None
    alive_events: int = 0
    alive_events_at_summary: int | None = None
    controls: list = field(default_factory=list)    # (log ns, fields) control/supervisor
    faults: list = field(default_factory=list)      # fault events before the summary
    summary: dict | None = None
    problem: str | None = None
    account: dict | None = None                 # the recorder's own final account


def load(path: str) -> Loaded:
    log = Log(path)
    r = Loaded()
    for e in log.messages():
        t = e.topic
        d = None
        if needs_fields(t) or t == "/world/truth":
            try:
                d = json.loads(e.data)
            except ValueError:
                d = None
        r.census.add(t, e.log_time, len(e.data), d if needs_fields(t) else None, e.sequence)
        if d is None:
            continue
        before = r.summary is None
        if t == "/radio/tx" and before:
            r.tx.append((e.log_time, d.get("id"), d.get("seq"), e.data))
        elif t == "/radio/log":
            r.log_src.append(d.get("src") or [])
            r.log_sseq.append(d.get("sseq") or [])
            r.log_dst.append(d.get("dst") or [])
            r.log_ns.append(e.log_time)
        elif t == "/world/truth" and before:
            r.truth.append((e.log_time, d))
        elif t == "/radio/stats" and d.get("final") == 1:
            r.radio_final = d.get("counters") or {}
        elif t == "/agent/status":
            if isinstance(d.get("id"), int) and isinstance(d.get("seq"), int):
                r.status.setdefault(d["id"], {})[d["seq"]] = e.data
        elif t == "/alive":
            if isinstance(d.get("agent"), int):
                r.alive[d["agent"]] = d["event"] == "up"
                r.alive_events += 1
        elif t == "/control/supervisor" and before:
            r.controls.append((e.log_time, d))
        elif t == "/faults/event" and before:
            r.faults.append(d)
        elif t == "/world/arena" and before:
            r.arena = d
        elif t == "/world/summary" and before:
            r.summary = d.get("data") or {}
            r.alive_at_summary = dict(r.alive)
            r.alive_events_at_summary = r.alive_events
    r.census.close()
    rec = log.metadata.get("recording")
    if rec:
        r.account = {k: _json(rec.get(k)) for k in ("gaps", "lost", "streams")}
    if log.problem or not log.complete:
        r.problem = log.status_line()
    return r


# ------------------------------------------------------------------ the stages
@dataclass
class Snap:
    """One truth tick as the world's hooks see it (ids, positions, velocities, KD-tree)."""
    sim_t: float
    log_ns: int
    ids: list
    pos: np.ndarray
    vel: np.ndarray
    tree: cKDTree | None


def snaps(r: Loaded) -> list[Snap]:
    out = []
    for ns, d in r.truth:
        ids = d.get("ids") or []
        pos = np.column_stack([d["x"], d["y"]]) if ids else np.zeros((0, 2))
        vel = np.column_stack([d["vx"], d["vy"]]) if ids else np.zeros((0, 2))
        out.append(Snap(d["sim_t"], ns, list(ids), pos, vel, cKDTree(pos) if ids else None))
    return out


class Ctx:
    """Everything the stages share: the run's config and layout, its ticks, its notes.

    The config is the one the run used (ArenaInfo's typed config, ``mesh.runconfig``; a
    protocol 2 recording's through recorder/legacy.py): every parameter a stage scores with
    is read from it, none is supplied here. Without it (no world/arena recorded, or one
    that does not parse) nothing is re-scored."""

    def __init__(self, r: Loaded):
        self.r = r
        self.summary = r.summary or {}
        self.notes: list[str] = []
        self.deps: dict[str, set] = {}          # metric key prefix -> streams it needs
        self.rules: dict[str, tuple] = {}       # metric key -> (rule, tolerance)
        self.arena = a = r.arena
        self.config = None
        if a is not None:
            try:
                self.config = run_config(a["config"])
            except (CodecError, KeyError) as e:
                self.notes.append(f"world/arena's config does not parse ({e}): nothing "
                                  f"re-scored")
        cfg = self.config
        if cfg is None:
            return
        self.n = cfg.run.agents
        self.rate = cfg.run.rate
        self.hz = cfg.physics.hz
        self.sc = cfg.scenario
        self.range = a["radio_range"]
        self.roster = cfg.roster
        self.snaps = snaps(r)
        # a summary that says how long the run was is the end; else the last truth tick
        self.end = self.summary["duration_s"] if "duration_s" in self.summary else \
            (self.snaps[-1].sim_t if self.snaps else 0.0)

    def needs(self, prefix: str, *streams: str) -> None:
        self.deps.setdefault(prefix, set()).update(streams)

    def status_at_end(self) -> dict[int, dict]:
        """Each agent's Status the world held at the end (the summary's ``status_seq``)."""
        r = self.r
        want = self.summary.get("status_seq")
        out = {}
        if isinstance(want, dict):
            for k, q in want.items():
                raw = r.status.get(int(k), {}).get(q)
                if raw is not None:
                    out[int(k)] = from_json(raw)
            return out
        self.notes.append("the summary has no status_seq: the last recorded Status of each "
                          "agent stands for the one the world scored")
        for i, by_seq in r.status.items():
            out[i] = from_json(by_seq[max(by_seq)])
        return out

    def sim_at(self, ns: int) -> float:
        """The world's run clock (physics steps) when a message reached the router at
        receive time ``ns``, placed after the truth tick before it."""
        k = self._tick_index(ns)
        if k < 0:
            return self.snaps[0].sim_t if self.snaps else 0.0
        s = self.snaps[k]
        step = math.floor((ns - s.log_ns) / 1e9 * self.hz) / self.hz
        nxt = self.snaps[k + 1].sim_t if k + 1 < len(self.snaps) else math.inf
        return round(min(s.sim_t + step, nxt - 1.0 / self.hz), 3)

    def _tick_index(self, ns: int) -> int:
        if not hasattr(self, "_ticks_ns"):
            self._ticks_ns = np.array([s.log_ns for s in self.snaps], dtype=np.int64)
        return int(np.searchsorted(self._ticks_ns, ns, side="right")) - 1


def flock(c: Ctx) -> dict:
    r, s = c.r, c.summary
    series, degrees, comps = [], [], []
    last = -1e9
    hits_aa = hits_ao = 0
    for k, sn in enumerate(c.snaps):
        if c.range is not None:
            degrees.append(mean_degree(sn.pos, c.range, sn.tree))
        if sn.sim_t - last >= SERIES_EVERY - 1e-9:
            series.append((round(sn.sim_t, 3), round(order_parameter(sn.vel), 4)))
            if c.range is not None:
                comps.append(components(sn.pos, c.range, sn.tree))
            last = sn.sim_t
        hits_aa += r.truth[k][1].get("hits_aa", 0)
        hits_ao += r.truth[k][1].get("hits_ao", 0)
    c.series = series
    upto = {int(k): v for k, v in ((s.get("radio") or {}).get("routed_upto") or {}).items()}
    if upto:
        n_tx = sum(1 for _, i, q, _ in r.tx if isinstance(q, int) and q <= upto.get(i, -1))
        src = np.concatenate([np.asarray(x, dtype=np.int64) for x in r.log_src]) \
            if r.log_src else np.zeros(0, np.int64)
        sseq = np.concatenate([np.asarray(x, dtype=np.int64) for x in r.log_sseq]) \
            if r.log_sseq else np.zeros(0, np.int64)
        cut = np.full(int(src.max()) + 1 if len(src) else 0, -1, dtype=np.int64)
        for i, q in upto.items():
            if 0 <= i < len(cut):
                cut[i] = q
        delivered = int((sseq <= cut[src]).sum()) if len(src) else 0
    else:
        c.notes.append("no routed_upto (no summary or no final broker account): every "
                       "recorded broadcast and delivery counted")
        n_tx = len(r.tx)
        delivered = sum(len(x) for x in r.log_src)
    late_in = (r.radio_final or {}).get("late_in", 0) if r.radio_final is not None else 0
    sent = n_tx - late_in
    if r.radio_final is None:
        c.notes.append("no final radio/stats: radio.sent counts every recorded broadcast up to "
                       "routed_upto (the broker's late arrivals unknown)")
    elif late_in:
        c.notes.append(f"radio.sent: {n_tx} recorded broadcasts up to routed_upto, less the "
                       f"{late_in} the broker's final account says reached it too late to "
                       f"route (which ones it does not say)")
    rounds = sent / max(1, c.n) if sent else 0
    deg = float(np.mean(degrees)) if degrees else 0.0
    al = r.alive_at_summary if r.alive_at_summary is not None else r.alive
    for key in ("order_parameter", "radio.mean_degree", "radio.connected_fraction",
                "radio.n_times_degree", "collisions.agent_", "duration_s"):
        c.needs(key, "/world/truth")
    c.needs("radio.sent", "/radio/tx")
    c.needs("radio.delivered", "/radio/log")
    c.needs("radio.deliveries_per_round", "/radio/log", "/radio/tx")
    return {
        "duration_s": round(c.snaps[-1].sim_t, 3) if c.snaps else None,
        "order_parameter": {"final": series[-1][1] if series else None,
                            "steady_mean": steady_mean(series),
                            "series": [list(p) for p in series]},
        "radio": {
            "sent": sent,
            "delivered": delivered,
            "mean_degree": round(deg, 3),
            "deliveries_per_round": round(delivered / rounds, 2) if rounds else 0.0,
            "n_times_degree": round((c.n or 0) * deg, 2),
            "connected_fraction": round(float(np.mean([x == 1 for x in comps])), 4)
            if comps else None,
        },
        "collisions": {"agent_agent": hits_aa, "agent_obstacle": hits_ao},
        "agents_alive_end": sum(1 for v in al.values() if v),
        "liveliness_events": r.alive_events_at_summary
        if r.alive_events_at_summary is not None else r.alive_events,
    }


def consensus(c: Ctx) -> dict:
    if "consensus" not in c.summary and c.sc.mode != "mission":
        return {}
    cs = consensus_summary(c.series, c.config.group(ConsensusScoreParams).flock_s, c.sc.eta)
    c.needs("consensus", "/world/truth")
    return {"consensus": {"order_parameter": cs["order_parameter"]}}      # the rest: config


def coverage(c: Ctx) -> dict:
    if "coverage" not in c.summary:
        return {}
    a, cp = c.arena, c.config.group(CoverageParams)
    cov = TruthCoverage(a["size"], a["obstacles"], cp.sensor_r, cp.cell)
    for sn in c.snaps:
        if sn.ids:
            cov.tick(sn.pos, sn.sim_t)
    out = cov.summary(len(c.snaps[-1].ids) if c.snaps else c.n, c.sc.speed)
    for echo in ("sensor_r", "random_search_95_over_floor"):
        out.pop(echo)
    c.needs("coverage", "/world/truth")
    return {"coverage": out}


def tally(c: Ctx) -> BroadcastTally | None:
    """The broadcasts the world's radio tap read, in the order they reached the bus."""
    if hasattr(c, "_tally"):
        return c._tally
    tap = c.summary.get("radio_tap")
    t = BroadcastTally()
    if isinstance(tap, dict) and isinstance(tap.get("upto"), dict):
        upto = {int(k): v for k, v in tap["upto"].items()}
        t.t0 = tap.get("from_s")
    else:
        c.notes.append("the summary has no radio_tap: the broadcasts up to routed_upto stand "
                       "for the ones the world's tap read")
        upto = {int(k): v for k, v in
                ((c.summary.get("radio") or {}).get("routed_upto") or {}).items()}
    # broadcasts and the broker's deliveries in the order they were logged (who heard of a
    # service: mesh/tasks.py heard_lock)
    logs = sorted(zip(c.r.log_ns, c.r.log_src, c.r.log_sseq, c.r.log_dst), key=lambda x: x[0])
    k = 0
    for ns, i, q, raw in c.r.tx:
        while k < len(logs) and logs[k][0] < ns:
            _deliver(t, c, *logs[k])
            k += 1
        if isinstance(q, int) and q <= upto.get(i, -1):
            d = from_json(raw)
            t.take(i, q, d.get("ext") or {}, len(to_wire(d)), c.sim_at(ns))
    for lg in logs[k:]:
        _deliver(t, c, *lg)
    c._tally = t
    return t


def _deliver(t: BroadcastTally, c: Ctx, ns: int, src, sseq, dst) -> None:
    if isinstance(src, list) and isinstance(sseq, list) and isinstance(dst, list) \
            and len(src) == len(sseq) == len(dst):
        try:
            t.delivered(src, sseq, dst, c.sim_at(ns))
        except (TypeError, ValueError):
            c.notes.append("a radio/log message with malformed entries was skipped")


def allocation(c: Ctx) -> dict:
    live = c.summary.get("allocation")
    if live is None:
        return {}
    tasks = with_kinds(c.arena.get("tasks") or [], c.arena.get("task_kinds") or [])
    starts = [tuple(x) for x in c.arena.get("starts") or []]
    if not tasks or not starts:
        c.notes.append("allocation: the recording's world/arena has no task layout: it "
                       "cannot be re-scored")
        return {}
    tp = c.config.group(TaskParams)
    board = TaskBoard(tasks, tp.task_sense_r, tp.service_tol, able=able_from(c.roster))
    dt = 1.0 / c.rate
    for sn in c.snaps:
        board.judge(sn, dt, sn.sim_t)
    diameter = hop_diameter(np.asarray(starts, dtype=float), c.range) if c.range else None
    al = c.r.alive_at_summary if c.r.alive_at_summary is not None else c.r.alive
    # as the world: the living's claims (an agent with no liveliness in the recording, e.g.
    # one of protocol 2, is not known to be down)
    alive = {i for i in range(c.n) if al.get(i, True)}
    out = allocation_summary(board, starts, tally(c), c.n,
                             optimum_capacity(tp, c.config.group(AllocateParams)), c.rate,
                             c.end, diameter,
                             board.all_serviced_s if tp.stop_when_serviced else None,
                             alive=alive if len(alive) < c.n else None)
    for echo in ("tasks", "capacity", "task_xy", "starts"):
        out.pop(echo)
    c.needs("allocation", "/radio/tx")            # claims, winners, their bytes
    for key in ("serviced", "double_serviced", "service_times_s", "all_serviced_s", "doubles"):
        c.needs(f"allocation.{key}", "/world/truth")
    for key in ("doubles_untold", "doubles_presumed_gone"):
        c.needs(f"allocation.{key}", "/world/truth", "/radio/tx", "/radio/log")
    c.needs("allocation.serviced_by_claimant", "/world/truth", "/radio/tx")
    for key, tol in CLOCK_KEYS.items():
        c.rules[key] = ("within", tol)
    return {"allocation": out}


def mapping(c: Ctx) -> dict:
    if "mapping" not in c.summary:
        return {}
    a = c.arena
    labels = truth_labels(a["size"], a["obstacles"], c.config.group(MapScoreParams).map_cell)
    reports = {i: (st.get("ext") or {}).get("map") for i, st in c.status_at_end().items()}
    t = tally(c)
    liars = {i for f in c.r.faults if f.get("kind") == "byzantine" and f.get("phase") == "start"
             for i in f.get("agents") or [] if isinstance(i, int)}
    out = mapping_summary(reports, labels, t.bytes_map, t.bytes_total, c.n, t.duration(c.end),
                          adversaries=liars)
    c.needs("mapping", "/agent/status")
    for key in ("bytes_per_agent_s", "radio_bytes_per_agent_s"):
        c.needs(f"mapping.{key}", "/radio/tx")
    return {"mapping": out}


def avoidance(c: Ctx) -> dict:
    live = c.summary.get("avoidance")
    if live is None:
        return {}
    goals = c.arena.get("goals") or None
    arr = Arrivals([tuple(g) if g else None for g in goals] if goals else None, c.n)
    closest = math.inf
    radius = c.arena["radius"]
    radii = {i: b[1] for i, b in class_bodies(c.roster).items()}
    r_max = max([radius, *radii.values()])
    for sn in c.snaps:
        arr.tick(sn.ids, sn.pos, sn.sim_t)
        if sn.tree is not None and len(sn.ids) > 1:
            if not radii:
                d, _ = sn.tree.query(sn.pos, k=2)
                closest = min(closest, float(d[:, 1].min()) - 2 * radius)
                continue
            # a team of classes: the gap between disc edges, each disc its own radius
            pairs = sn.tree.query_pairs(max(0.0, closest) + 2 * r_max + 1e-9,
                                        output_type="ndarray")
            if len(pairs):
                ids = np.asarray(sn.ids)
                r = np.array([radii.get(int(i), radius) for i in ids])
                d = np.hypot(*(sn.pos[pairs[:, 0]] - sn.pos[pairs[:, 1]]).T)
                closest = min(closest, float((d - r[pairs[:, 0]] - r[pairs[:, 1]]).min()))
    starts = [tuple(x) for x in c.arena.get("starts") or []]
    out = arr.summary(starts, c.sc.speed) if starts else \
        {k: v for k, v in arr.summary([], 0.0).items() if k != "straight_line_bound_s"}
    if math.isfinite(closest):
        out["min_separation"] = round(closest, 4)
        c.rules["avoidance.min_separation"] = ("bound", TOL_ABS)
    c.needs("avoidance", "/world/truth")
    return {"avoidance": out}


def faults(c: Ctx) -> dict:
    s = c.summary
    if "faults" not in s:
        return {}
    r = c.r
    out: dict = {}
    events = [{k: v for k, v in e.items() if k in ("k", "seq", "t", "kind", "agents", "args",
                                                  "phase")} for e in r.faults][:10_000]
    fuzz = sum(_count((e.get("args") or {}).get("sent")) for e in r.faults
               if e.get("kind") == "fuzz" and e.get("phase") == "end")
    last_tick = c.snaps[-1].log_ns if c.snaps else math.inf
    requests = sum(1 for ns, d in r.controls if d.get("op") in SUPERVISOR_OPS and ns <= last_tick)
    out["faults"] = {"events": events, "requests": requests, "fuzz_sent": fuzz}
    c.needs("faults", FAULTS_STREAM)
    liars = _liars(c)
    series, headings = [], []
    last = -1e9
    h = onset = None
    since = min((t for t, _, strat in liars if strat), default=None)
    for sn in c.snaps:
        if sn.sim_t - last < SERIES_EVERY - 1e-9:
            continue
        last = sn.sim_t
        bad = _liars_at(liars, sn.sim_t)
        keep = [k for k, i in enumerate(sn.ids) if i not in bad]
        vel = sn.vel[keep] if keep else np.zeros((0, 2))
        series.append((round(sn.sim_t, 3), round(order_parameter(vel), 4)))
        h = heading_of(vel)
        if h is not None:
            headings.append((round(sn.sim_t, 3), round(h, 4)))
        if bad and onset is None and h is not None:
            onset = h
    al = r.alive_at_summary if r.alive_at_summary is not None else r.alive
    bad_end = _liars_at(liars, math.inf)
    out["honest_agents"] = [i for i in range(c.n) if i not in bad_end and al.get(i)]
    out["honest_order_parameter"] = {"final": series[-1][1] if series else None,
                                     "steady_mean": steady_mean(series),
                                     "series": [list(x) for x in series],
                                     "heading_series": [list(x) for x in headings]}
    c.needs("honest_", "/world/truth", FAULTS_STREAM)
    if bad_end:
        shift = round(abs(wrap(h - onset)), 4) if h is not None and onset is not None else None
        out["byzantine"] = {"agents": {str(i): bad_end[i] for i in sorted(bad_end)},
                            "onset_s": since, "honest_heading_at_onset": _r(onset),
                            "honest_heading_final": _r(h), "heading_shift_rad": shift}
        c.needs("byzantine", "/world/truth", FAULTS_STREAM)
    robust = [st["ext"]["robust"] for i, st in c.status_at_end().items()
              if i not in bad_end and isinstance(st.get("ext"), dict)
              and isinstance(st["ext"].get("robust"), dict)]
    if robust:
        degs = [x.get("degree", 0) for x in robust if isinstance(x.get("degree"), int)]
        out["robustness"] = {"consensus": robust[0].get("consensus"), "F": robust[0].get("F"),
                             "degree_min": min(degs) if degs else None,
                             "degree_mean": round(float(np.mean(degs)), 2) if degs else None,
                             "agents_locally_ok": sum(1 for x in robust if x.get("ok")),
                             "agents_reporting": len(robust)}
        c.needs("robustness", "/agent/status")
    return out


def _liars(c: Ctx) -> list[tuple[float, int, str | None]]:
    """(run s, agent, strategy or None) per respawn: from the world's account of what it
    executed when the summary has it, else from the recorded requests (placed at the truth
    tick after them)."""
    ex = (c.summary.get("faults") or {}).get("executed")
    out = []
    if isinstance(ex, list):
        for e in ex:
            if isinstance(e, dict) and e.get("op") == "respawn":
                out.append((float(e.get("sim_t", 0.0)), e.get("agent"), e.get("byzantine")))
        return out
    c.notes.append("the summary has no executed list: who lied from when is taken from the "
                   "recorded respawn requests")
    for ns, d in c.r.controls:
        if d.get("op") != "respawn":
            continue
        args = (d.get("args") or {}).get("agent_args") or []
        strat = args[args.index("--byzantine") + 1] if "--byzantine" in args and \
            args.index("--byzantine") + 1 < len(args) else None
        k = c._tick_index(ns) + 1
        t = c.snaps[k].sim_t if 0 <= k < len(c.snaps) else math.inf
        for i in d.get("agents") or []:
            out.append((t, i, strat))
    return out


def _liars_at(liars, t: float) -> dict[int, str]:
    bad: dict[int, str] = {}
    for when, i, strat in liars:
        if when > t:
            continue
        if strat:
            bad[i] = strat
        else:
            bad.pop(i, None)
    return bad


def _json(v):
    try:
        return json.loads(v) if isinstance(v, str) else v
    except ValueError:
        return v


def _count(x) -> int:
    return x if isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 10**9 else 0


def _r(x):
    return None if x is None else round(x, 4)


STAGES = (flock, consensus, coverage, allocation, mapping, avoidance, faults)


def metrics_from_log(path: str) -> dict:
    r = load(path)
    c = Ctx(r)
    notes = c.notes
    if r.problem:
        notes.append(r.problem)
    if r.arena is None:
        notes.append("no world/arena in the log: the run's config and layout unknown, "
                      "nothing re-scored")
    m: dict = {}
    if c.config is not None and c.snaps:
        for stage in STAGES:
            m.update(stage(c))
    elif c.config is not None:
        notes.append("no world/truth in the log: nothing to re-score")
    if r.summary is None:
        notes.append("no world/summary in the log: nothing to compare with")
    streams = r.census.gaps
    missing = {st: streams.describe(st) for st in
               ("/world/truth", "/radio/tx", "/radio/log", "/agent/status", FAULTS_STREAM)
               if streams.describe(st)}
    unknown = r.census.as_dict()["radio"]["deliveries_unknown"]
    if unknown:
        missing.setdefault("/radio/log", []).append(
            f"{unknown} deliveries the broker counted are in no recorded radio/log message")
    return {"metrics": m, "summary": r.summary, "notes": notes, "missing": missing,
            "deps": {k: sorted(v) for k, v in c.deps.items()}, "rules": c.rules,
            "truth_messages": len(r.truth), "not_derived": NOT_DERIVED,
            "missing_total": r.census.gaps.total_gaps,
            "recorder_missing": (r.account or {}).get("gaps"),
            "recorder_lost": (r.account or {}).get("lost")}


# ------------------------------------------------------------------ comparison
def _flat(d, prefix="") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not (k == "per_agent" or k == "agents"):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def _close(a, b, tol: float = TOL_ABS) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if math.isnan(a) or math.isnan(b):
            return False
        return abs(a - b) <= tol + 1e-6 * abs(b)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    return a == b


def compare(metrics: dict, summary: dict, rules: dict | None = None,
            deps: dict | None = None, missing: dict | None = None) -> list[dict]:
    """One row per metric: the log's value, the live summary's, whether they agree (by the
    key's rule: equal within rounding, within a stated tolerance, or ``bound``: the live
    value is at most the log's), and for a disagreement the missing messages that explain
    it (``deps``: key prefix -> streams; ``missing``: stream -> what is missing)."""
    live = _flat(summary)
    if isinstance(summary.get("liveliness_events"), list):
        live["liveliness_events"] = len(summary["liveliness_events"])
    rows = []
    for key, v in _flat(metrics).items():
        if key not in live:
            continue
        rule, tol = (rules or {}).get(key, ("equal", TOL_ABS))
        lv = live[key]
        if rule == "bound":
            ok = isinstance(lv, (int, float)) and isinstance(v, (int, float)) and lv <= v + tol
        else:
            ok = _close(v, lv, tol)
        row = {"key": key, "log": v, "live": lv, "match": ok, "rule": rule}
        if rule != "equal":
            row["tolerance"] = tol
        if not ok:
            pre = max((p for p in (deps or {}) if key.startswith(p)), key=len, default=None)
            row["missing"] = [f"{st[1:]}: {'; '.join((missing or {})[st])}"
                              for st in sorted((deps or {}).get(pre, ()))
                              if st in (missing or {})]
        rows.append(row)
    return rows


def _short(v) -> str:
    if isinstance(v, list):
        return f"[{len(v)} items]"
    if isinstance(v, dict):
        return f"{{{len(v)} keys}}"
    return str(v)


def print_metrics(res: dict, cmp: list[dict] | None, out=sys.stdout) -> None:
    w = out.write
    for note in res["notes"]:
        w(f"note: {note}\n")
    for st, what in res.get("missing", {}).items():
        for x in what:
            w(f"missing: {st[1:]} {x}\n")
    if cmp is None:
        for k, v in _flat(res["metrics"]).items():
            w(f"  {k:<44} {_short(v)}\n")
        return
    w(f"  {'metric':<44} {'from log':>14} {'live summary':>14}  match\n")
    for row in cmp:
        how = "yes" if row["match"] else "NO"
        if row["rule"] == "within" and row["match"]:
            how += f" (within {row['tolerance']}: world clock at receipt)"
        elif row["rule"] == "bound":
            how += " (live <= log: bound from the 20 Hz ticks)"
        w(f"  {row['key']:<44} {_short(row['log']):>14} {_short(row['live']):>14}  {how}\n")
        for m in row.get("missing", []):
            w(f"      because: {m.split(':')[0]} messages are missing (above)\n")
    bad = [r for r in cmp if not r["match"]]
    explained = [r for r in bad if r.get("missing")]
    w(f"{len(cmp) - len(bad)}/{len(cmp)} metrics match the live summary"
      + (f"; {len(explained)} of the {len(bad)} that differ depend on missing messages"
         if bad else "") + "\n")
    acc = res.get("recorder_missing")
    w(f"messages missing by sequence number: {res.get('missing_total')} counted here, "
      + (f"{acc} in the recorder's own account (lost by the recorder itself: "
         f"{res.get('recorder_lost')})" if acc is not None else
         "no account from the recorder (it did not finish the file)") + "\n")
    w("not re-derived from the recording:\n")
    for k, why in res.get("not_derived", {}).items():
        w(f"  {k}: {why}\n")
