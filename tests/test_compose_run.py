"""compose with real processes: ``up`` on the local backend, and (as root) hosts as network
namespaces joined by veth over real TCP, one router per host; a real link cut; TLS between
hosts; ``ps``/``logs``; ``down`` leaves no process and no namespace, also after a failed up."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, assert_no_orphans, pid_alive, requires

# network namespaces need root (skipped without it, also under CI); as root, a missing
# iproute2 fails under CI
needs_netns = (pytest.mark.skipif(os.geteuid() != 0, reason="needs root (network namespaces)")
               if os.geteuid() != 0 else requires(shutil.which("ip") is not None,
                                                  "needs iproute2 (the ip command)"))


class Compose:
    """Runs ``python -m compose`` with its state in the test's temp dir; on teardown brings
    down every run it started (and deletes their namespaces) whatever happened."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.dir = tmp / "compose"
        self.env = {**os.environ, "SWARM_COMPOSE_DIR": str(self.dir), "PYTHONUNBUFFERED": "1"}
        self.names: list[str] = []

    def write(self, name: str, text: str) -> Path:
        f = self.tmp / f"{name}.toml"
        f.write_text(f'name = "{name}"\n' + text)
        self.names.append(name)
        return f

    def run(self, *args, timeout: float = 90.0) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "compose", *map(str, args)], cwd=ROOT,
                              env=self.env, capture_output=True, text=True, timeout=timeout)

    def state(self, name: str) -> dict:
        return json.loads((self.dir / name / "state.json").read_text())

    def all_pids(self, name: str) -> list[int]:
        st = self.state(name)
        pids = [p["pid"] for p in st["procs"] if p.get("pid")]
        for h in st["plan"]["hosts"]:
            f = Path(st["run_dir"]) / "hosts" / h / "launcher.json"
            if f.exists():
                pids += [p for v in json.loads(f.read_text())["pids_ever"].values() for p in v]
        return pids

    def cleanup(self) -> None:
        for name in self.names:
            if not (self.dir / name / "state.json").exists() or self.state(name).get("down"):
                continue
            self.run("down", name, "--name", name, timeout=60)
            st = self.state(name)
            if st["backend"] == "netns":     # last resort: our own namespaces only
                for ns in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                         text=True).stdout.split():
                    if ns.startswith(st["prefix"] + "-"):
                        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


@pytest.fixture
def compose(tmp_path):
    c = Compose(tmp_path)
    yield c
    c.cleanup()


def namespaces(prefix: str) -> list[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.startswith(prefix + "-")]


# ------------------------------------------------------------------ local backend

LOCAL = """
[run]
run = "cmp-local"
seed = 3
duration = 6.0
[world]
host = "a"
[recorder]
enabled = false
[hosts.a]
agents = 2
[hosts.b]
agents = 2
"""


