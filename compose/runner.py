"""The imperative shell of ``compose``: bring a plan up in dependency order, watch it, bring
it down with nothing left behind, and keep a run's state in ``runs/compose/<name>/state.json``
so a detached run can be inspected (``ps``, ``logs``) and stopped (``down``) later.

Order of ``up``: namespaces -> world (the router; it starts the recorder and the faults
process itself, the recorder before any agent) -> monitor (waits until the router answers)
-> link shapers -> host launchers (which start the agents) -> every agent's liveliness seen.
Any failure stops what was started and deletes the namespaces.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

from compose import netns, tlsgen
from compose.plan import Plan
from mesh.procs import die_with_parent, free_port, pid_alive, stop_on_signals
from compose.specs import (Runtime, Spec, copy_argv, host_argv, kill_argv, process_specs,
                           ssh_cat_argv, ssh_rm_argv)

# where runs keep their state, logs and summaries (tests point it at a temp dir)
RUNS = Path(os.environ.get("SWARM_COMPOSE_DIR", str(Path("runs") / "compose")))


class UpError(RuntimeError):
    pass




def state_path(name: str) -> Path:
    return RUNS / name / "state.json"


def load_state(name: str) -> dict | None:
    p = state_path(name)
    if not p.exists():
        return None
    with open(p) as f:
        return json.load(f)


def save_state(state: dict) -> None:
    p = state_path(state["name"])
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(".tmp")
    with open(tmp, "w") as f:
        json.dump(state, f, indent=1)
    os.replace(tmp, p)


def make_runtime(plan: Plan, run_dir: Path, prefix: str | None = None) -> Runtime:
    rt = Runtime(prefix=prefix or f"swc-{uuid.uuid4().hex[:6]}", run_dir=str(run_dir.resolve()),
                 python=sys.executable)
    if not plan.world_port:
        rt.ports["world"] = free_port()
    for h in plan.agent_hosts():
        if not h.router_port:
            rt.ports[h.name] = free_port()
    if plan.tls:
        rt.tls_dir = str(run_dir.resolve() / "tls")
    return rt


class Up:
    """One ``up``: starts the processes of a plan and tracks them."""

    def __init__(self, plan: Plan, detach: bool = False, summary: str | None = None,
                 out=sys.stderr):
        self.plan = plan
        self.detach = detach
        self.summary_path = summary
        self.out = out
        self.run_dir = RUNS / plan.name
        self.procs: dict[str, subprocess.Popen] = {}
        self.remote_pids: dict[str, int] = {}
        self.alive: set[int] = set()
        self.hosts_up: set[str] = set()
        self.events: list[dict] = []
        self.connected = threading.Event()
        self.all_alive = threading.Event()
        self.telemetry: dict | None = None
        self._lock = threading.Lock()
        self.t0 = time.monotonic()
        self.timing: dict[str, float] = {}

    def say(self, msg: str) -> None:
        print(f"[compose] {msg}", file=self.out, flush=True)

    # ---------------------------------------------------------------- state
    def state(self) -> dict:
        return {"name": self.plan.name, "source": self.plan.source, "run": self.plan.run,
                "prefix": self.rt.prefix, "backend": self.plan.backend,
                "run_dir": self.rt.run_dir, "detached": self.detach,
                "summary": self.summary_path, "started": self.started_wall,
                "plan": self.plan.to_dict(),
                "namespaces": [netns.ns_name(self.rt.prefix, h) for h in self.plan.hosts]
                + [netns.switch_name(self.rt.prefix)] if self.plan.backend == "netns" else [],
                "procs": [{"name": s.name, "host": s.host, "argv": host_argv(self.plan, self.rt, s),
                           "pid": self.procs[s.name].pid if s.name in self.procs else None,
                           "remote_pid": self.remote_pids.get(s.name), "log": s.log}
                          for s in self.specs],
                "timing": self.timing}

    # ---------------------------------------------------------------- starting
    def start(self, spec: Spec) -> subprocess.Popen:
        h = self.plan.hosts[spec.host]
        for remote, local in spec.files.items():       # ssh: secrets via stdin, mode 0600
            argv, src = copy_argv(h, remote, local)
            with open(src, "rb") as f:
                subprocess.run(argv, stdin=f, check=True, timeout=30, capture_output=True)
        argv = host_argv(self.plan, self.rt, spec)
        Path(spec.log).parent.mkdir(parents=True, exist_ok=True)
        log = open(spec.log, "ab")
        piped = spec.name == "monitor" or h.backend == "ssh"
        p = subprocess.Popen(argv, stdout=subprocess.PIPE if piped else log,
                             stderr=log if piped else subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True,
                             preexec_fn=None if self.detach else die_with_parent,
                             env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.procs[spec.name] = p
        if piped:
            threading.Thread(target=self._read, args=(spec, p, log), daemon=True).start()
        else:
            log.close()
        save_state(self.state())
        return p

    def _read(self, spec: Spec, p: subprocess.Popen, log) -> None:
        for raw in p.stdout:
            log.write(raw)
            log.flush()
            line = raw.decode(errors="replace").strip()
            if line.startswith("SWC_PID "):
                self.remote_pids[spec.name] = int(line.split()[1])
                continue
            if spec.name == "monitor" and line.startswith("{"):
                try:
                    self._on_event(json.loads(line))
                except (ValueError, KeyError, TypeError):
                    pass
        log.close()

    def _on_event(self, ev: dict) -> None:
        kind = ev.get("ev")
        with self._lock:
            if kind == "connected":
                self.connected.set()
            elif kind == "alive":
                i = int(ev["agent"])
                (self.alive.add if ev["up"] else self.alive.discard)(i)
                self.events.append(ev)
                if len(self.alive) >= self.plan.n_agents:
                    self.all_alive.set()
            elif kind == "host":
                (self.hosts_up.add if ev["up"] else self.hosts_up.discard)(ev["host"])
            elif kind == "telemetry":
                self.telemetry = ev

    def _wait(self, event: threading.Event, timeout: float, what: str, watch: list[str]) -> None:
        deadline = time.monotonic() + timeout
        while not event.wait(0.05):
            for name in watch:
                p = self.procs.get(name)
                if p is not None and p.poll() is not None:
                    raise UpError(f"{name} exited with {p.returncode} while waiting for {what}:\n"
                                  f"{tail(self.spec(name).log)}")
            if time.monotonic() > deadline:
                raise UpError(f"timed out after {timeout:.0f} s waiting for {what}")

    def share_credentials(self, timeout: float = 30.0) -> None:
        """Wait for the world to generate the run's credentials, then give each host its
        share (its router's, its agents' and a dictionary of just those) in its own run
        dir, mode 0600. Secrets go in files, never on command lines."""
        plan = self.plan
        src = Path(self.rt.run_dir) / "hosts" / plan.world_host / "creds"
        need = ["users.txt", "observer.cred", "router.cred"] + [f"agent-{i}.cred"
                                                                 for i in range(plan.n_agents)]
        deadline = time.monotonic() + timeout
        while not all((src / f).exists() and (src / f).stat().st_size for f in need):
            world = self.procs["world"]
            if world.poll() is not None:
                raise UpError(f"world exited with {world.returncode}:\n{tail(self.spec('world').log)}")
            if time.monotonic() > deadline:
                raise UpError(f"the world wrote no credentials in {src} within {timeout:.0f} s")
            time.sleep(0.05)
        time.sleep(0.05)       # the last file may still be being written
        users = dict(line.split(":", 1) for line in (src / "users.txt").read_text().splitlines()
                     if ":" in line)
        for h in plan.hosts.values():
            if h.name == plan.world_host:
                continue
            dst = Path(self.rt.run_dir) / "hosts" / h.name / "creds"
            dst.mkdir(parents=True, exist_ok=True)
            os.chmod(dst, 0o700)
            files = {"router.cred": (src / "router.cred").read_text(),
                     "users.txt": "".join(f"agent-{i}:{users[f'agent-{i}']}\n" for i in h.agents)}
            for i in h.agents:
                files[f"agent-{i}.cred"] = (src / f"agent-{i}.cred").read_text()
            for name, text in files.items():
                fd = os.open(dst / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                with os.fdopen(fd, "w") as f:
                    f.write(text)

    def spec(self, name: str) -> Spec:
        return next(s for s in self.specs if s.name == name)

    def up(self) -> int:
        plan = self.plan
        old = load_state(plan.name)
        if old and any(pid_alive(p["pid"]) for p in old.get("procs", []) if p.get("pid")):
            raise UpError(f"a run named {plan.name!r} is already up (runs/compose/{plan.name}); "
                          f"`python -m compose down` it first, or give another --name")
        if self.run_dir.exists():
            shutil.rmtree(self.run_dir, ignore_errors=True)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.rt = make_runtime(plan, self.run_dir)
        self.specs = process_specs(plan, self.rt)
        self.started_wall = time.time()
        for h in plan.hosts.values():
            if h.backend != "ssh":
                Path(self.rt.run_dir, "hosts", h.name, "agents").mkdir(parents=True, exist_ok=True)
        save_state(self.state())
        try:
            if plan.tls:
                tlsgen.make_certs(self.rt.tls_dir, plan.hosts[plan.world_host].address)
            if plan.backend == "netns":
                self.say(f"creating namespaces {self.rt.prefix}-{{{','.join(plan.hosts)},sw}}")
                self.rt.netem = netns.netem_available(self.rt.prefix)
                self.specs = process_specs(plan, self.rt)
                self.timing["shaping"] = "netem" if self.rt.netem else "tbf+compose.shaper"
                if any(h.link.shaped for h in plan.hosts.values()) and not self.rt.netem:
                    self.say("this kernel has no tc netem: link delay/jitter by compose.shaper "
                             "relays, rate by tbf")
                try:
                    netns.apply(plan, self.rt.prefix, self.rt.netem)
                except ValueError as e:
                    raise UpError(str(e)) from None
            self.say(f"starting world on {plan.world_host}")
            self.start(self.spec("world"))
            if not plan.insecure:
                self.share_credentials()
            self.start(self.spec("monitor"))
            self._wait(self.connected, 30.0, "the world's router", ["world", "monitor"])
            self.timing["world_listening_s"] = round(time.monotonic() - self.t0, 3)
            for s in self.specs:
                if s.name.startswith("shaper-"):
                    self.start(s)
            t_launch = time.monotonic()
            launchers = [s.name for s in self.specs if s.name.startswith("launcher-")]
            for name in launchers:
                self.start(self.spec(name))
            self.say(f"started {len(launchers)} host launcher(s); waiting for "
                     f"{plan.n_agents} agents")
            self._wait(self.all_alive, plan.start_timeout, f"{plan.n_agents} agents' liveliness",
                       ["world", "monitor", *launchers])
            self.timing["agents_alive_s"] = round(time.monotonic() - t_launch, 3)
            self.timing["up_s"] = round(time.monotonic() - self.t0, 3)
            self.say(f"all {plan.n_agents} agents alive {self.timing['agents_alive_s']:.2f} s "
                     f"after the launchers started ({self.timing['up_s']:.2f} s after up)")
            save_state(self.state())
        except BaseException as e:
            self.say(f"up failed: {e}" if not isinstance(e, KeyboardInterrupt) else "interrupted")
            down(plan.name, out=self.out, quiet=True)
            return 1 if not isinstance(e, KeyboardInterrupt) else 130
        if self.detach:
            if "monitor" in self.procs:
                self.procs["monitor"].terminate()
            self.say(f"up (detached): `python -m compose ps {plan.source}`; "
                     f"`python -m compose down {plan.source}`")
            return 0
        return self.foreground()

    def foreground(self) -> int:
        world = self.procs["world"]
        stop = threading.Event()
        stop_on_signals(stop)
        last = 0.0
        while world.poll() is None and not stop.is_set():
            time.sleep(0.2)
            t = self.telemetry
            if t and time.monotonic() - last > 5.0:
                self.say(f"t={t['sim_t']:.1f}s order={t['order']:.3f} alive={t['alive']}/"
                         f"{self.plan.n_agents} degree={t['degree']:.1f}")
                last = time.monotonic()
        if stop.is_set():
            self.say("stopping")
        summary = down(self.plan.name, out=self.out, quiet=True)
        if summary is not None:
            op = summary.get("order_parameter", {})
            self.say(f"order final {op.get('final')} steady {op.get('steady_mean')}; "
                     f"agents alive at end {summary.get('agents_alive_end')}")
        return 0 if summary is not None else 1


def tail(path: str, n: int = 3000) -> str:
    try:
        return Path(path).read_text(errors="replace")[-n:]
    except OSError:
        return "(no log)"


def _signal_proc(state: dict, p: dict, sig: int) -> None:
    host = state["plan"]["hosts"][p["host"]]
    if host["backend"] == "ssh" and p.get("remote_pid"):
        from compose.plan import Host
        h = Host(**{k: v for k, v in host.items() if k != "link"})
        subprocess.run(kill_argv(h, p["remote_pid"], signal.Signals(sig).name[3:]),
                       capture_output=True, timeout=15)
    if p.get("pid") and pid_alive(p["pid"]):
        try:
            os.kill(p["pid"], sig)
        except ProcessLookupError:
            pass


def _wait_gone(pids: list[int], timeout: float) -> list[int]:
    deadline = time.monotonic() + timeout
    left = [p for p in pids if pid_alive(p)]
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = [p for p in left if pid_alive(p)]
    return left


def launcher_states(state: dict) -> dict[str, dict]:
    out = {}
    for h in state["plan"]["hosts"].values():
        f = Path(state["run_dir"]) / "hosts" / h["name"] / "launcher.json"
        if f.exists():
            try:
                out[h["name"]] = json.loads(f.read_text())
            except ValueError:
                pass
    return out


def down(name: str, out=sys.stderr, quiet: bool = False) -> dict | None:
    """Stop everything of a run: the world first (it writes its summary), then faults,
    recorder, launchers (they stop their agents), the monitor; kill whatever is left, delete
    the namespaces. Returns the compose summary (None if the world wrote none)."""
    state = load_state(name)
    if state is None:
        print(f"[compose] no run named {name!r} (nothing in {RUNS / name})", file=out)
        return None
    procs = {p["name"]: p for p in state["procs"]}
    order = ["world", "faults", "recorder"] + sorted(n for n in procs if n.startswith("launcher-")) \
        + sorted(n for n in procs if n.startswith("shaper-")) + ["monitor"]
    for n in order:
        p = procs.get(n)
        if p is None or not p.get("pid"):
            continue
        _signal_proc(state, p, signal.SIGTERM)
        if n == "world":
            _wait_gone([p["pid"]], 15.0)
    pids = [p["pid"] for p in procs.values() if p.get("pid")]
    agents = [pid for ls in launcher_states(state).values()
              for v in ls.get("pids_ever", {}).values() for pid in v]
    left = _wait_gone(pids, 8.0)
    for pid in left + [a for a in agents if pid_alive(a)]:
        try:
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    # whatever else those processes started (the world's recorder and faults process, an
    # agent a launcher spawned just before it died) is in their process groups
    strays = group_members(pids)
    for pid in strays:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    killed_in_ns = netns.teardown(state["prefix"]) if state["backend"] == "netns" else []
    left = _wait_gone(pids + agents + strays, 5.0)
    remove_secrets(state)
    summary = None
    wsum = Path(state["run_dir"]) / "hosts" / state["plan"]["world_host"] / "world-summary.json"
    wh = state["plan"]["hosts"][state["plan"]["world_host"]]
    if wh["backend"] == "ssh":
        fetch_remote(state, wh, "world-summary.json", wsum)
    if wsum.exists():
        summary = json.loads(wsum.read_text())
        summary["compose"] = compose_summary(state, killed_in_ns, left)
        path = state.get("summary") or str(Path(state["run_dir"]) / "summary.json")
        with open(path, "w") as f:
            json.dump(summary, f, indent=1)
        if not quiet or state.get("summary"):
            print(f"[compose] summary written to {path}", file=out)
    state["down"] = time.time()
    for p in state["procs"]:
        p["ended"] = True
    save_state(state)
    ns_left = netns.existing(state["prefix"]) if state["backend"] == "netns" else []
    msg = f"down: {len(pids) + len(agents)} processes stopped"
    if left or ns_left:
        msg += f"; LEFT BEHIND pids {left} namespaces {ns_left}"
    print(f"[compose] {msg}", file=out)
    return summary


def fetch_remote(state: dict, host: dict, name: str, dst: Path) -> bool:
    """Copy a file of an ssh host's run dir here (the world's summary at ``down``)."""
    from compose.plan import Host
    h = Host(**{k: v for k, v in host.items() if k != "link"})
    remote = f"{h.workdir or '.'}/runs/compose/{state['name']}/{h.name}/{name}"
    try:
        r = subprocess.run(ssh_cat_argv(h, remote), capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    if r.returncode != 0 or not r.stdout:
        return False
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(r.stdout)
    return True


def group_members(leaders: list[int]) -> list[int]:
    """Live processes in the process groups led by ``leaders`` (every process compose starts
    leads its own session; a group id is not reused while a member lives)."""
    groups, found = set(leaders), []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[-1].split()
        except OSError:
            continue
        if int(fields[2]) in groups and fields[0] != "Z":
            found.append(int(d.name))
    return found


def remove_secrets(state: dict) -> None:
    """The run's credentials and TLS keys do not outlive it: delete them locally and on
    ssh hosts (certificates and logs stay for review)."""
    run_dir = Path(state["run_dir"])
    for hname, host in state["plan"]["hosts"].items():
        shutil.rmtree(run_dir / "hosts" / hname / "creds", ignore_errors=True)
        if host["backend"] == "ssh":
            from compose.plan import Host
            h = Host(**{k: v for k, v in host.items() if k != "link"})
            remote = f"{h.workdir or '.'}/runs/compose/{state['name']}/{hname}"
            try:
                subprocess.run(ssh_rm_argv(h, [f"{remote}/creds", f"{remote}/tls"]),
                               capture_output=True, timeout=15)
            except (OSError, subprocess.TimeoutExpired):
                pass
    for key in (run_dir / "tls").glob("*.key"):
        key.unlink(missing_ok=True)


def compose_summary(state: dict, killed_in_ns: list[int], left: list[int]) -> dict:
    """What compose adds to the world's summary: where everything ran, pids per host."""
    ls = launcher_states(state)
    hosts = {}
    for hname, h in state["plan"]["hosts"].items():
        l = ls.get(hname, {})
        hosts[hname] = {"backend": h["backend"], "address": h["address"], "agents": h["agents"],
                        "link": h["link"], "launcher_pid": l.get("pid"),
                        "agent_pids": l.get("pids_ever", {}), "agent_exits": l.get("exits", {}),
                        "control_actions": l.get("actions", [])}
    return {"name": state["name"], "file": state["source"], "prefix": state["prefix"],
            "world_host": state["plan"]["world_host"], "hosts": hosts,
            "processes": {p["name"]: {"host": p["host"], "pid": p["pid"]} for p in state["procs"]},
            "timing": state.get("timing", {}), "killed_at_down": killed_in_ns, "left_behind": left}


