"""compose without processes: every swarm-file mistake gets a clear message, the resolved plan
and the command lines ``config`` prints are what ``up`` runs, the netns/ssh command builders,
the shaper's timing rule (and a real relay over loopback), the launcher's control filter."""

from __future__ import annotations

import shlex
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from compose import netns
from compose.launcher import parse_ids
from mesh.procs import respawn_flags, supervisor_requests
from compose.plan import Link, PlanError, load, resolve
from compose.runner import make_runtime
from compose.shaper import release_time
from compose.specs import (SHAPER_PORT, copy_argv, host_argv, process_specs, ssh_rm_argv)
from mesh.codec import CodecError
from mesh.messages import Control
from tests.conftest import free_port

ROOT = Path(__file__).resolve().parent.parent


def plan_of(**top):
    """A minimal valid swarm (two local hosts, world on a) with overrides."""
    raw = {"world": {"host": "a"},
           "hosts": {"a": {"agents": 2}, "b": {"agents": 2}}}
    for k, v in top.items():
        raw[k] = v
    return raw


def err(raw, *parts):
    with pytest.raises(PlanError) as e:
        resolve(raw, source="t.toml", name="t")
    msg = str(e.value)
    for p in parts:
        assert p in msg, msg
    return msg


NETNS3 = {"world": {"host": "h0"},
          "hosts": {"h0": {"backend": "netns"},
                    "h1": {"backend": "netns", "agents": 3, "link": {"delay_ms": 5}},
                    "h2": {"backend": "netns", "agents": 3}}}


# ------------------------------------------------------------------ validation

