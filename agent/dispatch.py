"""Behaviour ``dispatch``: a swarm that chooses targets with a learned actor (or the scripted
rule on the same observation), and flies them with the scripted swarm's own safe flight.

Every ``decide_s`` seconds the agent builds its candidates and observation
(``agent/macro.py``, the function the twin calls) from its local beliefs and picks one: a
known open task, a stale patrol block, or hold. The learned actor (``controller =
"policy"``: an ``.npz`` of plain arrays exported by ``learn/``, numpy inference, never torch)
takes the masked argmax of its logits; ``controller = "teacher"`` applies
``macro.teacher``. Between decisions it flies the choice with the same code the scripted
mission flies: the go-to with the reactive scan push, the detour planner on the own fused map
when the approach stalls (``agent/detour.py``) and ORCA as a safety filter under every
command (``agent/avoidance.py``). A task it reaches is serviced by staying on it for its
service time (the agent's own dwell rule); it commits to a task it is servicing.

Beliefs, all local:
- known tasks (id, position, service time, deadline on the mission clock): the own task
  sensor and the tasks teammates gossip (``ext["dsp"]["k"]``); a task past its deadline, or
  believed done (the own dwell, or a teammate's ``ext["dsp"]["d"]``), is no longer open;
- the coverage memory: when each 0.5 m cell was last swept (own sensor footprint, heard
  positions, teammates' recent-cell bitmaps: ``agent/coverage.py``, persistent coverage);
- the fused occupancy map, for the detour (``agent/fusion.py``);
- teammates' current targets, from their heartbeats (``ext["dsp"]["tgt"]``), with the
  message's age.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from agent import macro
from agent.avoidance import OrcaMode
from agent.behaviour import Decision, View
from agent.detour import Detour
from agent.missions import MapBuild, drive_to
from mesh.params import CoverParams, DispatchParams

FORMAT = "swarm-mesh-macro/1"
DONE_MARGIN = 0.3          # s beyond the service time before the own dwell counts it done
MAX_KNOWN = 128            # tasks an agent keeps in mind
GOSSIP_EVERY = 4           # ticks between task-list / done-list broadcasts
GOSSIP_TASKS = 24          # nearest open tasks per broadcast
GOSSIP_DONE = 48           # most recent done ids per broadcast
REACHED = 0.5              # m: a patrol target this close is reached (hold until the next)


# ---------------------------------------------------------------------------- the actor
class MacroActor:
    """The exported discrete actor: normalized observation -> tanh MLP -> one logit per
    action; ``choose`` takes the masked argmax (deterministic, as deployed)."""

    def __init__(self, arrays: dict, header: dict):
        self.header = header
        if header.get("obs_dim") != macro.OBS_DIM or header.get("n_actions") != macro.N_ACTIONS:
            raise ValueError(f"policy is for obs {header.get('obs_dim')} / actions "
                             f"{header.get('n_actions')}, this agent builds {macro.OBS_DIM} / "
                             f"{macro.N_ACTIONS}: retrain or update agent/macro.py")
        # float32 throughout, the trainer's precision (the twin and the agent run this same
        # code, so they choose alike to the last bit)
        self.layers = []
        k = 0
        while f"l{k}.w" in arrays:
            self.layers.append((np.asarray(arrays[f"l{k}.w"], dtype=np.float32),
                                np.asarray(arrays[f"l{k}.b"], dtype=np.float32)))
            k += 1
        if not self.layers:
            raise ValueError("actor arrays hold no layer l0")
        self.mean = np.asarray(arrays.get("obs_mean", np.zeros(macro.OBS_DIM)), dtype=np.float32)
        self.std = np.asarray(arrays.get("obs_std", np.ones(macro.OBS_DIM)), dtype=np.float32)

    @classmethod
    def load(cls, path: str) -> "MacroActor":
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["header"]).decode())
            if header.get("format") != FORMAT:
                raise ValueError(f"{path}: not a {FORMAT} file")
            arrays = {k: z[k] for k in z.files if k != "header"}
        return cls(arrays, header)

    def logits(self, obs: np.ndarray) -> np.ndarray:
        h = np.clip((np.asarray(obs, dtype=np.float32) - self.mean) / self.std, -5.0, 5.0)
        for n, (w, b) in enumerate(self.layers):
            h = h @ w + b
            if n < len(self.layers) - 1:
                h = np.tanh(h)
        return h

    def choose(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return np.argmax(np.where(mask, self.logits(obs), -1e9), axis=-1)


def open_tasks(known: dict, done: set, t_m: float) -> list[int]:
    """Known tasks neither believed done nor past their deadline (mission clock ``t_m``)."""
    return [j for j, t in known.items() if j not in done and t[3] >= t_m]


# ---------------------------------------------------------------------------- behaviour
class DispatchMode(MapBuild):
    """Mode ``dispatch`` (``mesh.params.DispatchParams``)."""

    _cache: dict = {}      # path -> MacroActor (one load per process)
    # the patrol candidates are blocks scored by how long ago they were swept: without the
    # sweep times (a mission with revisit_s = 0, e.g. the static service task) every block
    # reads as never swept and each drone patrols the block it is in
    KEEPS_TIMES = True

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.known: dict[int, tuple[float, float, float, float]] = {}   # id -> x, y, service, due
        self.done: set[int] = set()
        self.done_order: list[int] = []
        self.actor: MacroActor | None = None
        self.choice = macro.HOLD
        self.target: tuple[float, float] | None = None       # where the choice flies
        self.task: int | None = None                         # the task it heads for
        self.dwell_since: float | None = None
        self.last_decision = -1              # the decision grid's last slot
        self.guard = OrcaMode(agent_id)
        self.detour = Detour()
        self.ms: list[float] = []
        self.decisions = 0
        self.ticks_d = 0
        self.bad_dsp = 0
        self.serviced = 0

    # -- beliefs
    def _add(self, t) -> bool:
        if not (isinstance(t, (list, tuple)) and len(t) >= 4 and isinstance(t[0], int)
                and not isinstance(t[0], bool)
                and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                        and math.isfinite(a) for a in t[1:4])):
            return False
        due = t[6] if len(t) >= 7 else (t[4] if len(t) == 5 else math.inf)
        if not isinstance(due, (int, float)) or isinstance(due, bool):
            return False
        if t[0] not in self.known and len(self.known) < MAX_KNOWN:
            self.known[t[0]] = (float(t[1]), float(t[2]), float(t[3]), float(due))
        return True

    def _mark_done(self, j: int) -> None:
        if j not in self.done:
            self.done.add(j)
            self.done_order.append(j)

    def _learn(self, v: View, t_m: float) -> None:
        sensed = v.sensed.get("tasks") if isinstance(v.sensed, dict) else None
        for t in sensed if isinstance(sensed, list) else []:
            if not self._add(t):
                self.bad_dsp += 1
        for n in v.neighbours.values():
            g = n.ext.get("dsp") if isinstance(n.ext, dict) else None
            if not isinstance(g, dict):
                continue
            for t in g.get("k", []) if isinstance(g.get("k"), list) else []:
                if not self._add(t):
                    self.bad_dsp += 1
            for j in g.get("d", []) if isinstance(g.get("d"), list) else []:
                if isinstance(j, int) and not isinstance(j, bool) and j >= 0:
                    self._mark_done(j)
        # forget what can matter no more: expired long ago (keeps the table small)
        for j in [j for j, t in self.known.items() if t[3] < t_m - 30.0]:
            del self.known[j]

    def _mates(self, v: View):
        nb = list(v.neighbours.values())
        J = max(1, len(nb))
        rel = np.zeros((1, J, 2))
        tgt = np.full((1, J, 2), np.nan)
        age = np.zeros((1, J))
        val = np.zeros((1, J), dtype=bool)
        for k, n in enumerate(nb):
            rel[0, k] = (n.x - v.x, n.y - v.y)
            age[0, k] = max(0.0, v.now - n.sent_t)
            val[0, k] = True
            g = n.ext.get("dsp") if isinstance(n.ext, dict) else None
            tg = g.get("tgt") if isinstance(g, dict) else None
            if (isinstance(tg, list) and len(tg) == 3
                    and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                            and math.isfinite(a) for a in tg)):
                tgt[0, k] = (tg[0] - v.x, tg[1] - v.y)
        return rel, tgt, age, val

    def inputs(self, v: View, t_m: float) -> macro.DecideInputs:
        """This tick's candidates and observation (B = 1) from the view and the beliefs."""
        spec = self.spec(v)
        ids = open_tasks(self.known, self.done, t_m)
        M = max(1, len(ids))
        txy = np.zeros((1, M, 2))
        due = np.full((1, M), np.inf)
        serv = np.zeros((1, M))
        tid = np.full((1, M), -1, dtype=np.int64)
        val = np.zeros((1, M), dtype=bool)
        for k, j in enumerate(ids):
            x, y, s, d = self.known[j]
            txy[0, k], due[0, k], serv[0, k], tid[0, k], val[0, k] = (x, y), d, s, j, True
        rel, tgt, age, mval = self._mates(v)
        return macro.decide_inputs(spec, np.array([[v.x, v.y]]), np.array([[v.vx, v.vy]]),
                                   np.array([v.now]), np.array([t_m]), txy, due, serv, tid, val,
                                   self.grid.seen[None], rel, tgt, age, mval,
                                   agent_id=np.array([self.id]))

    def spec(self, v: View) -> macro.MacroSpec:
        """The observation's scales: the mission's ``DispatchParams`` and coverage params,
        and a learned actor's own where its header has them (``MacroSpec.flown_by``)."""
        m = v.mission
        p = self.params(m, DispatchParams)
        cover = self.params(m, CoverParams)
        base = macro.MacroSpec(
            arena=tuple(m.arena), speed=float(m.vmax), horizon=float(p.horizon_s),
            deadline=float(p.deadline_scale_s), revisit=float(cover.revisit_s or 20.0),
            cell=self.grid.cell, radio_range=float(p.mate_range_m),
            sectors=int(cover.home_sectors))
        return base.flown_by(self.actor.header if self.actor is not None else None)

    def _actor(self, p) -> MacroActor | None:
        if p.controller != "policy":
            return None
        if self.actor is None:
            if not p.policy:
                raise RuntimeError("dispatch with controller = policy needs params['policy'] "
                                   "(python -m agent --policy FILE)")
            if p.policy not in self._cache:
                self._cache[p.policy] = MacroActor.load(p.policy)
            self.actor = self._cache[p.policy]
        return self.actor

    # -- deciding and flying
    def _decide(self, v: View, t_m: float, p) -> None:
        t0 = time.perf_counter()
        actor = self._actor(p)
        inp = self.inputs(v, t_m)
        if actor is not None:
            a = int(actor.choose(inp.obs, inp.mask)[0])
        else:
            a = int(macro.teacher(inp)[0])
        self.choice = a
        self.task = int(inp.task_id[0, a]) if inp.task_id[0, a] >= 0 else None
        self.target = None if a == macro.HOLD else (float(inp.target[0, a, 0]),
                                                    float(inp.target[0, a, 1]))
        self.decisions += 1
        if len(self.ms) < 4096:
            self.ms.append((time.perf_counter() - t0) * 1000.0)

    def _fly(self, v: View, t_m: float, p):
        """The command towards the current choice, servicing a task once on it."""
        if self.task is not None:
            t = self.known.get(self.task)
            if t is None or self.task in self.done or t[3] < t_m:
                self.task, self.target, self.dwell_since = None, None, None
                return 0.0, 0.0, self.heading
            d = math.hypot(t[0] - v.x, t[1] - v.y)
            if d < p.service_tol * 0.6:
                if self.dwell_since is None:
                    self.dwell_since = v.now
                if v.now - self.dwell_since >= t[2] + DONE_MARGIN:
                    self._mark_done(self.task)
                    self.serviced += 1
                    self.task, self.target, self.dwell_since = None, None, None
                    return 0.0, 0.0, self.heading           # hold until the next decision
            elif d > p.service_tol:
                self.dwell_since = None
            tx, ty = self.detour.target(v.now, v.x, v.y, (t[0], t[1]), self.fusion.fused,
                                        self.fusion.own.cell, v.mission.radius)
            return drive_to(v, tx, ty, float(v.mission.vmax),
                            slow_within=1.0 if (tx, ty) == (t[0], t[1]) else 0.0)
        if self.target is None or math.hypot(self.target[0] - v.x,
                                             self.target[1] - v.y) < REACHED:
            return 0.0, 0.0, self.heading
        tx, ty = self.detour.target(v.now, v.x, v.y, self.target, self.fusion.fused,
                                    self.fusion.own.cell, v.mission.radius)
        return drive_to(v, tx, ty, float(v.mission.vmax))

    def step(self, v: View) -> Decision:
        m = v.mission
        p = self.params(m, DispatchParams)
        t = v.sensed.get("mission_t", 0.0) if isinstance(v.sensed, dict) else 0.0
        t_m = float(t) if isinstance(t, (int, float)) and math.isfinite(t) else 0.0
        ext = self.map_tick(v)
        ext.update(self.cover_mark(v))
        self._learn(v, t_m)
        servicing = self.dwell_since is not None and self.task is not None
        # decisions on a fixed grid of the mission clock (as the twin trains them); one that
        # falls while it services a task is skipped: it finishes what it started
        actor = self._actor(p)
        every = float(actor.header.get("decide_s", p.decide_s)) if actor is not None \
            else p.decide_s
        slot = int(math.floor(t_m / every + 1e-6))
        if slot != self.last_decision and not servicing:
            self._decide(v, t_m, p)
            self.last_decision = slot
        vx, vy, h = self._fly(v, t_m, p)
        self.heading = h
        self.ticks_d += 1
        g: dict = {"tgt": [round(self.target[0], 3), round(self.target[1], 3),
                           self.task if self.task is not None else -1]
                   if self.target is not None else [round(v.x, 3), round(v.y, 3), -1]}
        if self.ticks_d % GOSSIP_EVERY == self.id % GOSSIP_EVERY:
            ids = sorted(open_tasks(self.known, self.done, t_m),
                         key=lambda j: math.hypot(self.known[j][0] - v.x,
                                                  self.known[j][1] - v.y))[:GOSSIP_TASKS]
            g["k"] = [[j, round(self.known[j][0], 3), round(self.known[j][1], 3),
                       self.known[j][2], *((self.known[j][3],)
                                           if math.isfinite(self.known[j][3]) else ())]
                      for j in ids]
            g["d"] = self.done_order[-GOSSIP_DONE:]
        ext["dsp"] = g
        if p.avoid:
            vx, vy, est = self.guard.guard_velocity(v, vx, vy)
            return Decision(vx, vy, h, ext, est=est)
        return Decision(vx, vy, h, ext)

    def report(self) -> dict:
        def pct(xs, f):
            return round(xs[min(len(xs) - 1, int(f * len(xs)))], 4)
        ms = sorted(self.ms)
        self.ms = []
        out = {"decisions": self.decisions, "n_ms": len(ms), "known": len(self.known),
               "done": len(self.done), "serviced": self.serviced, "bad": self.bad_dsp}
        if ms:
            out.update(ms_p50=pct(ms, 0.5), ms_p99=pct(ms, 0.99), ms_max=round(ms[-1], 4))
        rep = {k: v for k, v in super().report().items() if k in ("cov_known", "cov_bad", "map")}
        return {**rep, "dispatch": out, **self.guard.report(), **self.detour.report()}
