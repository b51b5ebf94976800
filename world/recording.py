"""The world's side of recording: the recorder is up before any agent, and its account ends
up in the summary.

``python -m world`` records by default (``--no-record`` turns it off). At start this starts
``python -m recorder record`` as a child process (it gets SIGTERM if the world dies, so it
still finishes its file), waits for the recorder's first account on ``recorder/stats`` with
this file's path -- it sends it once subscribed; the ``recorder/alive`` token could be another
recorder's -- and only then lets the world spawn agents, so the recording holds every message
of the run (the world publishes the arena, the resolved config and the layout each second:
``ArenaInfo``, for the recording's scene, metadata and re-scoring). At the end, after the
world has published its summary, it stops the recorder with SIGTERM, waits for the file to
be complete, and puts the recorder's final account (messages, missing messages, losses) into
the summary as ``recording``.
No recorder code is imported: the two talk over Zenoh like every other process.

Zero loss needs room on the router's side too: every message reaches the recorder through
the world's router, most of them ``express`` with ``CongestionControl.DROP``, and Zenoh's
default per-link queue (2 batches, 1 ms wait before a drop) drops whole ticks toward the
recorder as soon as the loaded machine stalls the router's sending thread for a moment.
``configure`` gives the router, and the agents the world spawns (``--cfg``), a deeper queue
and a longer wait (``QUEUE``) unless the transport already says otherwise (docs/MILESTONES.md
has what Zenoh's defaults lost).
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import time
from pathlib import Path

from mesh.messages import RecorderStats
from world.plugin import Plugin, Setup

log = logging.getLogger("world.recording")
QUEUE = {"transport/link/tx/queue/size/data": "16",
         "transport/link/tx/queue/congestion_control/drop/wait_before_drop": "10000"}


def default_path(run: str) -> Path:
    return Path("runs") / f"{run}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"


class Recording(Plugin):
    name = "recording"

    def __init__(self, path: str | Path, ready_timeout: float = 30.0, stop_timeout: float = 60.0):
        self.path = Path(path)
        self.ready_timeout = ready_timeout
        self.stop_timeout = stop_timeout
        self.proc: subprocess.Popen | None = None
        self.stats: RecorderStats | None = None
        self.ctx = None

    def configure(self, setup: Setup) -> None:
        for key, value in QUEUE.items():             # before the router opens
            setup.transport_extra.setdefault(key, value)
        setup.agent_flags.append(
            lambda i: [a for k, v in QUEUE.items() for a in ("--cfg", f"{k}:{v}")])

    def _on_stats(self, s: RecorderStats, key: str) -> None:
        if s.path == str(self.path):        # not another recorder on the same run
            self.stats = s

    def start(self, ctx) -> None:
        self.ctx = ctx
        ctx.bus.subscribe(ctx.info.keys.recorder_stats, RecorderStats, self._on_stats)
        argv = [ctx.info.cfg.python or sys.executable, "-m", "recorder", "record",
                "--run", ctx.info.keys.run, "-o", str(self.path),
                *ctx.child_link("recorder")]
        self.proc = ctx.spawn("recorder", argv, term=True)
        print(f"recording to {self.path}", flush=True)
        deadline = time.monotonic() + self.ready_timeout
        while self.stats is None:            # its first account: it is subscribed
            ctx.bus.pump()
            if self.proc.poll() is not None or time.monotonic() > deadline:
                log.warning("recorder not ready (exit code %s); running without a recording",
                            self.proc.poll())
                break
            time.sleep(0.05)

    def finish(self, summary: dict) -> dict:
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
        deadline = time.monotonic() + 1.0
        while not (self.stats is not None and self.stats.final) and time.monotonic() < deadline:
            self.ctx.bus.pump()
            time.sleep(0.02)
        s = self.stats
        if s is not None:
            rec.update({"complete": bool(s.final), "messages": s.messages, "bytes": s.bytes,
                        "file_bytes": s.ext.get("file_bytes"), "gaps": s.gaps, "lost": s.lost,
                        "rejected": s.rejected, "streams": s.ext.get("streams", {})})
        else:
            rec.update({"complete": False, "messages": None, "gaps": None, "lost": None})
        print(f"recorded to {self.path}: {rec.get('messages')} messages, gaps {rec.get('gaps')}, "
              f"lost {rec.get('lost')}", flush=True)
        return {"recording": rec}

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)