@pytest.mark.parametrize("raw, parts", [
    ({**plan_of(), "wrld": {}}, ["unknown key(s) ['wrld']"]),
    (plan_of(run={"sead": 1}), ["[run]", "unknown key(s) ['sead']"]),
    (plan_of(run={"radio": {"rnge": 5}}), ["[run.radio]", "'rnge'"]),
    (plan_of(run={"radio": {"loss": 1.5}}), ["loss=1.5 outside [0.0, 1.0]"]),
    (plan_of(run={"radio": "far"}), ["[run].radio: expected a table"]),
    (plan_of(run={"seed": 1.5}), ["[run].seed: expected an integer"]),
    (plan_of(run={"seed": True}), ["[run].seed: expected an integer"]),
    (plan_of(run={"duration": -1}), ["[run].duration=-1 outside"]),
    (plan_of(run={"rate": "fast"}), ["[run].rate: expected a number"]),
    (plan_of(run={"run": "a b"}), ["bad run id 'a b'"]),
    (plan_of(run={"scenario": ""}), ["[run].scenario"]),
    (plan_of(run={"agent_args": "--eta 1"}), ["agent_args: expected a list of strings"]),
    (plan_of(network={"subnet": "10.213.0.0/33"}), ["bad subnet"]),
    (plan_of(network={"subnet": "8.8.8.0/24"}), ["must be a private IPv4"]),
    (plan_of(network={"tls": "yes"}), ["[network].tls: expected true or false"]),
    (plan_of(network={"mtu": 1}), ["[network]", "'mtu'"]),
    ({"world": {"host": "a"}}, ["no [hosts.NAME] tables"]),
    ({"world": {"host": "a"}, "hosts": {"A1": {"agents": 1}}}, ["bad host name 'A1'"]),
    ({"world": {"host": "a"}, "hosts": {"a": 3}}, ["[hosts.a]: expected a table"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agents": 1, "cpus": 2}}}, ["'cpus'"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agents": 1, "backend": "docker"}}},
     ["unknown backend 'docker'"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agents": 1, "link": {"delay_ms": 5}}}},
     ["link shaping needs the netns backend"]),
    ({"world": {"host": "h"}, "hosts": {"h": {"backend": "netns", "agents": 1,
                                             "link": {"rate": "fast"}}}}, ["bad rate 'fast'"]),
    ({"world": {"host": "h"}, "hosts": {"h": {"backend": "netns", "agents": 1,
                                             "link": {"loss": 2}}}}, ["link.loss=2 outside"]),
    ({"world": {"host": "h"}, "hosts": {"h": {"backend": "netns", "agents": 1,
                                             "link": {"latency": 2}}}}, ["'latency'"]),
    ({"world": {"host": "h"}, "hosts": {"h": {"backend": "netns", "agents": 1,
                                             "address": "10.9.9.9"}}},
     ["'10.9.9.9' is not an address in the network's subnet"]),
    ({"world": {"host": "h"}, "hosts": {"h": {"backend": "netns", "agents": 1,
                                             "address": "nope"}}}, ["'nope' is not an address"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agents": 1, "address": "10.0.0.5"}}},
     ["a local host is 127.0.0.1"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agents": 1, "python": 3}}},
     ["[hosts.a].python: expected a string"]),
    ({"world": {"host": "r"}, "network": {"insecure": True},
      "hosts": {"r": {"backend": "ssh", "agents": 1}}}, ["an ssh host needs an address"]),
    ({"world": {"host": "r"}, "network": {"insecure": True},
      "hosts": {"r": {"backend": "ssh", "agents": 1, "address": "a;rm -rf /"}}},
     ["bad host address"]),
    ({"world": {"host": "r"}, "network": {"insecure": True},
      "hosts": {"r": {"backend": "ssh", "agents": 1, "address": "r1", "user": "x y"}}},
     ["bad user name 'x y'"]),
    ({"world": {"host": "r"}, "network": {"insecure": True},
      "hosts": {"r": {"backend": "ssh", "agents": 1, "address": "r1", "ssh_port": 0}}},
     ["ssh_port=0 outside"]),
    # an unbracketed IPv6 address makes an endpoint zenoh cannot parse
    ({"world": {"host": "r"}, "network": {"insecure": True},
      "hosts": {"r": {"backend": "ssh", "agents": 1, "address": "fe80::1"}}},
     ["bad endpoint 'tcp/fe80::1:7447'"]),
    ({"world": {"host": "r"}, "hosts": {"r": {"backend": "ssh", "agents": 1, "address": "r1"}}},
     ["set [network] insecure = true for ssh worlds"]),
    ({"world": {"host": "r"}, "network": {"insecure": True},
      "hosts": {"r": {"backend": "ssh", "agents": 1, "address": "r1", "workdir": "swarm"}}},
     ["workdir: 'swarm' must be an absolute path"]),
    ({"world": {"host": "r"}, "network": {"insecure": True},
      "hosts": {"r": {"backend": "ssh", "agents": 1, "address": "r1",
                      "ssh_options": ["ProxyCommand=nc x 22; id"]}}}, ["ssh_options: bad option"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agents": 2, "agent_ids": [0, 1]}}},
     ["either agents = N or agent_ids", "not both"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agent_ids": [0, "1"]}}},
     ["agent_ids: expected a list of integers"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agent_ids": [0, 5000]}}}, ["id 5000 outside"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agent_ids": [0, 1]}, "b": {"agent_ids": [1]}}},
     ["[hosts.b].agent_ids: duplicate agent id 1 (also on host 'a')"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agent_ids": [0, 0]}}}, ["duplicate agent id 0"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agent_ids": [0, 7]}}},
     ["agent ids must be exactly 0..1", "ids [7]"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"agents": -1}}}, ["agents=-1 outside"]),
    ({"world": {"host": "a"}, "hosts": {"a": {}}}, ["no agents"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"backend": "netns", "agents": 1}, "b": {"agents": 1}}},
     ["netns hosts cannot be mixed with other backends", "['b']"]),
    ({"world": {"host": "a"}, "hosts": {"a": {"backend": "netns", "address": "10.213.0.9"},
                                        "b": {"backend": "netns", "agents": 1,
                                              "address": "10.213.0.9"}}},
     ["two netns hosts have the same address"]),
    ({"world": {"host": "a"}, "network": {"subnet": "10.213.0.0/30"},
      "hosts": {"a": {"backend": "netns"}, "b": {"backend": "netns", "agents": 1}}},
     ["too small for 2 hosts"]),
    ({"hosts": {"a": {"agents": 1}}}, ["missing [world] host"]),
    ({"world": {"host": "zz"}, "hosts": {"a": {"agents": 1}}},
     ["[world].host: unknown host 'zz'; hosts are ['a']"]),
    ({"world": {"host": "a", "port": 70000}, "hosts": {"a": {"agents": 1}}},
     ["[world].port=70000 outside"]),
    ({"world": {"host": "a", "listen": "x"}, "hosts": {"a": {"agents": 1}}}, ["'listen'"]),
    ({"world": {"host": "h", "port": 7448}, "hosts": {"h": {"backend": "netns", "agents": 1}}},
     ["router_port: 7448 is the world's port on the same host"]),
    ({**plan_of(), "recorder": {"host": "b"}}, ["recorder runs beside the world", "'a'"]),
    ({**plan_of(), "recorder": {"host": "q"}}, ["[recorder].host: unknown host 'q'"]),
    ({**plan_of(), "faults": {"plan": "x.toml", "host": "b"}}, ["faults process runs beside"]),
    ({**plan_of(), "faults": {"host": "a"}}, ["[faults].plan: expected the path"]),
])
def test_every_plan_mistake_is_a_clear_error(raw, parts):
    err(raw, *parts)


