"""What runs where: the resolved plan turned into one command line per process, per host.

Pure: given a ``Plan`` and the run's ``Runtime`` (namespace prefix, run directory, ports
picked at ``up``), ``process_specs`` lists every process in start order with its module and
flags, and ``host_argv`` wraps it for the host's backend (as is, ``ip netns exec NS ...``, or
an ``ssh`` command line with every argument quoted). ``config`` prints exactly these.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from pathlib import Path

from compose import netns
from compose.plan import Host, Plan

RADIO_FLAGS = {"range": "--radio-range", "loss": "--radio-loss", "edge_loss": "--radio-edge-loss",
               "delay_ms": "--radio-delay-ms", "jitter_ms": "--radio-jitter-ms"}


@dataclass
class Runtime:
    """Decided at ``up``: where files go and which ports (local backend) were free."""
    prefix: str                        # namespace / name prefix, ``swc-<hex>``
    run_dir: str                       # local directory of this run (logs, state, summaries)
    python: str = "python3"            # interpreter for local/netns hosts
    ports: dict[str, int] = field(default_factory=dict)   # "world", host name -> port
    tls_dir: str = ""                  # run's certificates (plan.tls)
    credentials: dict[str, str] = field(default_factory=dict)  # role -> credentials file
    netem: bool = True                 # the kernel has tc netem; else delays use compose.shaper


@dataclass
class Spec:
    name: str             # world, monitor, recorder, faults, launcher-<host>
    host: str
    module: str
    args: list[str]
    log: str              # local log file
    files: dict[str, str] = field(default_factory=dict)   # remote path -> local file (ssh)


SHAPER_PORT = 7449


def relay_delay(plan: Plan, rt: Runtime, h: Host) -> tuple[float, float] | None:
    """(delay, jitter) ms the relay of host ``h`` adds, or None when no relay is needed.
    All cross-host traffic goes through the world's router, so the path from ``h`` to the
    world crosses ``h``'s link and the world host's link: their delays add."""
    if h.backend != "netns" or rt.netem or h.name == plan.world_host:
        return None
    w = plan.hosts[plan.world_host].link
    d, j = h.link.delay_ms + w.delay_ms, h.link.jitter_ms + w.jitter_ms
    return (d, j) if d or j else None


def world_port(plan: Plan, rt: Runtime) -> int:
    return plan.world_port or rt.ports["world"]


def world_endpoint(plan: Plan, rt: Runtime) -> str:
    return f"{plan.scheme}/{plan.hosts[plan.world_host].address}:{world_port(plan, rt)}"


def router_port(h: Host, rt: Runtime) -> int:
    return h.router_port or rt.ports[h.name]


def host_dir(plan: Plan, rt: Runtime, h: Host) -> str:
    """Where a host's files live on that host (remote workdir for ssh)."""
    if h.backend == "ssh":
        base = h.workdir or "."
        return f"{base}/runs/compose/{plan.name}/{h.name}"
    return str(Path(rt.run_dir) / "hosts" / h.name)


def tls_args(plan: Plan, rt: Runtime, h: Host, server: bool) -> list[str]:
    if not plan.tls:
        return []
    d = rt.tls_dir if h.backend != "ssh" else f"{host_dir(plan, rt, h)}/tls"
    args = [f"--cfg=transport/link/tls/root_ca_certificate:\"{d}/ca.pem\""]
    if server:
        args += [f"--cfg=transport/link/tls/listen_private_key:\"{d}/world.key\"",
                 f"--cfg=transport/link/tls/listen_certificate:\"{d}/world.pem\""]
    return args


def cred_args(plan: Plan, rt: Runtime, h: Host, role: str) -> list[str]:
    """The role's credentials file in the host's own run dir (written there by ``up`` once
    the world has generated the run's credentials); never the secret itself."""
    if plan.insecure:
        return []
    return [f"--credentials={host_dir(plan, rt, h)}/creds/{role}.cred"]


