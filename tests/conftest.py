"""Shared fixtures: free ports, real world/agent processes, and cleanup by pid; what a test
needs from the machine (``need``, ``requires``).

Every process a test starts is in its own process group and is killed (group and pid) when
the test ends, pass or fail; tests then assert that none of the pids is still alive.

Under CI (``SWARM_CI=1``, exported by ``.ci/run``) a missing dependency is a failure naming
it, never a silent skip; elsewhere such a test is skipped with the reason.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import psutil
import pytest

from mesh.procs import free_port, pid_alive  # noqa: F401  (tests import them from here)

ROOT = Path(__file__).resolve().parent.parent
CI = os.environ.get("SWARM_CI") == "1"


def missing(reason: str):
    """This test cannot run here: under CI a failure with ``reason``, elsewhere a skip (also
    at module level)."""
    if CI:
        pytest.fail(f"{reason} (required under CI, SWARM_CI=1)", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


def need(module: str):
    """``import module``, or :func:`missing` naming it (e.g. ``torch = need("torch")``)."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        missing(f"needs {module} ({e})")


def requires(ok: bool, reason: str):
    """Decorator: the test runs where ``ok``; elsewhere it is skipped with ``reason``, and
    under CI it fails with it."""
    if ok:
        return lambda f: f
    if not CI:
        return pytest.mark.skip(reason=reason)

    def fail_instead(f):
        @functools.wraps(f)
        def failing(*a, **kw):
            missing(reason)
        return failing
    return fail_instead


class Procs:
    """Starts real processes and guarantees they are gone afterwards."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []

    def start(self, args: list[str], name: str = "proc", env: dict | None = None,
              **kw) -> subprocess.Popen:
        log = open(self.tmp / f"{name}-{len(self.procs)}.log", "wb")
        p = subprocess.Popen([sys.executable, *args], cwd=kw.pop("cwd", ROOT), stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True, env={**os.environ, **(env or {})}, **kw)
        p.log_path = log.name
        self.procs.append(p)
        return p

    def world(self, *extra: str, port: int | None = None, run: str | None = None,
              summary: Path | None = None) -> tuple[subprocess.Popen, Path, int, str]:
        port = port or free_port()
        run = run or f"t{uuid.uuid4().hex[:8]}"
        summary = summary or self.tmp / f"summary-{run}.json"
        creds = self.tmp / f"creds-{run}"
        secure = [] if "--insecure" in extra else ["--credentials-dir", str(creds)]
        if "--record" not in extra and "--no-record" not in extra:
            extra = (*extra, "--record", str(self.tmp / f"{run}.mcap"))   # not in the repo's runs/
        if "--log-dir" not in extra:
            extra = (*extra, "--log-dir", str(self.tmp / "logs"))
        p = self.start(["-m", "world", "--listen", f"tcp/127.0.0.1:{port}", "--run", run,
                        "--summary", str(summary), "--no-progress", *secure, *extra],
                       name="world")
        p.creds_dir = None if not secure else creds   # <role>.cred files, e.g. observer.cred
        return p, summary, port, run

    @staticmethod
    def cred(world: subprocess.Popen, role: str, timeout: float = 30.0) -> Path:
        """The credentials file of ``role`` (observer, faults, recorder, agent-<i>) of a world
        started by :meth:`world`; waits until the world has written it."""
        path = Path(world.creds_dir) / f"{role}.cred"
        deadline = time.monotonic() + timeout
        while not path.exists():
            if time.monotonic() > deadline or world.poll() is not None:
                raise AssertionError(f"{path} never appeared")
            time.sleep(0.05)
        return path

    def wait(self, p: subprocess.Popen, timeout: float) -> int:
        try:
            return p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            tail = Path(p.log_path).read_text(errors="replace")[-3000:]
            raise AssertionError(f"process {p.args} did not finish in {timeout}s:\n{tail}")

    def log(self, p: subprocess.Popen) -> str:
        return Path(p.log_path).read_text(errors="replace")

    def cleanup(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGCONT)
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 5
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=5)


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.cleanup()


def load_summary(path: Path) -> dict:
    with open(path) as f:
        return json.load(f)


def assert_no_orphans(pids, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    alive = [p for p in pids if pid_alive(p)]
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = [p for p in pids if pid_alive(p)]
    assert not alive, f"processes left behind: {alive}"


def children(pid: int) -> list[int]:
    """The direct children of ``pid`` (raises ``psutil.NoSuchProcess`` if it is gone)."""
    return [c.pid for c in psutil.Process(pid).children()]


def cmdline(pid: int) -> str:
    """``pid``'s command line, words joined by spaces ("" once it has exited)."""
    try:
        return " ".join(psutil.Process(pid).cmdline())
    except psutil.Error:
        return ""


def wait_agent_children(pid: int, n: int, timeout: float = 60.0) -> list[int]:
    """The agent processes the world ``pid`` spawned, once there are ``n`` of them (or what
    there is after ``timeout`` s)."""
    deadline = time.time() + timeout
    kids: list[int] = []
    while time.time() < deadline:
        kids = [p for p in children(pid) if "-m agent" in cmdline(p)]
        if len(kids) == n:
            break
        time.sleep(0.2)
    return kids
