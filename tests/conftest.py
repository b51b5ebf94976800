"""Shared fixtures: free ports, real world/agent processes, and cleanup by pid; what a test
needs from the machine (``need``, ``requires``).

Every process a test starts is in its own process group and is killed (group and pid) when
the test ends, pass or fail; tests then assert that none of the pids is still alive.

Under CI (``SWARM_CI=1``, exported by ``.ci/run``) a missing dependency is a failure naming
it, never a silent skip; elsewhere such a test is skipped with the reason.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import importlib
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import tempfile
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


def cpu_ticks() -> tuple[float, float]:
    """(stolen, all) CPU seconds of this machine so far: "stolen" is the time the hypervisor
    ran something else while this VM's CPUs had work (/proc/stat's steal column)."""
    t = psutil.cpu_times()
    return t.steal, (t.user + t.nice + t.system + t.idle + t.iowait + t.irq + t.softirq
                     + t.steal)


def stolen_since(before: tuple[int, int]) -> float:
    """The fraction of this machine's CPU time the hypervisor took since ``before``."""
    now = cpu_ticks()
    return (now[0] - before[0]) / max(1e-9, now[1] - before[1])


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


# ------------------------------------------------------------------ the suite on two workers
# `python -m pytest -q` runs on two pytest-xdist workers (pyproject.toml: addopts). A test
# that runs real processes (it uses the procs or compose fixture, or is marked real, chaos or
# root) is in one xdist group (--dist loadgroup): one worker runs them one after another, so
# two real swarms never share the machine. The other worker goes on with the pure and
# in-process tests beside it, but at the lowest CPU priority there is (SCHED_IDLE, every
# thread of the worker): it runs only on what the swarm leaves idle, so the swarm's
# processes are scheduled as on an empty box. The real tests' bounds (all tasks serviced,
# 0 collisions, detection within 1.5 s, the recorder's timing against the recording) were
# checked that way: they pass with two SCHED_IDLE busy loops beside them.
# Two kinds still need the whole machine, and the other worker waits while they run (the
# lock below, taken exclusively): a test marked ``quiet``, and the build of a real run that
# several tests read (``shared_run``), which happens inside whichever test asks first.
# ``quiet`` marks a swarm that uses both cores: the dense flock, whose radio p99 bound broke
# with two SCHED_IDLE loops beside it (52 s instead of 33 s); and the tests that fill both
# cores themselves (the crowd with its two hogs, 30 interpreters starting), beside which a
# SCHED_IDLE test would only starve into its own timeouts.
# Leaving SCHED_IDLE again takes root (RLIMIT_NICE), so a suite run without root makes every
# real test quiet: the other worker waits, as it always did before.

ALONE_MARKS = ("real", "chaos", "root")
ALONE_FIXTURES = ("procs", "compose")
IDLE_OK = os.geteuid() == 0 and hasattr(os, "SCHED_IDLE")


def runs_real(item) -> bool:
    """Whether ``item`` runs real processes: the one-after-another group (see above)."""
    return (any(item.get_closest_marker(m) for m in ALONE_MARKS)
            or any(f in getattr(item, "fixturenames", ()) for f in ALONE_FIXTURES))


def needs_quiet(item) -> bool:
    """Whether the other worker waits while ``item`` runs (see above)."""
    return runs_real(item) and (item.get_closest_marker("quiet") is not None or not IDLE_OK)


def set_priority(normal: bool) -> None:
    """Every thread of this process to SCHED_OTHER (``normal``) or SCHED_IDLE; the processes
    a test starts inherit it. A no-op without root (see above)."""
    if not IDLE_OK:
        return
    policy = os.SCHED_OTHER if normal else os.SCHED_IDLE
    for t in psutil.Process().threads():
        try:
            os.sched_setscheduler(t.id, policy, os.sched_param(0))
        except (ProcessLookupError, PermissionError):
            pass                                   # a thread that has just ended


