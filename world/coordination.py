"""World-side parts of the coordination stages (a plugin, switched on by the scenario's mode).

Stage 2 (allocation): places tasks (static, lift, and arriving over the run with a deadline:
world/model/placement.py), adds the task sensor to ``Obs.ext["tasks"]`` (only tasks that
have arrived and not expired), judges service from truth (``tasks``: service in time), and reads the agents' CBBA claims off the radio (``radio/tx/*`` bytes, the
same packets the radio model carries) to count claims, double assignments and convergence.
Stage 3 (coverage): sweeps a truth coverage grid every control tick. Stage 4 (mapping): scores
the maps agents report in ``Status.ext["map"]`` and counts map bytes on the radio.
The mode switches each part on (allocate/mission: tasks; cover/map/mission: coverage;
map/mission: mapping; typed parameters in world/params.py). The results land in the summary
under ``allocation``, ``tasks``, ``coverage``, ``mapping`` (and ``consensus`` for the mission).
"""

from __future__ import annotations

import logging

import numpy as np

from mesh.codec import CodecError, decode
from mesh.coverage import TruthCoverage
from mesh.mapping import mapping_summary, truth_labels
from mesh.messages import FaultEvent, Heartbeat, RadioLog
from mesh.metrics import consensus_summary
from mesh.params import AllocateParams, MapParams, optimum_capacity, parse
from mesh.progress import Reauction, StuckWatch
from mesh.tasks import (BroadcastTally, TaskBoard, allocation_summary, honest_service,
                        hop_diameter, can_service, by_class, tasks_summary)
from world.model.placement import run_tasks, static_count
from world.params import (COVER_MODES, MAP_MODES, TASK_MODES, ConsensusScoreParams,
                          CoverageParams, MapScoreParams, TaskParams)
from world.plugin import EndView, Plugin, TickView

log = logging.getLogger("world.coordination")


