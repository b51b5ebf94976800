"""Behaviour ``policy``: fly a learned actor with numpy inference only.

The actor was trained in the twin (``learn/``, torch) and exported to an ``.npz`` of plain
arrays with a small JSON header (``learn/export.py``). This module never imports torch or
``learn``: an agent process loads the arrays and runs the same small network in numpy.

Per tick the behaviour keeps the same local beliefs the twin keeps for each agent
(``learn/twin.py``: ``beliefs``/``radio_deliver``), from the same inputs:

- known tasks: the own task sensor (``View.sensed["tasks"]``) and the task lists neighbours
  gossip in their heartbeat (``ext["pol"]["k"]``);
- tasks believed done: the own dwell rule (within 0.6 ``service_tol`` by the fix, then
  ``service + 0.3`` s without leaving ``service_tol``) and neighbours' ``ext["pol"]["d"]``;
- visited coverage cells (``GRID`` x ``GRID``, a bit mask): the own cell and ``ext["pol"]["v"]``;

builds the observation with ``agent.policy_obs.build_obs`` (the function the twin calls),
runs the actor's mean action and commands ``action * speed`` (clamped to the speed), once
every ``decide_every`` ticks (the header's; the twin trains that way), holding it between.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from agent.behaviour import Behaviour, Decision, View
from agent.policy_obs import (GRID, K_NBR, MAX_TASKS, NBR_DIM, OBS_DIM, SELF_DIM, build_obs,
                              visited_cell)
from mesh.params import PolicyParams

DONE_MARGIN = 0.3      # s beyond the service time (the twin's DONE_MARGIN)
OBS_CLIP = 5.0         # normalized own features are clipped (learn/mappo.py OBS_CLIP)
FORMAT = "swarm-mesh-actor/1"


# ---------------------------------------------------------------------------- the actor
def _tanh_layer(x, w, b):
    return np.tanh(x @ w + b)


class Actor:
    """The exported actor: self encoder, per-neighbour encoder with masked mean pooling,
    head. ``act(obs)`` takes (B, OBS_DIM) and returns the mean action (B, 2) in [-1, 1]."""

    LAYERS = ("self0", "nbr0", "nbr1", "head0", "head1", "mu")

    def __init__(self, arrays: dict, header: dict):
        self.header = header
        self.w = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
        for name in self.LAYERS:
            if f"{name}.w" not in self.w or f"{name}.b" not in self.w:
                raise ValueError(f"actor arrays lack layer {name!r}")
        if header.get("obs_dim") != OBS_DIM:
            raise ValueError(f"policy expects obs_dim {header.get('obs_dim')}, this agent builds "
                             f"{OBS_DIM}: retrain or update agent/policy_obs.py")

    @classmethod
    def load(cls, path: str) -> "Actor":
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["header"]).decode())
            if header.get("format") != FORMAT:
                raise ValueError(f"{path}: not a {FORMAT} file")
            arrays = {k: z[k] for k in z.files if k != "header"}
        return cls(arrays, header)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deployed action: the Gaussian's mean, clipped to [-1, 1]."""
        return np.clip(self.mean(obs), -1.0, 1.0)

    def mean(self, obs: np.ndarray) -> np.ndarray:
        """The unclipped mean (B, 2), as torch's ``ActorNet.forward``."""
        w = self.w
        obs = np.asarray(obs, dtype=np.float64).reshape(-1, OBS_DIM)
        own = obs[:, :SELF_DIM]
        if "obs_mean" in w:
            own = np.clip((own - w["obs_mean"]) / w["obs_std"], -OBS_CLIP, OBS_CLIP)
        nbr = obs[:, SELF_DIM:SELF_DIM + K_NBR * NBR_DIM].reshape(-1, K_NBR, NBR_DIM)
        mask = obs[:, SELF_DIM + K_NBR * NBR_DIM:]
        h = _tanh_layer(own, w["self0.w"], w["self0.b"])
        g = _tanh_layer(_tanh_layer(nbr, w["nbr0.w"], w["nbr0.b"]), w["nbr1.w"], w["nbr1.b"])
        pooled = (g * mask[..., None]).sum(1) / np.maximum(mask.sum(1, keepdims=True), 1.0)
        z = _tanh_layer(np.concatenate([h, pooled], axis=-1), w["head0.w"], w["head0.b"])
        z = _tanh_layer(z, w["head1.w"], w["head1.b"])
        return z @ w["mu.w"] + w["mu.b"]


