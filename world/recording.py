"""The world's side of recording: the recorder is up before any agent, and its account ends
up in the summary.

``python -m world`` records by default (``--no-record`` turns it off). At start this starts
``python -m recorder record`` as a child process (it gets SIGTERM if the world dies, so it
still finishes its file), waits for the recorder's first account on ``recorder/stats`` with
this file's path -- it sends it once subscribed; the ``recorder/alive`` token could be another
recorder's -- and only then lets the world spawn agents, so the recording holds every message
of the run. Each second it publishes the arena, the resolved config and the layout (starts,
goals, tasks: ``ArenaInfo``) for the recording's scene, metadata and re-scoring. At the end,
after the world has published its summary, it stops the recorder with SIGTERM, waits for the
file to be complete, and puts the recorder's final account (messages, missing messages,
losses) into the summary as ``recording``.
No recorder code is imported: the two talk over Zenoh like every other process.

Zero loss needs room on the router's side too: every message reaches the recorder through
the world's router, most of them ``express`` with ``CongestionControl.DROP``, and Zenoh's
default per-link queue (2 batches, 1 ms wait before a drop) drops whole ticks toward the
recorder as soon as the loaded machine stalls the router's sending thread for a moment.
``attach`` gives the router, and the agents the world spawns (``--cfg``), a deeper queue and
a longer wait (``QUEUE``) unless the transport already says otherwise. Measured on the
loaded 2-CPU box, 12 agents, 15 s: 49-106 gaps (real loss) with Zenoh's defaults, 0-1 with
these.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from mesh.codec import CodecError, decode, encode
from mesh.messages import ArenaInfo, RecorderStats

log = logging.getLogger("world.recording")
PR_SET_PDEATHSIG = 1
ARENA_EVERY = 1.0       # s
QUEUE = {"transport/link/tx/queue/size/data": "16",
                "transport/link/tx/queue/congestion_control/drop/wait_before_drop": "10000"}


def default_path(run: str) -> Path:
    return Path("runs") / f"{run}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"


def _term_with_parent() -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Recording:
    def __init__(self, path: str | Path, ready_timeout: float = 30.0, stop_timeout: float = 60.0):
        self.path = Path(path)
        self.ready_timeout = ready_timeout
        self.stop_timeout = stop_timeout
        self.proc: subprocess.Popen | None = None
        self.stats: RecorderStats | None = None
        self._ready = threading.Event()
        self._final = threading.Event()
        self._last_arena = 0.0
        self._subs: list = []

    def attach(self, world) -> "Recording":
        for key, value in QUEUE.items():             # before world.run() opens the router
            world.transport.extra.setdefault(key, value)
        world.agent_argv_extra.append(
            lambda i: [a for k, v in QUEUE.items() for a in ("--cfg", f"{k}:{v}")])
        world.on_start.append(self.start)
        world.hooks_tick.append(self.tick)
        world.on_end.append(self.stop)
        return self

    # -- zenoh callbacks
    def _on_stats(self, sample: zenoh.Sample) -> None:
        try:
            s = decode(sample.payload.to_bytes(), expect=RecorderStats)
        except CodecError as e:
            log.warning("bad recorder stats: %s", e)
            return
        if s.path != str(self.path):        # another recorder on the same run
            return
        self.stats = s
        self._ready.set()                   # our recorder is subscribed
        if s.final:
            self._final.set()

    def _arena(self, world) -> None:
        cfg = json.loads(json.dumps(world.resolved_config(), default=str))
        sc = world.sc
        msg = ArenaInfo(t=time.time(), size=[float(v) for v in sc.arena],
                        obstacles=[[[float(a), float(b)] for a, b in poly]
                                   for poly in sc.obstacles],
                        radio_range=float(world.radio_cfg.range), radius=float(world.phys.radius),
                        config=cfg,
                        starts=[[float(x), float(y)] for x, y in world.spawn],
                        goals=[[float(g[0]), float(g[1])] if g is not None else None
                               for g in world.goals] if world.goals else [],
                        tasks=[[float(v) for v in t[:3]] for t in world.tasks])
        try:
            world.session.put(world.keys.arena, encode(msg))
        except zenoh.ZError as e:
            log.warning("arena not published: %s", e)

    # -- hooks
    def start(self, world) -> None:
        keys, session = world.keys, world.session
        self._subs = [session.declare_subscriber(keys.recorder_stats, self._on_stats)]
        log_dir = getattr(world.supervisor, "log_dir", None)
        out = open(Path(log_dir) / "recorder.log", "ab") if log_dir else subprocess.DEVNULL
        argv = [world.cfg.python or sys.executable, "-m", "recorder", "record", "--run", keys.run,
                "-o", str(self.path), *world.child_link("recorder")]
        self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, preexec_fn=_term_with_parent,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        if out is not subprocess.DEVNULL:
            out.close()
        print(f"recording to {self.path}", flush=True)
        deadline = time.monotonic() + self.ready_timeout
        while not self._ready.wait(0.05):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                log.warning("recorder not ready (exit code %s); running without a recording",
                            self.proc.poll())
                break
        self._arena(world)
        self._last_arena = time.monotonic()

    def tick(self, world, snap) -> None:
        if time.monotonic() - self._last_arena >= ARENA_EVERY:
            self._arena(world)
            self._last_arena = time.monotonic()

    def stop(self, world, summary: dict) -> None:
        rec = {"path": str(self.path), "pid": self.proc.pid if self.proc else None}
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                rec["exit_code"] = self.proc.wait(timeout=self.stop_timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                rec["exit_code"] = self.proc.wait(timeout=5)
                log.warning("recorder did not finish in %.0f s: killed", self.stop_timeout)
        elif self.proc is not None:
            rec["exit_code"] = self.proc.poll()
        self._final.wait(1.0)
        s = self.stats
        if s is not None:
            rec.update({"complete": bool(s.final), "messages": s.messages, "bytes": s.bytes,
                        "file_bytes": s.ext.get("file_bytes"), "gaps": s.gaps, "lost": s.lost,
                        "rejected": s.rejected, "streams": s.ext.get("streams", {})})
        else:
            rec.update({"complete": False, "messages": None, "gaps": None, "lost": None})
        for sub in self._subs:
            try:
                sub.undeclare()
            except zenoh.ZError:
                pass
        summary["recording"] = rec
        print(f"recorded to {self.path}: {rec.get('messages')} messages, gaps {rec.get('gaps')}, "
              f"lost {rec.get('lost')}", flush=True)
