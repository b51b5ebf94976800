"""``python -m compose.launcher``: one host's launcher — a Zenoh router for that host's agents,
connected to the world's router, that starts and supervises the host's agent processes.

Agents on the host connect to this local router, so traffic between hosts is one link per
host pair, not one per agent. It obeys the supervisor control protocol every supervisor
shares: ``mesh.messages.Control`` on ``swarm/<run>/control/supervisor`` with op ``kill``
(SIGKILL), ``stop`` (SIGSTOP), ``cont`` (SIGCONT), ``respawn`` (kill, then start again with the
same id; ``args.agent_args`` may add flags, and a respawned agent always gets ``--rejoin``),
acting only on the agents this host owns: the world's own supervisor runs the very same
protocol (mesh/procs.py). Agents die with the launcher (PR_SET_PDEATHSIG); its state (pids,
exits) is written to a JSON file so ``compose`` can report and clean up.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import queue
import sys
import threading
import time
from pathlib import Path

import zenoh

from mesh.codec import CodecError, Rejections, take
from mesh.keys import Keys
from mesh.messages import Control
from mesh.procs import AgentProcesses, stop_on_signals, supervisor_requests
from mesh.transport import add_transport_args, transport_from_args, undeclare_quietly

log = logging.getLogger("compose.launcher")
class Launcher:
    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.keys = Keys(args.run)
        self.host = args.host
        self.owned = set(args.agents)
        self.transport = transport_from_args(args, role="router")
        self.agent_ep = self.transport.listen[0]
        self.log_dir = Path(args.log_dir)
        self.agents = AgentProcesses(self.agent_argv, self.log_dir, args.python)
        self.actions: list[dict] = []
        self.requests: queue.Queue = queue.Queue()
        self.rejections = Rejections(f"launcher.{self.host}.rejected")
        self.stop_event = threading.Event()
        self.started = time.time()

    # -- zenoh thread: decode and queue; signals and spawns happen on the main thread
    def _on_control(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        msg = take(sample.payload.to_bytes(), Control, self.rejections, key, max_id=4096)
        if msg is None:
            return
        try:
            acts = supervisor_requests(msg, self.owned)
        except CodecError as e:
            self.rejections.reject(e, key)
            return
        for a in acts:
            self.requests.put((*a, msg.origin, msg.seq))

    def agent_argv(self, i: int) -> list[str]:
        a = self.args
        argv = ["--id", str(i), "--connect", self.agent_ep.replace("0.0.0.0", "127.0.0.1"),
                "--run", a.run, "--seed", str(a.seed), "--rate", str(a.rate)]
        if a.agent_credentials_dir:
            argv += ["--credentials", str(Path(a.agent_credentials_dir) / f"agent-{i}.cred")]
        return argv + list(a.agent_arg)

    def act(self, op: str, i: int, extra: list[str], origin: str, seq: int) -> None:
        ok = self.agents.execute(op, i, extra)
        self.actions.append({"op": op, "agent": i, "ok": ok, "origin": origin, "seq": seq,
                             "t": time.time()})
        log.info("%s agent %d (from %s seq %d): %s", op, i, origin, seq, "ok" if ok else "not running")
        self.write_state()

    def state(self) -> dict:
        return {"host": self.host, "pid": os.getpid(), "run": self.args.run,
                "router": self.agent_ep, "connect": self.transport.connect,
                "agents": sorted(self.owned),
                "running": {str(i): p for i, p in self.agents.pids().items()},
                "pids_ever": {str(i): v for i, v in self.agents.pids_by_agent.items()},
                "exits": {str(i): v for i, v in self.agents.exits.items()},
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
                self.agents.spawn(i)
            self.write_state()
            log.info("host %s: %d agents on %s, router connected to %s", self.host,
                     len(self.owned), self.agent_ep, self.transport.connect)
            while not self.stop_event.is_set():
                try:
                    req = self.requests.get(timeout=0.1)
                except queue.Empty:
                    if self.agents.poll():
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
        self.agents.shutdown(grace)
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

    stop_on_signals(launcher.stop_event)
    return launcher.run()


if __name__ == "__main__":
    sys.exit(main())