def test_bad_name_and_files(tmp_path):
    with pytest.raises(PlanError, match="bad name 'a b'"):
        resolve(plan_of(), name="a b")
    with pytest.raises(PlanError, match="no such swarm file"):
        load(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[hosts.a\nagents = 1\n")
    with pytest.raises(PlanError, match="not valid TOML"):
        load(bad)


def test_cli_reports_plan_errors_with_exit_2(tmp_path):
    f = tmp_path / "x.toml"
    f.write_text('[world]\nhost = "nope"\n[hosts.a]\nagents = 2\n')
    r = subprocess.run([sys.executable, "-m", "compose", "config", str(f)], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2
    assert "swarm file error" in r.stderr and "unknown host 'nope'" in r.stderr
    assert "Traceback" not in r.stderr


# ------------------------------------------------------------------ resolution

def test_example_three_hosts_resolves():
    p = load(ROOT / "examples" / "three-hosts.toml")
    assert p.backend == "netns" and p.world_host == "h0" and p.recorder_host == "h0"
    assert p.hosts["h1"].agents == list(range(6)) and p.hosts["h2"].agents == list(range(6, 12))
    assert [h.address for h in p.hosts.values()] == ["10.213.0.1", "10.213.0.2", "10.213.0.3"]
    assert p.world_endpoint() == "tcp/10.213.0.1:7447"
    assert p.hosts["h1"].link.delay_ms == 5 and not p.hosts["h0"].link.shaped


@pytest.mark.parametrize("example", sorted((ROOT / "examples").glob("*.toml")), ids=lambda p: p.name)
def test_every_example_is_a_valid_plan(example):
    p = load(example)
    assert p.n_agents > 0 and p.world_host in p.hosts


def test_explicit_ids_and_counts_share_0_to_n():
    p = resolve({"world": {"host": "a"}, "hosts": {"a": {"agents": 2}, "b": {"agent_ids": [0, 3]},
                                                    "c": {"agents": 1}}})
    assert p.hosts["b"].agents == [0, 3]
    assert p.hosts["a"].agents == [1, 2] and p.hosts["c"].agents == [4]
    assert p.n_agents == 5 and [h.name for h in p.agent_hosts()] == ["a", "b", "c"]


def test_netns_addresses_explicit_then_free():
    raw = {"world": {"host": "a"}, "hosts": {"a": {"backend": "netns"},
                                             "b": {"backend": "netns", "agents": 1,
                                                   "address": "10.213.0.1"}}}
    p = resolve(raw)
    assert p.hosts["b"].address == "10.213.0.1" and p.hosts["a"].address == "10.213.0.2"


# ------------------------------------------------------------------ process specs

def rt_for(plan, tmp_path, netem=True):
    rt = make_runtime(plan, tmp_path / "run", prefix="swc-abcdef")
    rt.netem = netem
    return rt


def test_specs_order_and_topology(tmp_path):
    p = resolve(NETNS3, source=str(tmp_path / "s.toml"), name="s")
    rt = rt_for(p, tmp_path)
    specs = process_specs(p, rt)
    assert [s.name for s in specs] == ["world", "monitor", "launcher-h1", "launcher-h2"]
    world = specs[0].args
    assert world[world.index("--listen") + 1] == "tcp/10.213.0.1:7447"
    assert "--no-spawn" in world and world[world.index("--agents") + 1] == "6"
    assert "--credentials-dir" in world and "--no-record" in world
    for s, ids in zip(specs[2:], ["0,1,2", "3,4,5"]):
        a = s.args
        # one router per host: agents talk to the host's own router, it to the world's
        assert a[a.index("--listen") + 1] == "tcp/127.0.0.1:7448"
        assert a[a.index("--connect") + 1] == "tcp/10.213.0.1:7447"
        assert a[a.index("--agents") + 1] == ids
        assert any(x.startswith("--credentials=") and x.endswith("/creds/router.cred") for x in a)
        argv = host_argv(p, rt, s)
        assert argv[:4] == ["ip", "netns", "exec", f"swc-abcdef-{s.host}"]


def test_specs_without_netem_relay_through_shapers(tmp_path):
    p = resolve(NETNS3, source=str(tmp_path / "s.toml"), name="s")
    rt = rt_for(p, tmp_path, netem=False)
    specs = {s.name: s for s in process_specs(p, rt)}
    assert "shaper-h1" in specs and "shaper-h2" not in specs     # h2 is not shaped
    sh = specs["shaper-h1"].args
    assert sh[sh.index("--to") + 1] == "10.213.0.1:7447" and sh[sh.index("--delay-ms") + 1] == "5"
    l1 = specs["launcher-h1"].args
    assert l1[l1.index("--connect") + 1] == f"tcp/127.0.0.1:{SHAPER_PORT}"
    l2 = specs["launcher-h2"].args
    assert l2[l2.index("--connect") + 1] == "tcp/10.213.0.1:7447"


def test_tls_plan_gives_tls_endpoints_and_certificates(tmp_path):
    raw = {**NETNS3, "network": {"tls": True}}
    p = resolve(raw, source=str(tmp_path / "s.toml"), name="s")
    rt = rt_for(p, tmp_path)
    specs = {s.name: s for s in process_specs(p, rt)}
    w = specs["world"].args
    assert w[w.index("--listen") + 1] == "tls/10.213.0.1:7447"
    assert any("listen_private_key" in a and "world.key" in a for a in w)
    l1 = specs["launcher-h1"].args
    assert l1[l1.index("--connect") + 1] == "tls/10.213.0.1:7447"
    assert any("root_ca_certificate" in a and "ca.pem" in a for a in l1)
    # agents stay on plain TCP on their host's loopback
    assert l1[l1.index("--listen") + 1].startswith("tcp/127.0.0.1:")


def test_tls_certificates_are_made_per_run(tmp_path):
    from compose.tlsgen import make_certs
    files = make_certs(str(tmp_path / "tls"), "10.213.0.1")
    assert (Path(files["key"]).stat().st_mode & 0o777) == 0o600
    text = subprocess.run(["openssl", "x509", "-in", files["cert"], "-noout", "-text"],
                          capture_output=True, text=True, check=True).stdout
    assert "IP Address:10.213.0.1" in text
    subprocess.run(["openssl", "verify", "-CAfile", files["ca"], files["cert"]], check=True,
                   capture_output=True)


def test_local_plan_picks_free_ports(tmp_path):
    p = resolve(plan_of(), source=str(tmp_path / "s.toml"), name="s")
    rt = rt_for(p, tmp_path)
    assert set(rt.ports) == {"world", "a", "b"} and len(set(rt.ports.values())) == 3
    specs = {s.name: s for s in process_specs(p, rt)}
    w = specs["world"].args
    assert w[w.index("--listen") + 1] == f"tcp/127.0.0.1:{rt.ports['world']}"
    assert host_argv(p, rt, specs["world"])[1:3] == ["-m", "world"]


SSH = {"world": {"host": "w"}, "network": {"insecure": True, "tls": True},
       "hosts": {"w": {"backend": "ssh", "address": "10.0.0.1", "user": "ops",
                       "workdir": "/srv/swarm mesh", "python": "/opt/py/bin/python3"},
                 "r1": {"backend": "ssh", "address": "r1.lab", "agents": 3, "ssh_port": 2222,
                        "identity": "/keys/id"}}}


def test_ssh_command_lines_are_quoted_and_secrets_go_by_stdin(tmp_path):
    p = resolve(SSH, source=str(tmp_path / "s.toml"), name="s")
    rt = rt_for(p, tmp_path)
    specs = {s.name: s for s in process_specs(p, rt)}
    w = host_argv(p, rt, specs["world"])
    assert w[:2] == ["ssh", "-o"] and "ops@10.0.0.1" in w
    remote = w[-1]
    # the remote shell sees one safely quoted command (the workdir has a space)
    assert remote.startswith("cd '/srv/swarm mesh' && ")
    assert "exec env PYTHONUNBUFFERED=1 /opt/py/bin/python3 -m world" in remote
    assert "--listen tls/0.0.0.0:7447" in remote           # a remote world listens on all
    words = shlex.split(remote.split("exec env PYTHONUNBUFFERED=1 ", 1)[1])
    assert words[words.index("--agents") + 1] == "3"
    l = host_argv(p, rt, specs["launcher-r1"])
    assert l[l.index("-p") + 1] == "2222" and l[l.index("-i") + 1] == "/keys/id" and "r1.lab" in l
    assert "--connect tls/10.0.0.1:7447" in l[-1]
    # certificates travel through stdin to mode-0600 files, never on a command line
    assert specs["world"].files and all(k.startswith("/srv/swarm mesh/runs/compose/s/w/tls/")
                                        for k in specs["world"].files)
    argv, src = copy_argv(p.hosts["w"], "/srv/x/tls/world.key", str(tmp_path / "world.key"))
    assert argv[-1] == "umask 077 && mkdir -p /srv/x/tls && cat > /srv/x/tls/world.key"
    assert src.endswith("world.key")
    assert ssh_rm_argv(p.hosts["r1"], ["/a b/creds"])[-1] == "rm -rf '/a b/creds'"


def test_config_prints_the_plan_and_exact_commands(tmp_path):
    f = tmp_path / "ssh.toml"
    f.write_text("""
name = "cmpssh"
[run]
seed = 4
[network]
insecure = true
[world]
host = "w"
[hosts.w]
backend = "ssh"
address = "10.0.0.1"
[hosts.r1]
backend = "ssh"
address = "r1.lab"
agents = 3
""")
    r = subprocess.run([sys.executable, "-m", "compose", "config", str(f)], capture_output=True,
                       text=True, cwd=ROOT, timeout=60, env={"SWARM_COMPOSE_DIR": str(tmp_path)}
                       | _env())
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "run id 'cmpssh', 3 agents" in out and "seed 4" in out
    assert "r1     ssh    r1.lab          agents [0,1,2]" in out
    assert "[world@w] ssh -o BatchMode=yes" in out and "[launcher-r1@r1] ssh" in out
    r = subprocess.run([sys.executable, "-m", "compose", "config", str(f), "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    import json
    d = json.loads(r.stdout)
    assert d["hosts"]["r1"]["agents"] == [0, 1, 2] and d["world_host"] == "w"


def test_config_of_netns_example_lists_namespace_commands():
    r = subprocess.run([sys.executable, "-m", "compose", "config", "examples/three-hosts.toml"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "ip netns add swc-xxxxxx-h1" in r.stdout
    assert "[launcher-h2@h2] ip netns exec swc-xxxxxx-h2" in r.stdout


def _env():
    import os
    return dict(os.environ)


# ------------------------------------------------------------------ netns commands

def test_netns_commands_touch_only_the_runs_namespaces(tmp_path):
    p = resolve(NETNS3, source="s.toml", name="s")
    cmds = netns.setup_commands(p, "swc-abc123", netem=True)
    for c in cmds:
        # every command names a namespace of this run: nothing in the machine's own
        assert ("-n" in c and c[c.index("-n") + 1].startswith("swc-abc123-")) or \
            (c[:3] == ["ip", "netns", "add"] and c[3].startswith("swc-abc123-")) or \
            (c[:3] == ["ip", "netns", "exec"] and c[3].startswith("swc-abc123-")), c
    assert ["ip", "-n", "swc-abc123-sw", "link", "add", "swcbr0", "type", "bridge"] in cmds
    tc = [c for c in cmds if "tc" in c]
    assert len(tc) == 2 and all(c[-3:] == ["netem", "delay", "5ms"] for c in tc)
    with pytest.raises(ValueError):
        netns.setup_commands(p, "eth0; reboot")
    with pytest.raises(ValueError):
        netns.teardown("lo")


def test_shaping_arguments():
    assert netns.netem_args(Link()) == []
    assert netns.netem_args(Link(delay_ms=5, jitter_ms=1, loss=0.02, rate="10mbit")) == \
        ["netem", "delay", "5ms", "1ms", "loss", "2%", "rate", "10mbit"]
    assert netns.kernel_shaping(Link(delay_ms=5), netem=False) == []      # the relay delays
    assert netns.kernel_shaping(Link(rate="1mbit"), netem=False)[:3] == ["tbf", "rate", "1mbit"]
    with pytest.raises(ValueError, match="loss needs tc netem"):
        netns.kernel_shaping(Link(loss=0.1), netem=False)
    assert netns.link_command("swc-abc123", "h2", up=False) == \
        ["ip", "-n", "swc-abc123-sw", "link", "set", "h2", "down"]


# ------------------------------------------------------------------ shaper

def test_release_time_delays_and_never_reorders():
    assert release_time(10.0, 0.0, 0.005, 0.0, 0.5) == pytest.approx(10.005)
    assert release_time(10.0, 0.0, 0.005, 0.002, 1.0) == pytest.approx(10.007)
    # a later chunk with less jitter still leaves after the previous one
    assert release_time(10.001, 10.007, 0.005, 0.002, 0.0) == pytest.approx(10.007)


def test_shaper_relay_really_delays_both_directions(procs):
    """The real relay process on loopback: an echo server behind a 20 ms shaper answers in
    >= 40 ms (20 ms each way)."""
    echo = socket.socket()
    echo.bind(("127.0.0.1", 0))
    echo.listen()
    eport = echo.getsockname()[1]

    def serve_echo():
        c, _ = echo.accept()
        with c:
            while data := c.recv(4096):
                c.sendall(data)
    threading.Thread(target=serve_echo, daemon=True).start()
    sport = free_port()
    p = procs.start(["-m", "compose.shaper", "--listen", f"127.0.0.1:{sport}",
                     "--to", f"127.0.0.1:{eport}", "--delay-ms", "20", "--seed", "1"], name="shaper")
    deadline = time.monotonic() + 20
    while True:
        try:
            c = socket.create_connection(("127.0.0.1", sport), timeout=1)
            break
        except OSError:
            assert time.monotonic() < deadline and p.poll() is None, procs.log(p)
            time.sleep(0.05)
    rtts = []
    with c:
        for i in range(5):
            t = time.monotonic()
            c.sendall(b"ping%d" % i)
            got = b""
            while len(got) < 5:
                got += c.recv(64)
            rtts.append(time.monotonic() - t)
    echo.close()
    assert min(rtts) >= 0.039, rtts
    assert max(rtts) < 1.0, rtts


# ------------------------------------------------------------------ launcher

def test_supervisor_protocol_is_the_same_for_every_owner():
    """The world and the host launchers validate and execute requests with one function:
    only the protocol's ops, only owned agents, each once; respawns always rejoin."""
    msg = Control(origin="faults", seq=1, t=0.0, op="kill", agents=[1, 2, 9, 2], args={})
    assert supervisor_requests(msg, {1, 2, 3}) == [("kill", 1, []), ("kill", 2, [])]
    with pytest.raises(CodecError):
        supervisor_requests(Control(origin="x", seq=2, t=0.0, op="reboot", agents=[1], args={}), {1})
    ok = Control(origin="x", seq=3, t=0.0, op="respawn", agents=[3], args={"agent_args": ["--eta", "1"]})
    assert supervisor_requests(ok, {3}) == [("respawn", 3, ["--eta", "1"])]
    assert respawn_flags(["--eta", "1"]) == ["--eta", "1", "--rejoin"]
    assert respawn_flags(["--rejoin"]) == ["--rejoin"]
    for bad in ("--eta 1", ["x" * 65], ["--a"] * 33):
        with pytest.raises(CodecError):
            supervisor_requests(Control(origin="x", seq=4, t=0.0, op="respawn", agents=[3],
                                        args={"agent_args": bad}), {3})
    assert parse_ids("0-2,7") == [0, 1, 2, 7] and parse_ids("") == []