class SuiteLock:
    """A readers-writer lock over one test session's workers (``fcntl.flock`` on two files in
    the session's directory): held exclusively while a test runs alone, shared by every other
    test. The gate, taken briefly on the way in by both kinds, keeps a waiting exclusive
    holder from being starved: while it waits for the shared holders to leave, no new one
    gets in. Locks are taken in one order (gate, then lock), so no two workers deadlock."""

    def __init__(self, directory: str):
        self.file = open(os.path.join(directory, "suite.lock"), "a+")
        self.gate = open(os.path.join(directory, "suite.gate"), "a+")
        self.mode: str | None = None            # None, "shared", "alone"

    def take(self, mode: str) -> None:
        if self.mode == mode:
            return
        self.drop()
        fcntl.flock(self.gate, fcntl.LOCK_EX)
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX if mode == "alone" else fcntl.LOCK_SH)
        finally:
            fcntl.flock(self.gate, fcntl.LOCK_UN)
        self.mode = mode

    def drop(self) -> None:
        if self.mode is not None:
            fcntl.flock(self.file, fcntl.LOCK_UN)
            self.mode = None

    @contextlib.contextmanager
    def alone(self):
        """Run a block alone, at normal priority, from within a test that holds the lock
        shared (a shared run's build, below); back to the test's own mode afterwards."""
        before, idle = self.mode, os.sched_getscheduler(0) == getattr(os, "SCHED_IDLE", None)
        self.take("alone")
        set_priority(True)
        try:
            yield
        finally:
            if before != "alone":
                self.drop()
                if before is not None:
                    self.take(before)
            set_priority(not idle)


class Suite:
    """What a session's workers share: a directory and the lock in it."""

    def __init__(self, directory: str):
        self.dir = Path(directory)
        self.lock = SuiteLock(directory)


SUITE = pytest.StashKey[Suite]()


def pytest_configure(config):
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None:                    # an xdist worker: the controller's dir
        directory = workerinput["swarm_suite_dir"]
    else:
        directory = tempfile.mkdtemp(prefix="swarm-suite-")
        config.stash[SUITE_OWNED] = directory
    config.stash[SUITE] = Suite(directory)


SUITE_OWNED = pytest.StashKey[str]()


def pytest_unconfigure(config):
    directory = config.stash.get(SUITE_OWNED, None)
    if directory is not None:
        shutil.rmtree(directory, ignore_errors=True)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    node.workerinput["swarm_suite_dir"] = node.config.stash[SUITE].dir.as_posix()


def pytest_collection_modifyitems(config, items):
    for item in items:
        if runs_real(item):
            item.add_marker(pytest.mark.xdist_group("alone"))


_THREADS: dict[str, int] = {}


def cores_for(alone: bool) -> None:
    """The kernels' thread pools (numba's, torch's, where loaded) use every core for a test
    that runs alone and one for a test that shares the machine with the other worker: two
    workers' pools competing for two cores cost far more than they give (a twin step then
    waits on a descheduled thread; the PettingZoo API test took 19 s instead of 0.3 s)."""
    numba, torch = sys.modules.get("numba"), sys.modules.get("torch")
    if numba is not None:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS if alone else 1)
    if torch is not None:
        n = _THREADS.setdefault("torch", torch.get_num_threads())
        torch.set_num_threads(n if alone else 1)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    """Outside pytest-timeout's timer: a test's time limit starts once it holds the lock."""
    lock = item.config.stash[SUITE].lock
    quiet, real = needs_quiet(item), runs_real(item)
    lock.take("alone" if quiet else "shared")
    set_priority(real)
    cores_for(quiet)
    try:
        yield
    finally:
        if not (quiet and nextitem is not None and needs_quiet(nextitem)):
            lock.drop()                            # kept across back-to-back quiet tests


@pytest.fixture(scope="session")
def shared_run(request):
    """``shared_run(name, build)``: ``build(directory)`` once per test session, by whichever
    worker asks first, run alone (it starts real processes); every test that asks gets its
    value (picklable; the files it wrote under ``directory`` stay there for the session). A
    failed build fails every test that asks, with the first error."""
    suite = request.config.stash[SUITE]

    def get(name: str, build):
        d = suite.dir / name
        done = d / "value.pickle"
        if not done.exists():
            with suite.lock.alone():
                if not done.exists():
                    d.mkdir(exist_ok=True)
                    try:
                        value = build(d)
                    except (Exception, pytest.fail.Exception, pytest.skip.Exception) as e:
                        kind = "skip" if isinstance(e, pytest.skip.Exception) else "error"
                        _write_atomic(done, (kind, f"{type(e).__name__}: {e}"))
                        raise
                    _write_atomic(done, ("ok", value))
                    return value
        kind, value = pickle.loads(done.read_bytes())
        if kind == "skip":
            pytest.skip(value)
        if kind == "error":
            pytest.fail(f"the shared run {name!r} failed where it was built: {value}",
                        pytrace=False)
        return value
    return get


def _write_atomic(path: Path, value) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(value))
    os.replace(tmp, path)