def ps(name: str, out=sys.stdout) -> int:
    state = load_state(name)
    if state is None:
        print(f"no run named {name!r}", file=out)
        return 1
    rows = [("NAME", "HOST", "BACKEND", "PID", "STATE")]
    hosts = state["plan"]["hosts"]
    for p in state["procs"]:
        alive = bool(p.get("pid")) and pid_alive(p["pid"])
        rows.append((p["name"], p["host"], hosts[p["host"]]["backend"], str(p.get("pid") or "-"),
                     "running" if alive else "exited"))
    for hname, l in launcher_states(state).items():
        for i in l.get("agents", []):
            pid = l.get("running", {}).get(str(i))
            st = "exited"
            if pid and pid_alive(pid):
                st = "stopped" if _stopped(pid) else "running"
            rows.append((f"agent-{i}", hname, hosts[hname]["backend"], str(pid or "-"), st))
    w = [max(len(r[c]) for r in rows) for c in range(5)]
    for r in rows:
        print("  ".join(x.ljust(w[c]) for c, x in enumerate(r)).rstrip(), file=out)
    if state["backend"] == "netns":
        print(f"namespaces: {' '.join(netns.existing(state['prefix'])) or '(none)'}", file=out)
    return 0


def _stopped(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] == "T"
    except OSError:
        return False


def logs(name: str, which: str | None, lines: int, out=sys.stdout) -> int:
    state = load_state(name)
    if state is None:
        print(f"no run named {name!r}", file=out)
        return 1
    files = {p["name"]: p["log"] for p in state["procs"]}
    for hname in state["plan"]["hosts"]:
        d = Path(state["run_dir"]) / "hosts" / hname / "agents"
        for f in sorted(d.glob("agent-*.log")) if d.exists() else []:
            files[f.stem] = str(f)
    names = [which] if which else list(files)
    if which and which not in files:
        print(f"no process {which!r}; known: {', '.join(files)}", file=out)
        return 1
    for n in names:
        text = tail(files[n], 10**9).splitlines()[-lines:] if lines else tail(files[n], 10**9).splitlines()
        for line in text:
            print(f"{n:>12} | {line}", file=out)
    return 0
