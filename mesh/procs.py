"""Process utilities and the supervisor protocol, one home for the world and the compose
host launchers alike (and the tests and benches that start real processes).

The supervisor protocol: a ``Control`` on ``control/supervisor`` asks whoever owns an agent
process to ``kill`` (SIGKILL), ``stop`` (SIGSTOP), ``cont`` (SIGCONT) or ``respawn`` it
(kill, then start it again with the same id, the request's extra agent flags, and always
``--rejoin``: a restarted agent listens before it speaks). ``supervisor_requests`` validates
a request the same way for every owner; ``AgentProcesses`` executes it the same way.
"""

from __future__ import annotations

import ctypes
import gc
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from mesh.codec import CodecError

log = logging.getLogger("mesh.procs")
PR_SET_PDEATHSIG = 1
SUPERVISOR_OPS = ("kill", "stop", "cont", "respawn")
MAX_AGENT_ARGS = 32          # extra flags a respawn may carry
MAX_AGENT_ARG = 64           # characters per flag
REJOIN = "--rejoin"


# ------------------------------------------------------------------ small utilities
def _parent_death_signal(sig: int) -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, sig)
    except OSError:
        pass


def die_with_parent() -> None:
    """preexec_fn: the child gets SIGKILL when its parent dies (set per thread: spawn from
    the main thread only)."""
    _parent_death_signal(signal.SIGKILL)


def term_with_parent() -> None:
    """preexec_fn: the child gets SIGTERM when its parent dies, so it can still finish
    (a recorder closing its file)."""
    _parent_death_signal(signal.SIGTERM)


def stop_on_signals(stop_event) -> None:
    """SIGTERM and SIGINT (Ctrl-C) set ``stop_event``: every process of the swarm ends its
    loop and cleans up (undeclares, closes its session, stops its children) instead of
    dying mid-write with a traceback."""
    def on_signal(signum, frame):
        stop_event.set()
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)


def settle_heap() -> None:
    """Once set up, before the loop: collect what start-up left behind, then freeze the rest
    (the imported modules, the session, the tables) out of the collector's view. A full
    collection over ~50 000 start-up objects costs an agent ~17 ms (more on a busy CPU);
    without the freeze, thirty processes pay it in their first seconds of ticking, the same
    seconds, and the radio's lag peaks there."""
    gc.collect()
    gc.freeze()


def free_port() -> int:
    """A TCP port free on loopback now (for tests, benches, private routers)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pid_alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


# ------------------------------------------------------------------ the protocol
def supervisor_requests(msg, owned) -> list[tuple[str, int, list[str]]]:
    """Which (op, agent, extra agent flags) a ``control/supervisor`` request asks of an owner
    of the agents ``owned``: only the protocol's ops, only owned agents, each once. Pure;
    raises ``CodecError`` for an unknown op or bad respawn flags."""
    if msg.op not in SUPERVISOR_OPS:
        raise CodecError("range", f"control op {msg.op!r}; known: {', '.join(SUPERVISOR_OPS)}")
    extra: list[str] = []
    if msg.op == "respawn" and "agent_args" in msg.args:
        extra = msg.args["agent_args"]
        if (not isinstance(extra, list) or len(extra) > MAX_AGENT_ARGS
                or not all(isinstance(a, str) and len(a) <= MAX_AGENT_ARG for a in extra)):
            raise CodecError("type", f"args.agent_args must be a list of <= {MAX_AGENT_ARGS} "
                                     f"strings of <= {MAX_AGENT_ARG} characters")
    return [(msg.op, i, list(extra)) for i in dict.fromkeys(msg.agents) if i in owned]


def respawn_flags(extra: list[str]) -> list[str]:
    """The flags a respawned agent gets: the request's, and always ``--rejoin``."""
    return [*extra, *([] if REJOIN in extra else [REJOIN])]


class AgentProcesses:
    """Starts ``python -m agent`` processes, executes supervisor requests on them, and makes
    sure none outlives its owner.

    ``argv_for(i)`` gives agent ``i``'s flags (after ``-m agent``); ``nice`` lowers the
    agents' CPU priority below the owner's. Children get PR_SET_PDEATHSIG; on ``shutdown``
    they get SIGCONT (in case they were stopped), SIGTERM, and SIGKILL after a grace period.
    Call every method from the main thread (PDEATHSIG is per thread)."""

    def __init__(self, argv_for, log_dir: Path | None, python: str = "", nice: int = 0,
                 quota=None):
        self.argv_for = argv_for
        self.nice = int(nice)
        self.quota = quota          # mesh.cpuquota.CpuQuota: each agent in its own CPU budget
        self.python = python or sys.executable
        self.log_dir = log_dir
        self.procs: dict[int, subprocess.Popen] = {}
        self.exits: dict[int, list[int]] = {}
        self.stopped: set[int] = set()
        self.pids_ever: list[int] = []
        self.pids_by_agent: dict[int, list[int]] = {}
        self.extra: dict[int, list[str]] = {}          # flags of the last respawn, per agent
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)

    def _child_setup(self, join=None) -> None:
        die_with_parent()
        if self.nice:
            os.nice(self.nice)
        if join is not None:
            join()

    def spawn(self, i: int) -> int:
        old = self.procs.get(i)
        if old is not None and old.poll() is None:
            raise RuntimeError(f"agent {i} already running as pid {old.pid}")
        out = subprocess.DEVNULL
        if self.log_dir is not None:
            out = open(self.log_dir / f"agent-{i}.log", "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        join = self.quota.joiner(i) if self.quota is not None else None
        p = subprocess.Popen([self.python, "-m", "agent", *self.argv_for(i),
                              *self.extra.get(i, [])],
                             stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             preexec_fn=lambda: self._child_setup(join), env=env)
        if out is not subprocess.DEVNULL:
            out.close()
        self.procs[i] = p
        self.pids_ever.append(p.pid)
        self.pids_by_agent.setdefault(i, []).append(p.pid)
        return p.pid

    def pids(self) -> dict[int, int]:
        return {i: p.pid for i, p in self.procs.items()}

    def signal(self, i: int, sig: int) -> bool:
        p = self.procs.get(i)
        if p is None or p.poll() is not None:
            return False
        try:
            os.kill(p.pid, sig)
        except ProcessLookupError:
            return False
        if sig == signal.SIGSTOP:
            self.stopped.add(i)
        elif sig == signal.SIGCONT:
            self.stopped.discard(i)
        return True

    def execute(self, op: str, i: int, extra: list[str]) -> bool:
        """One supervisor request on agent ``i`` (validated by ``supervisor_requests``)."""
        if op == "kill":
            return self.signal(i, signal.SIGKILL)
        if op == "stop":
            return self.signal(i, signal.SIGSTOP)
        if op == "cont":
            return self.signal(i, signal.SIGCONT)
        p = self.procs.get(i)                           # respawn
        if p is not None and p.poll() is None:
            self.signal(i, signal.SIGCONT)
            self.signal(i, signal.SIGKILL)
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                return False
        self.poll()
        self.extra[i] = respawn_flags(extra)
        self.spawn(i)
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
        if self.quota is not None:
            self.quota.remove()
