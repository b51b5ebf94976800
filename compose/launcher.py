"""``python -m compose.launcher``: one host's launcher — a Zenoh router for that host's agents,
connected to the world's router, that starts and supervises the host's agent processes.

Agents on the host connect to this local router, so traffic between hosts is one link per
host pair, not one per agent. It obeys the supervisor control protocol every supervisor
shares: ``mesh.messages.Control`` on ``swarm/<run>/control/supervisor`` with op ``kill``
(SIGKILL), ``stop`` (SIGSTOP), ``cont`` (SIGCONT), ``respawn`` (kill, then start again with the
same id; ``args.agent_args`` may add flags), acting only on the agents this host owns.
Agents die with the launcher (PR_SET_PDEATHSIG); its state (pids, exits) is written to a JSON
file so ``compose`` can report and clean up.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import logging
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from mesh.codec import CodecError, Rejections, decode
from mesh.keys import Keys
from mesh.messages import Control
from mesh.transport import add_transport_args, transport_from_args, undeclare_quietly

log = logging.getLogger("compose.launcher")
PR_SET_PDEATHSIG = 1
OPS = ("kill", "stop", "cont", "respawn")
MAX_AGENT_ARGS = 32


def die_with_parent() -> None:
    """preexec_fn: the child gets SIGKILL when its parent dies (set per thread: spawn from
    the main thread only)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def control_actions(msg: Control, owned: set[int]) -> list[tuple[str, int, list[str]]]:
    """Which (op, agent, extra agent args) a control request asks of this host: only ops of
    the protocol and only agents it owns. Pure; raises ``CodecError`` on bad args."""
    if msg.op not in OPS:
        return []
    extra: list[str] = []
    if msg.op == "respawn" and "agent_args" in msg.args:
        extra = msg.args["agent_args"]
        if (not isinstance(extra, list) or len(extra) > MAX_AGENT_ARGS
                or not all(isinstance(a, str) and len(a) <= 256 for a in extra)):
            raise CodecError("type", "args.agent_args must be a list of <= 32 short strings")
    return [(msg.op, i, list(extra)) for i in dict.fromkeys(msg.agents) if i in owned]


