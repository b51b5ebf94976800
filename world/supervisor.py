"""Starts agent processes, watches them, and makes sure none outlives the run.

Each agent is a real OS process (``python -m agent``). Children get PR_SET_PDEATHSIG so they
die with the world even if it is SIGKILLed; on a normal end they get SIGCONT (in case they
were stopped), SIGTERM, and SIGKILL after a grace period.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger("world.supervisor")
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


class Supervisor:
    def __init__(self, argv_for, log_dir: Path | None, python: str = "", nice: int = 0):
        """``argv_for(i)`` gives the agent's command-line flags (after ``-m agent``);
        ``nice`` lowers the agents' CPU priority below the world's, so on an oversubscribed
        machine the simulator keeps real time and the agents (not physics) run late."""
        self.argv_for = argv_for
        self.nice = int(nice)
        self.python = python or sys.executable
        self.log_dir = log_dir
        self.procs: dict[int, subprocess.Popen] = {}
        self.exits: dict[int, list[int]] = {}
        self.stopped: set[int] = set()
        self.pids_ever: list[int] = []
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)

    def _child_setup(self) -> None:
        _die_with_parent()
        if self.nice:
            os.nice(self.nice)

    def spawn(self, i: int) -> int:
        """Start agent ``i`` (must be called from the main thread: PDEATHSIG is per thread)."""
        old = self.procs.get(i)
        if old is not None and old.poll() is None:
            raise RuntimeError(f"agent {i} already running as pid {old.pid}")
        out = subprocess.DEVNULL
        if self.log_dir is not None:
            out = open(self.log_dir / f"agent-{i}.log", "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen([self.python, "-m", "agent", *self.argv_for(i)], stdout=out,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             preexec_fn=self._child_setup, env=env)
        if out is not subprocess.DEVNULL:
            out.close()
        self.procs[i] = p
        self.pids_ever.append(p.pid)
        return p.pid

    def pids(self) -> dict[int, int]:
        return {i: p.pid for i, p in self.procs.items()}

    def signal(self, i: int, sig: int) -> bool:
        p = self.procs.get(i)
        if p is None or p.poll() is not None:
            return False
        os.kill(p.pid, sig)
        if sig == signal.SIGSTOP:
            self.stopped.add(i)
        elif sig == signal.SIGCONT:
            self.stopped.discard(i)
        return True

    def poll(self) -> list[tuple[int, int]]:
        """Agents that exited since the last poll: (id, exit code)."""
        gone = []
        for i, p in list(self.procs.items()):
            rc = p.poll()
            if rc is not None:
                gone.append((i, rc))
                self.exits.setdefault(i, []).append(rc)
                del self.procs[i]
                self.stopped.discard(i)
        for i, rc in gone:
            log.info("agent %d exited with %d", i, rc)
        return gone

    def running(self) -> list[int]:
        return sorted(i for i, p in self.procs.items() if p.poll() is None)

    def shutdown(self, grace: float = 3.0) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                for sig in (signal.SIGCONT, signal.SIGTERM):
                    try:
                        os.kill(p.pid, sig)
                    except ProcessLookupError:
                        pass
        deadline = time.monotonic() + grace
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        self.poll()
