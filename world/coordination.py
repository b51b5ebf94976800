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

import msgpack
import numpy as np
import zenoh

from mesh.codec import CodecError, decode
from mesh.messages import Heartbeat
from mesh.rng import stream
from world.coverage import TruthCoverage
from world.mapping import score_map, truth_labels
from world.tasks import TaskBoard, hop_diameter, place_tasks, score_claims

log = logging.getLogger("world.coordination")
COVER_MODES = {"cover", "map", "mission"}
MAP_MODES = {"map", "mission"}


class RadioTap:
    """Reads every agent broadcast (the bytes on ``radio/tx``) for claims and map traffic."""

    def __init__(self, world):
        self.w = world
        self.lock = threading.Lock()
        self.claims: dict[int, list[int]] = {}      # agent -> last broadcast path
        self.winners: dict[int, tuple] = {}         # agent -> last broadcast winner vector
        self.last_change: float | None = None       # sim time of the last winner change
        self.first_bid: float | None = None
        self.packets = 0
        self.bytes_total = 0
        self.bytes_map = 0
        self.bytes_cbba = 0
        self.t0: float | None = None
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
        now = w.sim_t
        with self.lock:
            if self.t0 is None:
                self.t0 = now
            self.packets += 1
            self.bytes_total += len(data)
            m = hb.ext.get("map")
            if isinstance(m, bytes):
                self.bytes_map += len(m)
            c = hb.ext.get("cbba")
            if isinstance(c, dict):
                self.bytes_cbba += len(msgpack.packb(c, use_bin_type=True))
                ids, z, path = c.get("ids"), c.get("z"), c.get("b")
                if isinstance(ids, list) and isinstance(z, list) and isinstance(path, list):
                    vec = tuple(zip(ids, z))
                    if any(isinstance(x, int) and x >= 0 for x in z) and self.first_bid is None:
                        self.first_bid = now
                    if self.winners.get(hb.id) != vec:
                        self.winners[hb.id] = vec
                        self.last_change = now
                    self.claims[hb.id] = [j for j in path if isinstance(j, int)]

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
            if (p.get("stop_when_serviced") and len(board.serviced) == len(board.tasks)
                    and "all_serviced" not in state):
                state["all_serviced"] = w.sim_t
            cov_ok = p.get("stop_at_coverage") is None or "cov_done" in state
            if "all_serviced" in state and cov_ok and w.sim_t - state["all_serviced"] > 1.0:
                w.stop_event.set()
        cov = state.get("cov")
        if cov is not None and len(snap.ids):
            f = cov.sweep(snap.pos, w.sim_t)
            if not cov.series or w.sim_t - cov.series[-1][0] >= 1.0:
                cov.series.append((round(w.sim_t, 2), round(f, 4)))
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
        dur = max(1e-9, w.sim_t - (tap.t0 or 0.0))
        with tap.lock:
            claims = dict(tap.claims)
            winners = dict(tap.winners)
        board = state.get("board")
        if board is not None:
            starts = {i: tuple(w.spawn[i]) for i in range(w.n)}
            s = score_claims(board.tasks, starts, claims, int(p.get("capacity", 1)))
            vecs = set(winners.values())
            rounds = None
            if tap.first_bid is not None and tap.last_change is not None:
                rounds = int(round((tap.last_change - tap.first_bid) * w.cfg.rate))
            summary["allocation"] = {
                "tasks": len(board.tasks), "claimed": s["claimed"],
                "double_assigned": s["double_assigned"], "rounds": rounds,
                "cost": s["cost"], "optimal_cost": s["optimal_cost"],
                "cost_gap": round(s["cost"] / s["optimal_cost"] - 1, 4)
                if s["optimal_cost"] else None,
                "greedy_cost": s["greedy_cost"],
                "double_serviced": board.double_serviced(),
                "serviced": len(board.serviced),
                "serviced_by_claimant": sum(1 for j, (a, _) in board.serviced.items()
                                            if j in claims.get(a, [])),
                "all_serviced_s": state.get("all_serviced"),
                "service_times_s": sorted(t for _, t in board.serviced.values()),
                "winner_lists_agree": len(vecs) == 1 and len(winners) == w.n,
                "converged_s": round(tap.last_change, 3) if tap.last_change else None,
                "network_diameter": state.get("diameter"),
                "capacity": int(p.get("capacity", 1)),
                "cbba_bytes_per_agent_s": round(tap.bytes_cbba / w.n / dur, 1),
                "task_xy": [[round(t[0], 3), round(t[1], 3)] for t in board.tasks],
                "starts": [[round(x, 3), round(y, 3)] for x, y in w.spawn],
            }
        cov = state.get("cov")
        if cov is not None:
            n_alive = max(1, len(w.snapshot.ids) if getattr(w, "snapshot", None) else w.n)
            floor = cov.floor_s(n_alive, sc.speed)
            summary["coverage"] = {
                "fraction": round(cov.fraction(), 4), "time_to_95_s": cov.t95,
                "floor_s": round(floor, 3),
                "time_to_95_over_floor": round(cov.t95 / floor, 3) if cov.t95 else None,
                "random_search_95_over_floor": 3.0, "sensor_r": cov.r,
                "area_m2": round(cov.area, 2), "series": cov.series}
        labels = state.get("labels")
        if labels is not None:
            with w._lock:
                statuses = dict(w.status)
            per_agent = {}
            for i, st in statuses.items():
                rep = st.ext.get("map") if isinstance(st.ext, dict) else None
                if isinstance(rep, dict):
                    sc_ = score_map(rep, labels)
                    if sc_ is not None:
                        per_agent[i] = sc_
            errs = [a["error"] for a in per_agent.values() if a["error"] is not None]
            obs = [a["observed_fraction"] for a in per_agent.values()]
            nself = [a["error_not_self"] for a in per_agent.values()
                     if a["error_not_self"] is not None]
            summary["mapping"] = {
                "error": round(max(errs), 4) if errs else None,
                "observed_fraction": round(min(obs), 4) if obs else None,
                "bytes_per_agent_s": round(tap.bytes_map / w.n / dur, 1),
                "error_mean": round(float(np.mean(errs)), 4) if errs else None,
                "observed_fraction_mean": round(float(np.mean(obs)), 4) if obs else None,
                "error_not_self_max": round(max(nself), 4) if nself else None,
                "agents_scored": len(per_agent),
                "radio_bytes_per_agent_s": round(tap.bytes_total / w.n / dur, 1),
                "per_agent": {str(k): v for k, v in sorted(per_agent.items())}}

        if sc.mode == "mission":
            # stage 1 inside the mission: alignment during the flock phase (order parameter
            # from truth velocities, over the second half of the phase)
            fs = float(p.get("flock_s", 10.0))
            ser = summary.get("order_parameter", {}).get("series", [])
            win = [v for t, v in ser if fs / 2 <= t <= fs]
            summary["consensus"] = {"flock_s": fs,
                                    "order_parameter": round(float(np.mean(win)), 4)
                                    if win else None, "eta": sc.eta}

    world.on_start.append(on_start)
    world.hooks_tick.append(on_tick)
    world.hooks_end.append(on_end)