def test_local_up_runs_the_swarm_and_writes_the_summary(compose):
    f = compose.write("cmplocal", LOCAL)
    summary = compose.tmp / "summary.json"
    r = compose.run("up", f, "--summary", summary, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "all 4 agents alive" in r.stderr
    s = json.loads(summary.read_text())
    # the world's own summary, plus where everything ran
    assert s["agents"] == 4 and s["run"] == "cmp-local" and s["agents_alive_end"] == 4
    assert s["duration_s"] >= 5.9
    assert s["order_parameter"]["steady_mean"] >= 0.95
    c = s["compose"]
    assert c["hosts"]["a"]["agents"] == [0, 1] and c["hosts"]["b"]["agents"] == [2, 3]
    assert set(c["hosts"]["b"]["agent_pids"]) == {"2", "3"}
    assert c["left_behind"] == [] and c["timing"]["agents_alive_s"] > 0
    assert_no_orphans(compose.all_pids("cmplocal"))
    # the run's secrets do not outlive it
    assert not list((compose.dir / "cmplocal").rglob("*.cred"))
    ps = compose.run("ps", f)
    assert ps.returncode == 0 and "running" not in ps.stdout
    assert "launcher-b" in ps.stdout and "agent-3" in ps.stdout
    logs = compose.run("logs", f, "world", "-n", "0")
    assert "world |" in logs.stdout and "summary written" in logs.stdout
    bad = compose.run("logs", f, "agent-9")
    assert bad.returncode == 1 and "no process 'agent-9'" in bad.stdout


def test_ctrl_c_ends_a_foreground_up_with_a_summary(compose, procs):
    f = compose.write("cmpint", LOCAL.replace("duration = 6.0", "duration = 120.0"))
    summary = compose.tmp / "summary.json"
    up = procs.start(["-m", "compose", "up", str(f), "--summary", str(summary)], name="up",
                     env=compose.env)
    deadline = time.monotonic() + 60
    while "all 4 agents alive" not in procs.log(up):
        assert time.monotonic() < deadline and up.poll() is None, procs.log(up)
        time.sleep(0.1)
    time.sleep(1.0)
    up.send_signal(2)                                   # Ctrl-C
    assert procs.wait(up, 60) == 0, procs.log(up)
    s = json.loads(summary.read_text())
    assert s["agents"] == 4 and 0.5 < s["duration_s"] < 60
    assert "stopping" in procs.log(up)
    assert_no_orphans(compose.all_pids("cmpint"))


def test_faults_reach_the_host_launchers(compose):
    """The world's --chaos process sends supervisor requests on the bus; each host's launcher
    acts on the agents it owns (agent 3 lives on b, agent 1 on a)."""
    chaos = compose.tmp / "chaos.toml"
    chaos.write_text('seed = 1\n[[fault]]\nkind = "crash"\nat = 1.5\nagents = [3]\n'
                     '[[fault]]\nkind = "restart"\nat = 2.0\nagents = [1]\n')
    f = compose.write("cmpflt", LOCAL.replace("duration = 6.0", "duration = 5.0")
                      + f'[faults]\nplan = "{chaos}"\n')
    summary = compose.tmp / "summary.json"
    r = compose.run("up", f, "--summary", summary, timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(summary.read_text())
    hosts = s["compose"]["hosts"]
    acts = {(a["op"], a["agent"], a["ok"]) for h in hosts.values() for a in h["control_actions"]}
    assert ("kill", 3, True) in acts and ("respawn", 1, True) in acts, hosts
    assert all(a["agent"] in hosts[h]["agents"] for h in hosts for a in hosts[h]["control_actions"])
    assert len(hosts["a"]["agent_pids"]["1"]) == 2         # respawned with the same id
    assert any(e["agent"] == 3 and e["event"] == "down" for e in s["liveliness_events"])
    assert_no_orphans(compose.all_pids("cmpflt"))


def test_failed_local_up_stops_everything(compose):
    f = compose.write("cmpfail", LOCAL.replace("[hosts.b]\n", '[hosts.b]\npython = "/nonexistent/python3"\n'))
    r = compose.run("up", f, timeout=120)
    assert r.returncode == 1
    assert "up failed" in r.stderr and "/nonexistent/python3" in r.stderr
    st = compose.state("cmpfail")
    assert st.get("down")
    assert_no_orphans(compose.all_pids("cmpfail"))


# ------------------------------------------------------------------ netns backend (root)

THREE = """
[run]
run = "cmp-ns3"
seed = 1
duration = 14.0
[run.radio]
range = 6.0
[network]
subnet = "10.213.7.0/24"
[world]
host = "h0"
[recorder]
host = "h0"
[hosts.h0]
backend = "netns"
[hosts.h1]
backend = "netns"
agents = 3
link = { delay_ms = 5 }
[hosts.h2]
backend = "netns"
agents = 3
link = { delay_ms = 5 }
"""


@pytest.mark.slow
@pytest.mark.root
@needs_netns
def test_netns_three_hosts_link_cut_and_down(compose):
    f = compose.write("cmpns3", THREE)
    summary = compose.tmp / "summary.json"
    r = compose.run("up", f, "-d", "--summary", summary, timeout=120)
    assert r.returncode == 0, r.stderr
    st = compose.state("cmpns3")
    prefix = st["prefix"]
    assert sorted(namespaces(prefix)) == sorted(f"{prefix}-{n}" for n in ("h0", "h1", "h2", "sw"))

    ps = compose.run("ps", f).stdout
    rows = {line.split()[0]: line.split() for line in ps.splitlines()[1:] if line and
            not line.startswith("namespaces")}
    for name in ("world", "launcher-h1", "launcher-h2", *(f"agent-{i}" for i in range(6))):
        assert rows[name][-1] == "running", ps
    assert rows["agent-4"][1] == "h2" and rows["launcher-h1"][2] == "netns"
    # the agents of a host talk to that host's own router, not across the link
    h1 = json.loads((Path(st["run_dir"]) / "hosts" / "h1" / "launcher.json").read_text())
    assert h1["router"] == "tcp/127.0.0.1:7448"
    # real TCP across the veth: the world host sees one connection per agent host
    ss = subprocess.run(["ip", "netns", "exec", f"{prefix}-h0", "ss", "-tnH", "state",
                         "established", "( sport = :7447 )"], capture_output=True, text=True).stdout
    peers = {line.split()[-1].rsplit(":", 1)[0] for line in ss.splitlines() if line.strip()}
    assert {"10.213.7.2", "10.213.7.3"} <= peers, ss

    # cut h2's real link (its veth, switch side) for 3 s
    time.sleep(1.5)
    t_cut = time.time()
    subprocess.run(["ip", "-n", f"{prefix}-sw", "link", "set", "h2", "down"], check=True)
    time.sleep(3.0)
    t_back = time.time()
    subprocess.run(["ip", "-n", f"{prefix}-sw", "link", "set", "h2", "up"], check=True)
    world_pid = next(p["pid"] for p in st["procs"] if p["name"] == "world")
    deadline = time.monotonic() + 60
    while pid_alive(world_pid):
        assert time.monotonic() < deadline, "the world did not end its run"
        time.sleep(0.2)
    logs = compose.run("logs", f, "launcher-h2", "-n", "0").stdout
    assert "launcher-h2 |" in logs and "3 agents on tcp/127.0.0.1:7448" in logs
    pids = compose.all_pids("cmpns3")
    r = compose.run("down", f, timeout=90)
    assert r.returncode == 0 and "LEFT BEHIND" not in r.stderr, r.stderr

    s = json.loads(summary.read_text())
    ev = s["liveliness_events"]
    gone = {e["agent"]: e["t"] - t_cut for e in ev if e["event"] == "down" and e["t"] > t_cut}
    back = {e["agent"]: e["t"] - t_back for e in ev if e["event"] == "up" and e["t"] > t_back}
    # h2's agents are seen gone within ~1 s (1 s lease), h1's never; all of h2 come back
    assert set(gone) == {3, 4, 5}, ev
    assert max(gone.values()) < 2.5, gone
    assert set(back) == {3, 4, 5}, ev
    # they kept running through the cut: one process each, never restarted
    hosts = s["compose"]["hosts"]
    assert all(len(v) == 1 for v in hosts["h2"]["agent_pids"].values())
    # the swarm re-converges after the rejoin
    late = [o for t, o in s["order_parameter"]["series"] if t >= s["duration_s"] - 3.0]
    assert late and sum(late) / len(late) >= 0.9, s["order_parameter"]["series"]
    assert s["agents_alive_end"] == 6

    # the recording on h0 has traffic from both agent hosts, h2's also after the rejoin
    from mcap.reader import make_reader
    senders, after = set(), set()
    with open(s["recording"]["path"], "rb") as fh:
        for _, ch, m in make_reader(fh).iter_messages(topics=["/radio/tx"]):
            i = json.loads(m.data)["id"]
            senders.add(i)
            if m.log_time / 1e9 > t_back + 2.0:
                after.add(i)
    assert senders == set(range(6)) and {3, 4, 5} <= after

    # down: nothing left, no namespace, no secret
    assert_no_orphans(pids)
    assert namespaces(prefix) == []
    assert not list((compose.dir / "cmpns3").rglob("*.cred"))
    assert s["compose"]["left_behind"] == []
    print(f"\n[compose] link cut: h2 gone after {max(gone.values()):.2f} s, back "
          f"{max(back.values()):.2f} s after restore; late order {sum(late) / len(late):.3f}")


TLS = """
[run]
run = "cmp-tls"
seed = 2
duration = 6.0
[network]
subnet = "10.213.8.0/24"
tls = true
[world]
host = "h0"
[recorder]
enabled = false
[hosts.h0]
backend = "netns"
agents = 1
[hosts.h1]
backend = "netns"
agents = 3
"""


@pytest.mark.slow
@pytest.mark.root
@needs_netns
def test_netns_tls_between_hosts(compose):
    f = compose.write("cmptls", TLS)
    summary = compose.tmp / "summary.json"
    r = compose.run("up", f, "--summary", summary, timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(summary.read_text())
    assert s["agents_alive_end"] == 4 and s["order_parameter"]["steady_mean"] >= 0.95
    st = compose.state("cmptls")
    launcher = json.loads((Path(st["run_dir"]) / "hosts" / "h1" / "launcher.json").read_text())
    assert launcher["connect"] == ["tls/10.213.8.1:7447"]
    world = next(p for p in st["procs"] if p["name"] == "world")
    assert "tls/10.213.8.1:7447" in world["argv"]
    # the run's private key is gone with the run; the CA certificate stays for review
    assert not list((compose.dir / "cmptls" / "tls").glob("*.key"))
    assert (compose.dir / "cmptls" / "tls" / "ca.pem").exists()
    assert namespaces(st["prefix"]) == []
    assert_no_orphans(compose.all_pids("cmptls"))


@pytest.mark.root
@needs_netns
def test_failed_netns_up_leaves_no_namespace(compose):
    f = compose.write("cmpnsfail", """
[run]
run = "cmp-nsfail"
[network]
subnet = "10.213.9.0/24"
insecure = true
[world]
host = "h0"
[recorder]
enabled = false
[hosts.h0]
backend = "netns"
[hosts.h1]
backend = "netns"
agents = 2
python = "/nonexistent/python3"
""")
    r = compose.run("up", f, timeout=120)
    assert r.returncode == 1 and "launcher-h1 exited" in r.stderr, r.stderr
    st = compose.state("cmpnsfail")
    assert namespaces(st["prefix"]) == []
    assert_no_orphans(compose.all_pids("cmpnsfail"))


@pytest.mark.root
@needs_netns
def test_remote_agents_without_compose(procs, tmp_path):
    """The documented path without compose: a world waiting with --no-spawn on all addresses,
    agents started by hand on another (namespace) host with their credential file."""
    import uuid

    from compose import netns
    from compose.plan import resolve
    plan = resolve({"world": {"host": "h0"}, "network": {"subnet": "10.213.10.0/24"},
                    "hosts": {"h0": {"backend": "netns"}, "h1": {"backend": "netns", "agents": 2}}})
    prefix = f"swc-{uuid.uuid4().hex[:6]}"
    netns.apply(plan, prefix)
    try:
        creds = tmp_path / "creds"
        summary = tmp_path / "summary.json"
        # procs.start runs sys.executable: it execs `ip netns exec NS python ...` in place
        wrap = lambda ns, args: procs.start(["-c", "import os,sys; os.execvp('ip', sys.argv[1:])",
                                             "ip", "netns", "exec", f"{prefix}-{ns}",
                                             sys.executable, *args], name=ns)
        world = wrap("h0", ["-m", "world", "--agents", "2", "--no-spawn", "--listen",
                            "tcp/0.0.0.0:7447", "--run", "cmp-remote", "--duration", "4", "--scenario", "flock",
                            "--credentials-dir", str(creds), "--no-record", "--no-progress",
                            "--summary", str(summary)])
        deadline = time.monotonic() + 30
        while not (creds / "agent-1.cred").exists():
            assert time.monotonic() < deadline and world.poll() is None, procs.log(world)
            time.sleep(0.05)
        agents = [wrap("h1", ["-m", "agent", "--id", str(i), "--connect", "tcp/10.213.10.1:7447",
                              "--run", "cmp-remote", "--credentials", str(creds / f"agent-{i}.cred")])
                  for i in range(2)]
        assert procs.wait(world, 60) == 0, procs.log(world)
        s = json.loads(summary.read_text())
        assert s["agents_alive_end"] == 2 and s["duration_s"] >= 3.9
        assert {e["agent"] for e in s["liveliness_events"] if e["event"] == "up"} == {0, 1}
        assert s["radio"]["delivered"] > 0
        for a in agents:
            assert a.poll() is None or a.returncode == 0, procs.log(a)
    finally:
        procs.cleanup()
        netns.teardown(prefix)
    assert namespaces(prefix) == []


SSHD = shutil.which("sshd") or ("/usr/sbin/sshd" if os.path.exists("/usr/sbin/sshd") else None)


@pytest.mark.slow
@pytest.mark.root
@needs_netns
@requires(SSHD is not None and shutil.which("ssh") is not None,
          "needs sshd and ssh (openssh-server, openssh-client)")
def test_ssh_backend_for_real(procs, compose, tmp_path):
    """The ssh backend against real sshds: two namespace hosts each run an sshd; compose runs
    in a third and starts the world (TLS) on one and a launcher with 3 agents on the other
    over ssh, copies the certificates by stdin, stops them with ssh kill at the end, fetches
    the world's summary and deletes the remote secrets."""
    import uuid

    from compose import netns
    from compose.plan import resolve
    net = resolve({"world": {"host": "w"}, "network": {"subnet": "10.213.11.0/24"},
                   "hosts": {"c": {"backend": "netns"}, "w": {"backend": "netns"},
                             "r1": {"backend": "netns", "agents": 1}}})
    prefix = f"swc-{uuid.uuid4().hex[:6]}"
    key, hostkey = tmp_path / "id", tmp_path / "hostkey"
    for k in (key, hostkey):
        subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(k)], check=True)
    (tmp_path / "authorized_keys").write_text((tmp_path / "id.pub").read_text())
    os.makedirs("/run/sshd", exist_ok=True)          # sshd's privilege separation dir
    netns.apply(net, prefix)
    wrap = lambda ns, args, name: procs.start(
        ["-c", "import os,sys; os.execvp('ip', sys.argv[1:])", "ip", "netns", "exec",
         f"{prefix}-{ns}", *args], name=name)
    try:
        for h in ("w", "r1"):
            wrap(h, [SSHD, "-D", "-e", "-f", "/dev/null", "-o", f"ListenAddress={net.hosts[h].address}",
                     "-o", f"HostKey={hostkey}", "-o", f"AuthorizedKeysFile={tmp_path}/authorized_keys",
                     "-o", "StrictModes=no", "-o", "PidFile=none", "-o", "UsePAM=no",
                     "-o", "PasswordAuthentication=no", "-o", "PermitRootLogin=prohibit-password"],
                 f"sshd-{h}")
        opts = '["StrictHostKeyChecking=no", "UserKnownHostsFile=/dev/null", "LogLevel=ERROR"]'
        host = lambda h, extra="": (f'[hosts.{h}]\nbackend = "ssh"\naddress = "{net.hosts[h].address}"\n'
                                    f'user = "root"\nidentity = "{key}"\npython = "{sys.executable}"\n'
                                    f'workdir = "{tmp_path}/remote-{h}"\nssh_options = {opts}\n{extra}')
        f = compose.write("cmpssh", '[run]\nrun = "cmp-ssh"\nseed = 5\nduration = 5.0\n'
                          '[network]\ninsecure = true\ntls = true\n[world]\nhost = "w"\n'
                          '[recorder]\nenabled = false\n' + host("w") + host("r1", "agents = 3\n"))
        ssh_ok = ["ip", "netns", "exec", f"{prefix}-c", "ssh", "-o", "BatchMode=yes", "-o",
                  "StrictHostKeyChecking=no", "-o", "UserKnownHostsFile=/dev/null", "-o",
                  "LogLevel=ERROR", "-i", str(key)]
        deadline = time.monotonic() + 20
        for h in ("w", "r1"):
            while subprocess.run(ssh_ok + [f"root@{net.hosts[h].address}", "true"],
                                 capture_output=True, timeout=30).returncode != 0:
                assert time.monotonic() < deadline, "sshd did not come up"
                time.sleep(0.2)
        summary = tmp_path / "summary.json"
        t_up = time.monotonic()
        r = subprocess.run(["ip", "netns", "exec", f"{prefix}-c", sys.executable, "-m", "compose",
                            "up", str(f), "--summary", str(summary)], cwd=ROOT, env=compose.env,
                           capture_output=True, text=True, timeout=120)
        (tmp_path / "up.log").write_text(f"{time.monotonic() - t_up:.2f} s\n" + r.stderr)
        assert r.returncode == 0, r.stderr
        s = json.loads(summary.read_text())
        assert s["agents_alive_end"] == 3 and s["run"] == "cmp-ssh"
        st = compose.state("cmpssh")
        remote = {p["name"]: p["remote_pid"] for p in st["procs"]}
        assert remote["world"] and remote["launcher-r1"]
        world_argv = next(p["argv"] for p in st["procs"] if p["name"] == "world")
        assert world_argv[0] == "ssh" and "tls/0.0.0.0:7447" in world_argv[-1]
        launcher = json.loads((tmp_path / "remote-r1" / "runs" / "compose" / "cmpssh" / "r1" /
                               "launcher.json").read_text())
        assert launcher["connect"] == ["tls/10.213.11.2:7447"]
        agent_pids = [p for v in launcher["pids_ever"].values() for p in v]
        assert_no_orphans([*remote.values(), *agent_pids])
        # the remote world's TLS key went by stdin and is deleted with the run
        assert not (tmp_path / "remote-w" / "runs" / "compose" / "cmpssh" / "w" / "tls").exists()
    finally:
        compose.cleanup()
        procs.cleanup()
        netns.teardown(prefix)
    assert namespaces(prefix) == []