def action_to_velocity(a: np.ndarray, speed: float) -> np.ndarray:
    """Actor output (..., 2) in [-1, 1] -> velocity command (m/s), norm <= ``speed``: the
    one mapping the twin and the agent use."""
    v = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0) * speed
    s = np.hypot(v[..., 0], v[..., 1])
    f = np.where(s > speed, speed / np.maximum(s, 1e-12), 1.0)
    return v * f[..., None]


# ---------------------------------------------------------------------------- behaviour
class PolicyMode(Behaviour):
    """Agent behaviour ``policy``: the learned actor from ``params["policy"]`` (a path; the
    agent's ``--policy FILE`` flag puts it there; ``mesh.params.PolicyParams``)."""

    _cache: dict = {}      # path -> Actor (one load per process)

    def __init__(self, agent_id: int, rng: np.random.Generator):
        super().__init__(agent_id, rng)
        self.actor: Actor | None = None
        self.tasks: dict[int, tuple[float, float, float]] = {}   # id -> (x, y, service)
        self.done: set[int] = set()
        self.visited = 0
        self.dwell_task: int | None = None
        self.dwell_since = 0.0
        self.ms: list[float] = []
        self.cpu_ms: list[float] = []
        self.decisions = 0
        self.ticks = 0
        self.cmd = (0.0, 0.0)
        self.cpu_total = 0.0
        self.cpu_ticks = 0
        self.bad = 0

    def _load(self, m) -> Actor:
        path = self.params(m, PolicyParams).policy
        if not path:
            raise RuntimeError("mode policy needs params['policy'] (python -m agent --policy FILE)")
        if path not in self._cache:
            self._cache[path] = Actor.load(path)
        return self._cache[path]

    # -- beliefs (the twin's rules)
    def _learn(self, v) -> None:
        sensed = v.sensed.get("tasks") if isinstance(v.sensed, dict) else None
        for t in sensed if isinstance(sensed, list) else []:
            self._add_task(t)
        for n in v.neighbours.values():
            g = n.ext.get("pol") if isinstance(n.ext, dict) else None
            if not isinstance(g, dict):
                continue
            for t in g.get("k", []) if isinstance(g.get("k"), list) else []:
                self._add_task(t)
            for j in g.get("d", []) if isinstance(g.get("d"), list) else []:
                if isinstance(j, int) and not isinstance(j, bool) and 0 <= j < 1 << 20:
                    self.done.add(j)
            bits = g.get("v")
            if isinstance(bits, int) and not isinstance(bits, bool) and 0 <= bits < 1 << (GRID * GRID):
                self.visited |= bits

    def _add_task(self, t) -> None:
        if (isinstance(t, list) and len(t) >= 3 and isinstance(t[0], int)
                and all(isinstance(a, (int, float)) and math.isfinite(a) for a in t[1:4])):
            if t[0] not in self.tasks and len(self.tasks) < MAX_TASKS:
                self.tasks[t[0]] = (float(t[1]), float(t[2]),
                                    float(t[3]) if len(t) > 3 else 0.0)
        else:
            self.bad += 1

    def _dwell(self, v, tol: float, service_default: float) -> None:
        open_ = [j for j in self.tasks if j not in self.done]
        if self.dwell_task is not None:
            j = self.dwell_task
            x, y, s = self.tasks[j]
            service = s if s > 0 else service_default
            if math.hypot(x - v.x, y - v.y) > tol or j in self.done:
                self.dwell_task = None
            elif v.now - self.dwell_since >= service + DONE_MARGIN - 1e-9:
                self.done.add(j)
                self.dwell_task = None
        if self.dwell_task is None:
            best, bj = 0.6 * tol, None
            for j in open_:
                x, y, _ = self.tasks[j]
                d = math.hypot(x - v.x, y - v.y)
                if d < best:
                    best, bj = d, j
            if bj is not None:
                self.dwell_task, self.dwell_since = bj, v.now

    def observation(self, v) -> np.ndarray:
        """This tick's observation (1, OBS_DIM) from the view and the beliefs."""
        m = v.mission
        arena = tuple(m.arena)
        nbrs = v.neighbours.values()
        J = max(1, len(nbrs))
        rel = np.zeros((1, J, 2))
        vel = np.zeros((1, J, 2))
        age = np.zeros((1, J))
        valid = np.zeros((1, J), dtype=bool)
        for k, n in enumerate(nbrs):
            rel[0, k] = (n.x - v.x, n.y - v.y)
            vel[0, k] = (n.vx, n.vy)
            age[0, k] = max(0.0, v.now - n.sent_t)
            valid[0, k] = True
        ids = sorted(self.tasks)
        M = max(1, len(ids))
        txy = np.zeros((1, M, 2))
        topen = np.zeros((1, M), dtype=bool)
        for k, j in enumerate(ids):
            txy[0, k] = self.tasks[j][:2]
            topen[0, k] = j not in self.done
        vis = ((self.visited >> np.arange(GRID * GRID)) & 1).astype(bool)[None]
        n_total = int(self.actor.header.get("n_agents", 12)) if self.actor else 12
        return build_obs(np.array([[v.x, v.y]]), np.array([[v.vx, v.vy]]),
                         np.array([self.id / n_total]), np.asarray(v.scan, dtype=float)[None],
                         rel, vel, age, valid, txy, topen, vis, arena=arena,
                         vmax=float(m.vmax), radio_range=float(self.actor.header["radio_range"]),
                         scan_range=float(v.scan_range))

    def step(self, v: View) -> Decision:
        t0, c0 = time.perf_counter(), time.thread_time()
        m = v.mission
        if self.actor is None:
            self.actor = self._load(m)
        p = self.params(m, PolicyParams)
        tol = p.service_tol
        self._learn(v)
        c = visited_cell(v.x, v.y, tuple(m.arena))
        if c >= 0:
            self.visited |= 1 << c
        self._dwell(v, tol, p.task_service)
        # one decision per ``decide_every`` ticks, the command held between (as trained)
        decided = self.ticks % int(self.actor.header.get("decide_every", 1)) == 0
        if decided:
            obs = self.observation(v)
            a = self.actor.act(obs)[0]
            vx, vy = action_to_velocity(a, float(m.vmax))
            self.cmd = (float(vx), float(vy))
            self.decisions += 1
        self.ticks += 1
        vx, vy = self.cmd
        if math.hypot(vx, vy) > 1e-3:
            self.heading = math.atan2(vy, vx)
        ext = {"pol": {"k": [[j, round(x, 3), round(y, 3), s] for j, (x, y, s) in
                             sorted(self.tasks.items())],
                       "d": sorted(self.done), "v": int(self.visited)}}
        self.cpu_total += time.thread_time() - c0        # every tick: the edge compute budget
        self.cpu_ticks += 1
        if decided and len(self.ms) < 4096:       # beliefs + observation + actor
            self.ms.append((time.perf_counter() - t0) * 1000.0)
            self.cpu_ms.append((time.thread_time() - c0) * 1000.0)
        return Decision(float(vx), float(vy), self.heading, ext)

    def report(self) -> dict:
        """Status ext ``policy``: decisions and their wall / CPU time in this process (ms)."""
        def pct(xs, f):
            return round(xs[min(len(xs) - 1, int(f * len(xs)))], 4)
        ms, cpu = sorted(self.ms), sorted(self.cpu_ms)
        self.ms, self.cpu_ms = [], []
        out = {"decisions": self.decisions, "n_ms": len(ms), "known": len(self.tasks),
               "done": len(self.done), "bad": self.bad,
               "tick_cpu_ms": round(1000.0 * self.cpu_total / max(1, self.cpu_ticks), 4)}
        if ms:
            out.update(ms_p50=pct(ms, 0.5), ms_p99=pct(ms, 0.99), ms_max=round(ms[-1], 4),
                       cpu_p50=pct(cpu, 0.5), cpu_p99=pct(cpu, 0.99))
        return {"policy": out}