class Launcher:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.keys = Keys(args.run)
        self.host = args.host
        self.owned = set(args.agents)
        self.transport = transport_from_args(args, role="router")
        self.agent_ep = self.transport.listen[0]
        self.log_dir = Path(args.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[int, subprocess.Popen] = {}
        self.pids_ever: dict[int, list[int]] = {}
        self.exits: dict[int, list[int]] = {}
        self.actions: list[dict] = []
        self.requests: queue.Queue = queue.Queue()
        self.rejections = Rejections(f"launcher.{self.host}.rejected")
        self.stop_event = threading.Event()
        self.started = time.time()

    # -- zenoh thread: decode and queue; signals and spawns happen on the main thread
    def _on_control(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            msg = decode(sample.payload.to_bytes(), expect=Control, max_id=4096)
            acts = control_actions(msg, self.owned)
        except CodecError as e:
            self.rejections.reject(e, key)
            return
        for a in acts:
            self.requests.put((*a, msg.origin, msg.seq))

    def agent_argv(self, i: int, extra: list[str]) -> list[str]:
        a = self.args
        argv = ["--id", str(i), "--connect", self.agent_ep.replace("0.0.0.0", "127.0.0.1"),
                "--run", a.run, "--seed", str(a.seed), "--rate", str(a.rate)]
        if a.agent_credentials_dir:
            argv += ["--credentials", str(Path(a.agent_credentials_dir) / f"agent-{i}.cred")]
        return argv + list(a.agent_arg) + list(extra)

    def spawn(self, i: int, extra: list[str] = ()) -> int:
        out = open(self.log_dir / f"agent-{i}.log", "ab")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen([self.args.python or sys.executable, "-m", "agent",
                              *self.agent_argv(i, list(extra))],
                             stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             preexec_fn=die_with_parent, env=env)
        out.close()
        self.procs[i] = p
        self.pids_ever.setdefault(i, []).append(p.pid)
        return p.pid

    def _signal(self, i: int, sig: int) -> bool:
        p = self.procs.get(i)
        if p is None or p.poll() is not None:
            return False
        try:
            os.kill(p.pid, sig)
        except ProcessLookupError:
            return False
        return True

    def act(self, op: str, i: int, extra: list[str], origin: str, seq: int) -> None:
        ok = True
        if op == "kill":
            ok = self._signal(i, signal.SIGKILL)
        elif op == "stop":
            ok = self._signal(i, signal.SIGSTOP)
        elif op == "cont":
            ok = self._signal(i, signal.SIGCONT)
        elif op == "respawn":
            p = self.procs.get(i)
            if p is not None and p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
            self._reap()
            self.spawn(i, extra)
        self.actions.append({"op": op, "agent": i, "ok": ok, "origin": origin, "seq": seq,
                             "t": time.time()})
        log.info("%s agent %d (from %s seq %d): %s", op, i, origin, seq, "ok" if ok else "not running")
        self.write_state()

    def _reap(self) -> bool:
        changed = False
        for i, p in list(self.procs.items()):
            rc = p.poll()
            if rc is not None:
                self.exits.setdefault(i, []).append(rc)
                del self.procs[i]
                log.info("agent %d exited with %d", i, rc)
                changed = True
        return changed

    def state(self) -> dict:
        return {"host": self.host, "pid": os.getpid(), "run": self.args.run,
                "router": self.agent_ep, "connect": self.transport.connect,
                "agents": sorted(self.owned), "running": {str(i): p.pid for i, p in self.procs.items()},
                "pids_ever": {str(i): v for i, v in self.pids_ever.items()},
                "exits": {str(i): v for i, v in self.exits.items()},
                "actions": self.actions[-200:], "rejected": self.rejections.snapshot(),
                "started": self.started, "stopped": self.stop_event.is_set()}

    def write_state(self) -> None:
        if not self.args.state:
            return
        tmp = f"{self.args.state}.tmp"
        with open(tmp, "w") as f:
            json.dump(self.state(), f)
        os.replace(tmp, self.args.state)

    def run(self) -> int:
        session = self.transport.open()
        sub = session.declare_subscriber(self.keys.control("supervisor"), self._on_control)
        token = session.liveliness().declare_token(self.keys.host_alive(self.host))
        try:
            for i in sorted(self.owned):
                self.spawn(i)
            self.write_state()
            log.info("host %s: %d agents on %s, router connected to %s", self.host,
                     len(self.owned), self.agent_ep, self.transport.connect)
            while not self.stop_event.is_set():
                try:
                    req = self.requests.get(timeout=0.1)
                except queue.Empty:
                    if self._reap():
                        self.write_state()
                    continue
                self.act(*req)
        finally:
            self.shutdown()
            self.write_state()
            undeclare_quietly((sub, token))
            session.close()
        return 0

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
        self._reap()
        self.stop_event.set()


def parse_ids(text: str) -> list[int]:
    """``"0,1,2"`` or ``"0-5,9"`` -> ids."""
    ids: list[int] = []
    for part in filter(None, text.split(",")):
        lo, sep, hi = part.partition("-")
        ids += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    return ids


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m compose.launcher", description=__doc__.split("\n")[0])
    p.add_argument("--host", required=True, help="this host's name in the plan")
    p.add_argument("--run", required=True)
    p.add_argument("--agents", type=parse_ids, required=True, help="agent ids, e.g. 0-5,9")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=20.0)
    p.add_argument("--python", default="", help="interpreter for agents (default this one)")
    p.add_argument("--log-dir", default=".", help="agent logs go here")
    p.add_argument("--state", default="", help="write the launcher's state JSON here")
    p.add_argument("--agent-arg", action="append", default=[], metavar="ARG")
    p.add_argument("--agent-credentials-dir", default="", metavar="DIR",
                   help="DIR/agent-<i>.cred: each agent's credentials for this host's router "
                        "(which checks them against its --cfg usrpwd dictionary_file)")
    p.add_argument("-v", "--verbose", action="store_true")
    add_transport_args(p, role="router")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format=f"%(asctime)s launcher-{args.host} %(levelname)s %(message)s")
    launcher = Launcher(args)

    def on_signal(signum, frame):
        launcher.stop_event.set()
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return launcher.run()


if __name__ == "__main__":
    sys.exit(main())