def process_specs(plan: Plan, rt: Runtime) -> list[Spec]:
    """Every process of the run, in start order: world (which starts the recorder and the
    faults process itself when asked), monitor, link shapers, host launchers."""
    wh = plan.hosts[plan.world_host]
    wep = world_endpoint(plan, rt)
    listen = wep if wh.backend != "ssh" else f"{plan.scheme}/0.0.0.0:{world_port(plan, rt)}"
    logs = Path(rt.run_dir) / "logs"
    wdir = host_dir(plan, rt, wh)
    scenario = plan.scenario
    if scenario.endswith(".toml") and not Path(scenario).is_absolute():
        scenario = str((Path(plan.source).parent / scenario).resolve())
    world = ["--agents", str(plan.n_agents), "--no-spawn", "--listen", listen,
             "--run", plan.run, "--seed", str(plan.seed), "--rate", f"{plan.rate:g}",
             "--scenario", scenario, "--summary", f"{wdir}/world-summary.json", "--no-progress",
             "--start-timeout", f"{plan.start_timeout:g}"]
    if plan.duration is not None:
        world += ["--duration", f"{plan.duration:g}"]
    for k, v in plan.radio.items():
        world += [RADIO_FLAGS[k], f"{v:g}"]
    world += tls_args(plan, rt, wh, server=True)
    world += ["--insecure"] if plan.insecure else ["--credentials-dir", f"{wdir}/creds"]
    if plan.faults_host:
        world += ["--chaos", plan.faults_plan]
    world += ["--record", f"{wdir}/recording.mcap"] if plan.recorder_host else ["--no-record"]
    specs = [Spec("world", wh.name, "world", world, str(logs / "world.log")),
             Spec("monitor", wh.name, "compose.monitor",
                  ["--run", plan.run, "--connect", wep, "--timeout", "30",
                   *tls_args(plan, rt, wh, server=False), *cred_args(plan, rt, wh, "observer")],
                  str(logs / "monitor.log"))]
    for h in plan.agent_hosts():
        relay = relay_delay(plan, rt, h)
        if relay is None:
            continue
        wport = world_port(plan, rt)
        specs.append(Spec(f"shaper-{h.name}", h.name, "compose.shaper",
                          ["--listen", f"127.0.0.1:{SHAPER_PORT}",
                           "--to", f"{wh.address}:{wport}", "--delay-ms", f"{relay[0]:g}",
                           "--jitter-ms", f"{relay[1]:g}", "--seed", str(plan.seed)],
                          str(logs / f"shaper-{h.name}.log")))
    for h in plan.agent_hosts():
        d = host_dir(plan, rt, h)
        connect = wep if relay_delay(plan, rt, h) is None else \
            f"{plan.scheme}/127.0.0.1:{SHAPER_PORT}"
        args = ["--host", h.name, "--run", plan.run, "--agents", ",".join(map(str, h.agents)),
                "--seed", str(plan.seed), "--rate", f"{plan.rate:g}",
                "--listen", f"tcp/127.0.0.1:{router_port(h, rt)}", "--connect", connect,
                "--log-dir", f"{d}/agents", "--state", f"{d}/launcher.json"]
        args += [f"--agent-arg={a}" for a in plan.agent_args]
        args += tls_args(plan, rt, h, server=False) + cred_args(plan, rt, h, "router")
        if not plan.insecure:      # agents authenticate to their host's router
            args += [f"--agent-credentials-dir={d}/creds",
                     f"--cfg=transport/auth/usrpwd/dictionary_file:\"{d}/creds/users.txt\""]
        specs.append(Spec(f"launcher-{h.name}", h.name, "compose.launcher", args,
                          str(logs / f"launcher-{h.name}.log")))
    for s in specs:
        h = plan.hosts[s.host]
        if h.backend == "ssh":
            d = host_dir(plan, rt, h)
            if not plan.insecure:
                local = Path(rt.run_dir) / "hosts" / h.name / "creds"
                for f in host_cred_files(plan, h, s.name):
                    s.files[f"{d}/creds/{f}"] = str(local / f)
            if plan.tls:
                for f in ("ca.pem",) + (("world.key", "world.pem") if s.name == "world" else ()):
                    s.files[f"{d}/tls/{f}"] = f"{rt.tls_dir}/{f}"
    return specs


def host_cred_files(plan: Plan, h: Host, proc: str) -> list[str]:
    """The credential files a process on host ``h`` needs (its host's share only)."""
    if proc == "monitor":
        return ["observer.cred"]
    if proc.startswith("launcher-"):
        return ["router.cred", "users.txt"] + [f"agent-{i}.cred" for i in h.agents]
    return []


def ssh_base(h: Host) -> list[str]:
    cmd = ["ssh", "-o", "BatchMode=yes", "-o", "ServerAliveInterval=2",
           "-o", "ServerAliveCountMax=3", "-p", str(h.ssh_port)]
    if h.identity:
        cmd += ["-i", h.identity]
    for o in h.ssh_options:
        cmd += ["-o", o]
    return cmd + [f"{h.user}@{h.address}" if h.user else h.address]


def host_argv(plan: Plan, rt: Runtime, spec: Spec) -> list[str]:
    """The full command line that starts ``spec`` on its host."""
    h = plan.hosts[spec.host]
    if h.backend == "ssh":
        py = h.python or "python3"
        inner = " ".join(shlex.quote(a) for a in [py, "-m", spec.module, *spec.args])
        remote = (f"cd {shlex.quote(h.workdir or '.')} && mkdir -p "
                  f"{shlex.quote(host_dir(plan, rt, h))} && echo SWC_PID $$ && "
                  f"exec env PYTHONUNBUFFERED=1 {inner}")
        return ssh_base(h) + [remote]
    argv = [h.python or rt.python, "-m", spec.module, *spec.args]
    if h.backend == "netns":
        argv = netns.exec_prefix(rt.prefix, h.name) + argv
    return argv


def copy_argv(h: Host, remote: str, local: str) -> tuple[list[str], str]:
    """(ssh command, local file fed on stdin) that puts a secret on a remote host with mode
    0600; the secret never appears on a command line."""
    d = remote.rsplit("/", 1)[0]
    return ssh_base(h) + [f"umask 077 && mkdir -p {shlex.quote(d)} && cat > {shlex.quote(remote)}"], local


def kill_argv(h: Host, pid: int, sig: str = "TERM") -> list[str]:
    return ssh_base(h) + [f"kill -{sig} {int(pid)}"]


def ssh_rm_argv(h: Host, paths: list[str]) -> list[str]:
    """Delete a run's secrets on a remote host at ``down``."""
    return ssh_base(h) + ["rm -rf " + " ".join(shlex.quote(p) for p in paths)]


def ssh_cat_argv(h: Host, path: str) -> list[str]:
    """Read a file of a remote host (the world's summary at ``down``)."""
    return ssh_base(h) + ["cat " + shlex.quote(path)]
