"""World-side parts of the coordination stages, installed as hooks by scenario.

Stage 2 (allocation): places tasks, adds the task sensor to ``Obs.ext["tasks"]``, judges
service from truth, and reads the agents' CBBA claims off the radio (``radio/tx/*`` bytes, the
same packets the radio model carries) to count claims, double assignments and convergence.
Stage 3 (coverage): sweeps a truth coverage grid every control tick. Stage 4 (mapping): scores
the maps agents report in ``Status.ext["map"]`` and counts map bytes on the radio.
Scenario ``params`` switch each part on (``tasks`` > 0; mode cover/map/mission; mode
map/mission). The results land in the summary under ``allocation``, ``coverage``, ``mapping``.
"""

from __future__ import annotations

import logging
import threading

import numpy as np
import zenoh

from mesh.codec import CodecError, decode
from mesh.coverage import TruthCoverage
from mesh.mapping import mapping_summary, truth_labels
from mesh.messages import Heartbeat
from mesh.metrics import consensus_summary
from mesh.rng import stream
from mesh.tasks import BroadcastTally, TaskBoard, allocation_summary, hop_diameter, place_tasks

log = logging.getLogger("world.coordination")
COVER_MODES = {"cover", "map", "mission"}
MAP_MODES = {"map", "mission"}


class RadioTap:
    """Reads every agent broadcast (the bytes on ``radio/tx``) while the run is on, into a
    ``BroadcastTally`` (claims, winners, bytes) stamped with the world's run clock."""

    def __init__(self, world):
        self.w = world
        self.lock = threading.Lock()
        self.tally = BroadcastTally()
        # a ring the world's tick drains: no callback competing with physics for the GIL
        self.sub = world.session.declare_subscriber(
            world.keys.radio_tx("*"), zenoh.handlers.RingChannel(max(1024, 64 * world.n)))

    def drain(self) -> None:
        while (sample := self.sub.try_recv()) is not None:
            self.on_tx(sample)

    def on_tx(self, sample: zenoh.Sample) -> None:
        w = self.w
        if not w.radio_enabled:
            return
        data = sample.payload.to_bytes()
        try:
            hb = decode(data, expect=Heartbeat, max_id=w.n)
        except CodecError:
            return                       # the broker counts rejections
        if hb.id != w.keys.agent_id_from(str(sample.key_expr)):
            return
        with self.lock:
            self.tally.take(hb.id, hb.seq, hb.ext, len(data), w.sim_t)

    def close(self):
        try:
            self.sub.undeclare()
        except zenoh.ZError:
            pass


def install(world) -> None:
    sc = world.sc
    p = sc.params
    n_tasks = int(p.get("tasks", 0)) or int(round(float(p.get("tasks_per_agent", 0)) * world.n))
    cover = sc.mode in COVER_MODES
    mapping = sc.mode in MAP_MODES
    if not (n_tasks or cover or mapping):
        return
    state: dict = {}

    def on_start(w):
        state["tap"] = RadioTap(w)
        if n_tasks:
            rng = stream(w.cfg.seed, "world", "tasks")
            tasks = place_tasks(w.spawn, n_tasks, float(p.get("task_near", 3.0)),
                                float(p.get("task_service", 1.0)), w.arena.free_at, rng,
                                sc.arena, anywhere=bool(p.get("tasks_anywhere", False)))
            w.tasks = tasks
            board = TaskBoard(tasks, float(p.get("task_sense_r", 3.0)),
                              float(p.get("service_tol", 0.3)))
            state["board"] = board
            state["diameter"] = hop_diameter(np.asarray(w.spawn, dtype=float),
                                             w.radio_cfg.range)
            w.hooks_obs.append(lambda w_, i, idx, snap: {"tasks": board.sensed(snap.pos[idx])})
        # the mission clock (sim s since the start): phases of the combined mission switch on
        # it together, as a broadcast time signal would make them on a real swarm
        w.hooks_obs.append(lambda w_, i, idx, snap: {"mission_t": round(w_.sim_t, 3)})
        if cover:
            state["cov"] = TruthCoverage(sc.arena, sc.obstacles, float(p.get("sensor_r", 1.0)),
                                         float(p.get("cell", 0.5)))
        if mapping:
            state["labels"] = truth_labels(sc.arena, sc.obstacles, float(p.get("map_cell", 0.5)))

    def on_tick(w, snap):
        state["tap"].drain()
        dt = 1.0 / w.cfg.rate
        board = state.get("board")
        if board is not None:
            board.judge(snap, dt, w.sim_t)
            if (p.get("stop_when_serviced") and board.all_serviced_s is not None
                    and "all_serviced" not in state):
                state["all_serviced"] = board.all_serviced_s
            cov_ok = p.get("stop_at_coverage") is None or "cov_done" in state
            if "all_serviced" in state and cov_ok and w.sim_t - state["all_serviced"] > 1.0:
                w.stop_event.set()
        cov = state.get("cov")
        if cov is not None and len(snap.ids):
            f = cov.tick(snap.pos, w.sim_t)
            stop = p.get("stop_at_coverage")
            if stop is not None and f >= float(stop) and "cov_done" not in state:
                state["cov_done"] = w.sim_t
                if not mapping and not n_tasks:
                    w.stop_event.set()

    def on_end(w, summary):
        tap = state.get("tap")
        if tap is None:
            return
        tap.drain()
        tap.close()
        with tap.lock:
            tally = tap.tally
        # where the tally began and ended: a recording re-counts exactly these broadcasts
        summary["radio_tap"] = {"from_s": tally.t0,
                                "upto": {str(i): q for i, q in sorted(tally.upto.items())}}
        dur = tally.duration(w.sim_t)
        board = state.get("board")
        if board is not None:
            summary["allocation"] = allocation_summary(
                board, w.spawn, tally, w.n, int(p.get("capacity", 1)), w.cfg.rate, w.sim_t,
                state.get("diameter"), state.get("all_serviced"))
        cov = state.get("cov")
        if cov is not None:
            n_alive = len(w.snapshot.ids) if getattr(w, "snapshot", None) else w.n
            summary["coverage"] = cov.summary(n_alive, sc.speed)
        labels = state.get("labels")
        if labels is not None:
            with w._lock:
                statuses = dict(w.status)
            reports = {i: st.ext.get("map") for i, st in statuses.items()
                       if isinstance(st.ext, dict)}
            summary["mapping"] = mapping_summary(reports, labels, tally.bytes_map,
                                                 tally.bytes_total, w.n, dur)
        if sc.mode == "mission":
            # stage 1 inside the mission: alignment during the flock phase (order parameter
            # from truth velocities, over the second half of the phase)
            summary["consensus"] = consensus_summary(
                summary.get("order_parameter", {}).get("series", []),
                float(p.get("flock_s", 10.0)), sc.eta)

    world.on_start.append(on_start)
    world.hooks_tick.append(on_tick)
    world.hooks_end.append(on_end)
