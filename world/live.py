"""The world's side of watching a run live in Foxglove: ``--live [PORT]`` starts
``python -m recorder live`` for this run, as its own process (read-only ``observer``
credentials on a secure bus), before any agent, and stops it at the end.

The live process builds the same scene the recording holds (recorder/scene.py) and serves
it over Foxglove's WebSocket protocol (foxglove-sdk); no recorder code is imported here:
the two talk over Zenoh like every other process. The world waits until the port accepts
connections (or gives up after ``ready_timeout`` and runs without it), then prints where to
point Foxglove.
"""

from __future__ import annotations

import logging
import signal
import socket
import subprocess
import sys
import time

from world.plugin import Plugin

log = logging.getLogger("world.live")


class Live(Plugin):
    name = "live"

    def __init__(self, port: int, host: str = "127.0.0.1", ready_timeout: float = 30.0):
        self.port = port
        self.host = host
        self.ready_timeout = ready_timeout
        self.proc: subprocess.Popen | None = None

    def _listening(self) -> bool:
        try:
            with socket.create_connection((self.host, self.port), timeout=0.5):
                return True
        except OSError:
            return False

    def start(self, ctx) -> None:
        argv = [ctx.info.cfg.python or sys.executable, "-m", "recorder", "live",
                "--run", ctx.info.keys.run, "--port", str(self.port), "--host", self.host,
                *ctx.child_link("observer")]
        self.proc = ctx.spawn("live", argv, term=True)
        deadline = time.monotonic() + self.ready_timeout
        while not self._listening():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                log.warning("live view not up (exit code %s); running without it",
                            self.proc.poll())
                print("live view failed to start (pip install -e '.[live]' for foxglove-sdk; "
                      "see the run's live.log)", flush=True)
                return
            time.sleep(0.1)
        print(f"live in Foxglove: Open connection > Foxglove WebSocket > "
              f"ws://{self.host}:{self.port}", flush=True)

    def finish(self, summary: dict) -> dict:
        self.stop()
        return {}

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
