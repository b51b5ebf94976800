"""What a run was for, folded message by message: the mission's phases, its tasks (who
claimed each, who serviced it and when), truth coverage, faults and who went down.

One fold for three readers: the recorder's scene while it writes (``recorder/record.py``),
the live Foxglove server (``recorder/live.py``) and the pictures (``recorder/render.py``).
Each hands ``feed`` the messages of one topic family as field dicts (structurally decoded
from the bus, or read back from the MCAP file's JSON), in the order they arrived. Truth is
judged with the code the world scores with (``mesh.tasks.TaskBoard``,
``mesh.coverage.TruthCoverage``); claims are each agent's last broadcast CBBA path
(``Heartbeat.ext["cbba"]["b"]`` on ``radio/tx``, as the world's radio tap reads them);
phases are what each agent reports in ``Status.ext["phase"]`` (flock, sweep, service);
the consensus phase ends on the mission clock at the scenario's ``flock_s``. Every parameter
is the value the run used, from ArenaInfo's typed config (``mesh.runconfig``; a protocol 2
recording's through recorder/legacy.py).
Pure: no I/O.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from mesh.codec import CodecError
from mesh.coverage import TruthCoverage
from mesh.params import ConsensusScoreParams, CoverageParams, TaskParams
from mesh.roster import Roster
from mesh.runconfig import RunConfig
from mesh.tasks import TaskBoard, able_from, with_kinds
from recorder.legacy import run_config

log = logging.getLogger("recorder.mission")

COVER_MODES = ("cover", "map", "mission")     # the modes the world sweeps truth coverage for
SERVICE_PHASES = ("flock", "sweep", "service")


@dataclass
class _Snap:                         # what TaskBoard.judge reads of a truth tick
    ids: list
    tree: cKDTree | None


@dataclass
class MissionState:
    arena: dict | None = None         # the first world/arena: size, obstacles, tasks, roster
    config: RunConfig | None = None   # its typed config (None: unreadable, said in the log)
    mode: str = ""
    scenario: str = ""
    board: TaskBoard | None = None
    cov: TruthCoverage | None = None
    first_covered: np.ndarray | None = None     # sim s each coverage cell was first swept
    sim_t: float = 0.0                # the last truth tick's sim time
    wall_t: float = 0.0               # ... and its wall time (the world's clock)
    pos: dict = field(default_factory=dict)     # agent -> (x, y) at the last truth tick
    claims: dict = field(default_factory=dict)  # agent -> its last broadcast path
    claim_log: list = field(default_factory=list)   # (sim s, agent, task) first claim of each
    path_log: list = field(default_factory=list)    # (sim s, agent, path) on each change
    phase: dict = field(default_factory=dict)       # agent -> its last reported phase
    phase_log: list = field(default_factory=list)   # (sim s, agent, phase) on each change
    faults: list = field(default_factory=list)      # (sim s, FaultEvent fields)
    alive_log: list = field(default_factory=list)   # (sim s, agent, up?)
    summary: dict | None = None
    changed: set = field(default_factory=set)       # what changed since the last ``take``
    _claimed: set = field(default_factory=set)      # (agent, task) pairs seen claimed
    _serviced_n: int = 0

    # ---------------------------------------------------------------- feeding
    def feed(self, topic: str, f: dict) -> None:
        """One message of ``topic`` (the recording's channel name, e.g. ``/world/truth``)."""
        fn = _FEED.get(topic)
        if fn is not None:
            fn(self, f)

    def take(self) -> set:
        """What changed since the last call (``tasks``, ``coverage``, ``faults``,
        ``arena``, ``phase``), and forget it."""
        out, self.changed = self.changed, set()
        return out

    def _arena(self, f: dict) -> None:
        if self.arena is not None:
            return
        try:
            cfg = run_config(f["config"])
        except (CodecError, KeyError) as e:
            log.warning("world/arena config unreadable (nothing judged): %s", e)
            cfg = None
        self.config = cfg
        # size, obstacles, radio_range and radius are required fields of every ArenaInfo;
        # the layout lists were added after the first recordings (absent there: none)
        self.arena = {"size": f["size"], "obstacles": f["obstacles"],
                      "radio_range": f["radio_range"], "radius": f["radius"],
                      "tasks": f.get("tasks") or [], "starts": f.get("starts") or [],
                      "goals": f.get("goals") or [],
                      "roster": cfg.roster if cfg is not None else Roster()}
        self.changed.add("arena")
        if cfg is None:
            return
        self.mode, self.scenario = cfg.scenario.mode, cfg.scenario.name
        tasks = with_kinds([t for t in self.arena["tasks"] if isinstance(t, (list, tuple))],
                           f.get("task_kinds") or [])
        if tasks:
            tp = cfg.group(TaskParams)
            self.board = TaskBoard(tasks, tp.task_sense_r, tp.service_tol,
                                   able=able_from(cfg.roster))
        if self.mode in COVER_MODES and self.arena["size"][0] > 0:
            cp = cfg.group(CoverageParams)
            self.cov = TruthCoverage(self.arena["size"], self.arena["obstacles"], cp.sensor_r,
                                     cp.cell)
            self.first_covered = np.full(self.cov.covered.shape, np.nan)

    def _truth(self, f: dict) -> None:
        ids = f.get("ids") or []
        self.sim_t = float(f.get("sim_t", 0.0))
        self.wall_t = float(f.get("t", 0.0))
        self.pos = dict(zip(ids, zip(f.get("x") or [], f.get("y") or [])))
        if not ids:
            return
        pos = np.column_stack([f["x"], f["y"]])
        if self.board is not None:
            self.board.judge(_Snap(list(ids), cKDTree(pos)), 1.0 / self.config.run.rate,
                             self.sim_t)
            if len(self.board.serviced) != self._serviced_n:
                self._serviced_n = len(self.board.serviced)
                self.changed.add("tasks")
        if self.cov is not None:
            before = self.cov.covered.sum()
            self.cov.tick(pos, self.sim_t)
            if self.cov.covered.sum() != before:
                new = self.cov.covered & np.isnan(self.first_covered)
                self.first_covered[new] = self.sim_t
                self.changed.add("coverage")

    def _tx(self, f: dict) -> None:
        if self.board is None:
            return
        ext = f.get("ext")
        c = ext.get("cbba") if isinstance(ext, dict) else None
        path = c.get("b") if isinstance(c, dict) else None
        agent = f.get("id")
        if not isinstance(path, list) or not isinstance(agent, int):
            return
        path = [j for j in path if isinstance(j, int) and not isinstance(j, bool)]
        if self.claims.get(agent) != path:
            self.claims[agent] = path
            self.path_log.append((self.sim_t, agent, tuple(path)))
            self.changed.add("tasks")
            for j in path:
                if (agent, j) not in self._claimed:
                    self._claimed.add((agent, j))
                    self.claim_log.append((self.sim_t, agent, j))

    def _status(self, f: dict) -> None:
        ext = f.get("ext")
        ph = ext.get("phase") if isinstance(ext, dict) else None
        agent = f.get("id")
        if isinstance(ph, str) and isinstance(agent, int) and self.phase.get(agent) != ph:
            self.phase[agent] = ph
            self.phase_log.append((self.sim_t, agent, ph))
            self.changed.add("phase")

    def _fault(self, f: dict) -> None:
        self.faults.append((self.sim_at(f.get("t")), f))
        self.changed.add("faults")

    def _alive(self, f: dict) -> None:
        if isinstance(f.get("agent"), int):
            self.alive_log.append((self.sim_t, f["agent"], f.get("event") == "up"))
            self.changed.add("faults")

    def _summary(self, f: dict) -> None:
        if self.summary is None:
            self.summary = f.get("data") or {}

    def sim_at(self, wall) -> float:
        """Sim time of a wall-clock stamp, from the last truth tick (real-time factor 1)."""
        if not isinstance(wall, (int, float)) or not self.wall_t:
            return self.sim_t
        return max(0.0, self.sim_t + min(0.0, float(wall) - self.wall_t))

    # ---------------------------------------------------------------- reading
    @property
    def flock_s(self) -> float | None:
        """End of the consensus phase on the mission clock (the mission only)."""
        if self.mode != "mission":
            return None
        return self.config.group(ConsensusScoreParams).flock_s

    def task_states(self) -> list[dict]:
        """Per task: id, x, y, claimants now, who serviced it and when."""
        if self.board is None:
            return []
        by_task: dict[int, list[int]] = {}
        for a, path in self.claims.items():
            for j in path:
                by_task.setdefault(j, []).append(a)
        out = []
        for j, t in enumerate(self.board.tasks):
            sv = self.board.serviced.get(j)
            out.append({"id": j, "x": float(t[0]), "y": float(t[1]),
                        "claimants": sorted(by_task.get(j, [])),
                        "by": sv[0] if sv else None, "at": sv[1] if sv else None,
                        "double": len(self.board.done_by.get(j, ())) > 1})
        return out

    def covered_fraction(self) -> float | None:
        return self.cov.fraction() if self.cov is not None else None

    def covered_runs(self) -> list[tuple[float, float, float, float]]:
        """The covered cells as rectangles (x0, y0, x1, y1): one per run along each row."""
        if self.cov is None:
            return []
        c = self.cov.cell
        cov = self.cov.covered & self.cov.valid
        out = []
        for r in range(cov.shape[0]):
            row = np.concatenate([[False], cov[r], [False]])
            d = np.flatnonzero(np.diff(row.astype(np.int8)))
            for a, b in zip(d[::2], d[1::2]):
                out.append((a * c, r * c, b * c, (r + 1) * c))
        return out

    def phase_now(self) -> str:
        """The mission's phase as one word: consensus, sweep, service (any agent servicing),
        or the scenario's mode when it has no phases."""
        if self.mode != "mission":
            return self.mode
        if self.sim_t < (self.flock_s or 0.0):
            return "consensus"
        return "service" if "service" in self.phase.values() else "sweep"


_FEED = {"/world/arena": MissionState._arena, "/world/truth": MissionState._truth,
         "/radio/tx": MissionState._tx, "/agent/status": MissionState._status,
         "/faults/event": MissionState._fault, "/alive": MissionState._alive,
         "/world/summary": MissionState._summary}
TOPICS = frozenset(_FEED)


def fault_label(f: dict) -> str:
    kind = str(f.get("kind", "?"))
    phase = f.get("phase", "")
    return kind if phase in ("", "start") else f"{kind} {phase}"