class Coordination(Plugin):
    """Tasks (placement, the task sensor, service judged from truth), truth coverage, map
    scoring, and the radio tap that reads claims and map traffic off ``radio/tx``."""

    name = "coordination"

    def __init__(self, sc, n_agents: int, roster=None):
        self.sc = sc
        self.roster = roster           # world/classes.py: who has which class (None: one)
        p = sc.params
        self.tp = parse(TaskParams, p) if sc.mode in TASK_MODES else None
        n_tasks = 0
        if self.tp is not None:
            n_tasks = static_count(self.tp, n_agents)
            if self.tp.arrival_rate > 0:          # tasks arrive: a board even with none at 0
                n_tasks = max(n_tasks, 1)
        self.n_tasks = n_tasks
        self.cp = parse(CoverageParams, p) if sc.mode in COVER_MODES else None
        self.mp = parse(MapScoreParams, p) if sc.mode in MAP_MODES else None
        self.flock_s = parse(ConsensusScoreParams, p).flock_s if sc.mode == "mission" else None
        self.tasks: list = []
        self.board: TaskBoard | None = None
        self.cov = None
        self.labels = None
        self.diameter = None
        self.all_serviced: float | None = None
        self.cov_done: float | None = None
        self.ctx = None
        self.adversaries: dict[int, str] = {}    # id -> strategy, from the faults' events
        self.reauction = Reauction()              # crashed claimants' tasks, claimed again
        self.stuck_watch = StuckWatch()
        self._clock = (0.0, 0.0)                  # (sim t, wall) of the latest tick

    @property
    def active(self) -> bool:
        return bool(self.n_tasks or self.cp or self.mp)

    def start(self, ctx) -> None:
        self.ctx = ctx
        info, sc = ctx.info, self.sc
        # a ring the world's tick drains: no callback competing with physics for the GIL
        self.tap = ctx.bus.tap(info.keys.radio_tx("*"), max(1024, 64 * info.n))
        self.tally = BroadcastTally()
        # the broker's deliveries: who was told of which service (mesh/tasks.py heard_lock)
        self.log_tap = ctx.bus.tap(info.keys.radio_log, 4096) if self.n_tasks else None
        # who was made a liar: the faults process announces it (never the agents' word)
        ctx.bus.subscribe(info.keys.fault_event, FaultEvent, self._on_fault_event)
        if self.n_tasks:
            tp = self.tp
            # static, lift and arriving tasks: world/model/placement.py (the twin's too)
            ts = run_tasks(tp, info.n, info.spawn, info.free_at, info.cfg.seed, sc.arena,
                           sc.duration)
            self.tasks = ts.tasks
            self.board = TaskBoard(self.tasks, tp.task_sense_r, tp.service_tol,
                                   able=self._able if self._classes else None,
                                   arrive=ts.arrive, expire=ts.expire)
            self.diameter = hop_diameter(np.asarray(info.spawn, dtype=float), info.radio.range)
        if self.cp is not None:
            self.cov = TruthCoverage(sc.arena, sc.obstacles, self.cp.sensor_r, self.cp.cell)
        if self.mp is not None:
            self.labels = truth_labels(sc.arena, sc.obstacles, self.mp.map_cell)

    @property
    def _classes(self) -> bool:
        return self.roster is not None and self.roster.declared

    def _able(self, agent: int, task) -> bool:
        c = self.roster.of(agent)
        return can_service(c.capabilities, c.payload, task)

    def _on_fault_event(self, ev: FaultEvent, key: str) -> None:
        strategy = ev.args.get("strategy") if isinstance(ev.args, dict) else None
        if ev.kind == "byzantine" and ev.phase == "start" and isinstance(strategy, str):
            for i in ev.agents:
                self.adversaries[i] = strategy[:32]
        if ev.kind in ("crash", "hang") and ev.phase == "start":
            # run time of the fault: the event's stamp against the latest tick's clock
            sim, wall = self._clock
            t = min(sim, max(0.0, sim + (ev.t - wall)))
            for i in ev.agents:
                if 0 <= i < self.ctx.info.n:
                    self.reauction.fault(i, round(t, 3))

    def _guard_totals(self, statuses) -> dict:
        """The honest agents' claim-check counts, summed (what they caught and released)."""
        out: dict[str, int] = {}
        for i, st in statuses.items():
            g = st.ext.get("guard") if i not in self.adversaries and isinstance(st.ext, dict) \
                else None
            if isinstance(g, dict):
                for k, v in g.items():
                    if isinstance(v, int) and not isinstance(v, bool):
                        out[k] = out.get(k, 0) + v
        return out

    def _lost(self, end: EndView) -> bool:
        """Were agents down at the end (crashed)? Then the living's claims count."""
        return bool(set(range(self.ctx.info.n)) - set(end.alive))

    def _bans(self, statuses) -> dict:
        """Bans by honest agents (watchdog, damping, caught lying), judged from truth: of
        agents that were honest (false) and of the liars the faults named."""
        false, true = 0, 0
        for i, st in statuses.items():
            g = st.ext.get("guard") if i not in self.adversaries and isinstance(st.ext, dict) \
                else None
            pairs = g.get("banned") if isinstance(g, dict) else None
            for item in pairs if isinstance(pairs, list) else []:
                if (isinstance(item, list) and len(item) == 2
                        and all(isinstance(x, int) and not isinstance(x, bool) for x in item)):
                    if item[0] in self.adversaries:
                        true += item[1]
                    else:
                        false += item[1]
        return {"false_bans": false, "liar_bans": true}

    def _survivors(self, end: EndView) -> dict:
        """Tasks the honest survivors could still get done (serviced already, or some
        survivor's class may do it) and how many of those were serviced by an honest agent."""
        b = self.board
        alive = [i for i in range(self.ctx.info.n) if i in end.alive and i not in self.adversaries]
        honest_done = {j for j, by in b.done_by.items() if by - set(self.adversaries)}
        able = b.able
        doable = [j for j, t in enumerate(b.tasks) if j in honest_done
                  or (alive and (able is None or any(able(a, t) for a in alive)))]
        return {"survivors": len(alive), "survivor_tasks": len(doable),
                "survivor_serviced": sum(1 for j in doable if j in honest_done)}

    def _stuck(self, end: EndView) -> dict:
        """Agents alive at the end with an open claim (the first task of their last broadcast
        path nobody has serviced) that got no closer to it over the last 20 s."""
        b = self.board
        targets = {}
        for a, path in self.tally.claims.items():
            if a in end.alive and a not in self.adversaries:
                j = next((j for j in path if 0 <= j < len(b.tasks) and j not in b.serviced), None)
                if j is not None:
                    targets[a] = tuple(b.tasks[j][:2])
        agents = self.stuck_watch.stuck(targets, end.sim_t, b.tol)
        return {"count": len(agents), "agents": agents, "open_claims": len(targets),
                "window_s": self.stuck_watch.window_s}

    def describe(self) -> dict:
        return {"tasks": self.tasks}

    def sense(self, i: int, k: int, tick: TickView) -> dict:
        # the mission clock (sim s since the start): phases of the combined mission switch on
        # it together, as a broadcast time signal would make them on a real swarm
        out = {"mission_t": round(tick.sim_t, 3)}
        if self.board is not None:
            r = self.roster.of(i).task_sense_r if self._classes else None
            out["tasks"] = self.board.sensed(tick.snap.pos[k], r, tick.sim_t)
        return out

    def _drain(self, sim_t: float) -> None:
        n = self.ctx.info.n
        keys = self.ctx.info.keys
        for key, data in self.tap.drain():
            try:
                hb = decode(data, expect=Heartbeat, max_id=n)
            except CodecError:
                continue                     # the broker counts rejections
            if hb.id != keys.agent_id_from(key):
                continue
            self.tally.take(hb.id, hb.seq, hb.ext, len(data), sim_t)
            if self.reauction.orphans and isinstance(hb.ext.get("cbba"), dict):
                self.reauction.claimed(hb.id, self.tally.claims.get(hb.id, ()), sim_t)
        if self.log_tap is None:
            return
        for _, data in self.log_tap.drain():
            try:
                lg = decode(data, expect=RadioLog, max_id=n)
            except CodecError:
                continue
            self.tally.delivered(lg.src, lg.sseq, lg.dst, sim_t)

    def on_tick(self, tick: TickView) -> None:
        self._clock = (tick.sim_t, self.ctx.wall())
        self._drain(tick.sim_t)
        snap, t = tick.snap, tick.sim_t
        if self.board is not None:
            if self.reauction.pending:
                self.reauction.resolve(self.tally.claims, self.board.serviced)
            self.stuck_watch.sample(snap.ids, snap.pos, t)
            self.board.judge(snap, 1.0 / self.ctx.info.cfg.rate, t)
            if (self.tp.stop_when_serviced and self.board.all_serviced_s is not None
                    and self.all_serviced is None):
                self.all_serviced = self.board.all_serviced_s
            cov_ok = self.cp is None or not self.cp.stop_at_coverage or self.cov_done is not None
            if self.all_serviced is not None and cov_ok and t - self.all_serviced > 1.0:
                self.ctx.request_stop("every task serviced")
        if self.cov is not None and len(snap.ids):
            f = self.cov.tick(snap.pos, t)
            stop = self.cp.stop_at_coverage
            if stop and f >= stop and self.cov_done is None:
                self.cov_done = t
                if self.mp is None and not self.n_tasks:
                    self.ctx.request_stop(f"{stop:.0%} of the arena covered")

    def summary(self, end: EndView) -> dict:
        info, sc = self.ctx.info, self.sc
        self._drain(end.sim_t)
        self.tap.close()
        if self.log_tap is not None:
            self.log_tap.close()
        tally = self.tally
        # where the tally began and ended: a recording re-counts exactly these broadcasts
        out = {"radio_tap": {"from_s": tally.t0,
                             "upto": {str(i): q for i, q in sorted(tally.upto.items())}}}
        dur = tally.duration(end.sim_t)
        if self.board is not None:
            out["allocation"] = allocation_summary(
                self.board, info.spawn, tally, info.n,
                optimum_capacity(self.tp, parse(AllocateParams, sc.params)), info.cfg.rate,
                end.sim_t, self.diameter, self.all_serviced,
                alive=set(end.alive) if self._lost(end) else None)
            a = out["allocation"]
            a.update(honest_service(self.board, self.adversaries, range(info.n)))
            if self._classes:
                ro = self.roster
                a["by_class"] = by_class(self.board, tally.claims, ro.class_of,
                                         [c.name for c in ro.classes])
            ap = parse(AllocateParams, sc.params)
            a["hardening"] = {"progress": ap.guard_progress, "damping": ap.guard_damping,
                              "plausible": ap.guard_plausible,
                              "settle_on_bundle": ap.settle_on_bundle or ap.guard_progress
                              or ap.guard_damping or ap.guard_plausible}
            guard = self._guard_totals(end.statuses)
            if guard:
                a["guard"] = guard
            a.update(self._bans(end.statuses))
            a.update(self.reauction.summary())
            a.update(self._survivors(end))
            out["stuck"] = self._stuck(end)
            # service in time against arrivals (every task arrives at 0 unless some arrive)
            out["tasks"] = tasks_summary(self.board, end.sim_t)
        if self.cov is not None:
            n_alive = len(end.snap.ids) if end.snap is not None else info.n
            out["coverage"] = self.cov.summary(n_alive, sc.speed)
        if self.labels is not None:
            reports = {i: st.ext.get("map") for i, st in end.statuses.items()
                       if isinstance(st.ext, dict)}
            out["mapping"] = mapping_summary(reports, self.labels, tally.bytes_map,
                                             tally.bytes_total, info.n, dur,
                                             adversaries=self.adversaries)
            out["mapping"]["robust"] = parse(MapParams, sc.params).map_robust
        if self.flock_s is not None:
            # stage 1 inside the mission: alignment during the flock phase (order parameter
            # from truth velocities, over the second half of the phase)
            out["consensus"] = consensus_summary(list(end.order_series), self.flock_s, sc.eta)
        return out
