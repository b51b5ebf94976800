"""Multi-host figures of ``compose`` on namespace hosts (root): start-up time of ``up`` until
every agent is alive, cross-host latency (one-way, a probe on the first agent host to one on
the last, through their routers and the world's) and agent-to-agent radio latency, with and
without link delay, and the traffic over the inter-host links (packets and bytes per second
on each host's veth, radio messages per second).

  flock /tmp/swarm-heavy.lock python bench/compose_multihost.py            # default set
  python bench/compose_multihost.py --configs 3:12:0,3:12:5 --seconds 8    # hosts:agents:delay_ms

Each configuration is its own ``python -m compose up -d`` of a generated plan (world on h0,
agents spread evenly over h1..h(H-1), recorder off, insecure bus so the probes may join; the
bus's security does not change the routing path). Prints one table, and JSON with --json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = "3:12:0,3:12:5,2:12:0,4:24:0,4:48:0"


def plan_text(name: str, hosts: int, agents: int, delay: float, seconds: float, seed: int) -> str:
    per = [agents // (hosts - 1) + (1 if i < agents % (hosts - 1) else 0) for i in range(hosts - 1)]
    link = f"\nlink = {{ delay_ms = {delay:g} }}" if delay else ""
    text = (f'name = "{name}"\n[run]\nrun = "{name}"\nseed = {seed}\nduration = {seconds:g}\n'
            f'start_timeout = 120\n[network]\nsubnet = "10.213.20.0/24"\ninsecure = true\n'
            f'[world]\nhost = "h0"\n[recorder]\nenabled = false\n[hosts.h0]\nbackend = "netns"\n')
    for i, n in enumerate(per, start=1):
        text += f'[hosts.h{i}]\nbackend = "netns"\nagents = {n}{link}\n'
    return text


def veth_stats(prefix: str) -> dict[str, tuple[int, int]]:
    """(packets, bytes) through each host's veth, both directions, from the switch side."""
    out = subprocess.run(["ip", "-n", f"{prefix}-sw", "-s", "-j", "link", "show"],
                         capture_output=True, text=True, check=True).stdout
    stats = {}
    for link in json.loads(out):
        if link.get("ifname", "").startswith("h"):
            s = link["stats64"]
            stats[link["ifname"]] = (s["rx"]["packets"] + s["tx"]["packets"],
                                     s["rx"]["bytes"] + s["tx"]["bytes"])
    return stats


def pct(v, q):
    return round(float(np.percentile(v, q)), 2) if len(v) else None


def run_one(hosts: int, agents: int, delay: float, seconds: float, seed: int, work: Path) -> dict:
    name = f"cmpb{hosts}x{agents}d{int(delay)}"
    f = work / f"{name}.toml"
    f.write_text(plan_text(name, hosts, agents, delay, seconds, seed))
    env = {**os.environ, "SWARM_COMPOSE_DIR": str(work / "runs"), "PYTHONUNBUFFERED": "1"}
    compose = [sys.executable, "-m", "compose"]
    t0 = time.monotonic()
    r = subprocess.run([*compose, "up", str(f), "-d"], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=300)
    up_wall = time.monotonic() - t0
    if r.returncode != 0:
        subprocess.run([*compose, "down", name, "--name", name], cwd=ROOT, env=env, timeout=120)
        raise RuntimeError(f"up failed:\n{r.stderr[-3000:]}")
    state = json.loads((work / "runs" / name / "state.json").read_text())
    prefix, run_dir = state["prefix"], state["run_dir"]
    probes = []
    try:
        # the probe pair: first agent host -> last agent host (with 2 hosts: -> the world's)
        last = f"h{hosts - 1}" if hosts > 2 else "h0"
        last_ep = "tcp/127.0.0.1:7448" if hosts > 2 else "tcp/10.213.20.1:7447"
        py = sys.executable
        probe = str(ROOT / "bench" / "compose_ping.py")
        pong = subprocess.Popen(["ip", "netns", "exec", f"{prefix}-{last}", py, probe, "pong",
                                 "--run", name, "--connect", last_ep,
                                 "--seconds", f"{seconds - 1:g}"], stdout=subprocess.PIPE,
                                text=True, cwd=ROOT)
        probes.append(pong)
        pong.stdout.readline()              # subscribed
        ping = subprocess.Popen(["ip", "netns", "exec", f"{prefix}-h1", py, probe, "ping",
                                 "--run", name, "--connect", "tcp/127.0.0.1:7448",
                                 "--seconds", f"{seconds - 3:g}"], stdout=subprocess.DEVNULL,
                                cwd=ROOT)
        probes.append(ping)
        s0, ts0 = veth_stats(prefix), time.monotonic()
        out, _ = pong.communicate(timeout=seconds + 30)
        s1, ts1 = veth_stats(prefix), time.monotonic()
        ping.wait(timeout=30)
        lat = json.loads(out.strip().splitlines()[-1])["latency_ms"]
        world = next(p["pid"] for p in state["procs"] if p["name"] == "world")
        deadline = time.monotonic() + seconds + 60
        while os.path.exists(f"/proc/{world}") and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        for p in probes:
            if p.poll() is None:
                p.kill()
                p.wait()
        subprocess.run([*compose, "down", name, "--name", name], cwd=ROOT, env=env,
                       capture_output=True, timeout=120)
    summary = json.loads((Path(run_dir) / "summary.json").read_text())
    dt = ts1 - ts0
    links = {h: {"pkt_s": round((s1[h][0] - s0[h][0]) / dt), "kB_s": round((s1[h][1] - s0[h][1]) / dt / 1e3, 1)}
             for h in s1 if h in s0}
    radio = summary["radio"]
    timing = summary["compose"]["timing"]
    return {"hosts": hosts, "agents": agents, "delay_ms": delay, "up_wall_s": round(up_wall, 2),
            "alive_after_launch_s": timing.get("agents_alive_s"), "up_s": timing.get("up_s"),
            "probe_ms": {"n": len(lat), "p50": pct(lat, 50), "p99": pct(lat, 99)},
            "radio_latency_ms": radio.get("latency_ms"),
            "radio_msgs_s": round((radio["sent"] + radio["delivered"]) / summary["wall_s"]),
            "links": links, "order_steady": summary["order_parameter"]["steady_mean"],
            "rtf": summary["real_time_factor"], "shaping": timing.get("shaping")}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--configs", default=DEFAULT, help=f"hosts:agents:delay_ms,... (default {DEFAULT})")
    p.add_argument("--seconds", type=float, default=10.0, help="run duration per configuration")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    if os.geteuid() != 0:
        print("needs root (network namespaces)", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="cmpbench-") as tmp:
        for c in a.configs.split(","):
            h, n, d = c.split(":")
            rows.append(run_one(int(h), int(n), float(d), a.seconds, a.seed, Path(tmp)))
            print(f"  done {c}: {json.dumps(rows[-1])}", file=sys.stderr, flush=True)
    print(f"{'hosts':>5} {'agents':>6} {'delay':>5} | {'up wall':>7} {'alive':>6} | "
          f"{'x-host p50':>10} {'p99':>7} | {'radio p50':>9} {'p99':>7} | {'radio msg/s':>11} "
          f"{'link pkt/s':>10} {'link kB/s':>9} {'h0 kB/s':>8} | {'order':>6} {'rtf':>5}")
    for r in rows:
        links = [v for h, v in r["links"].items() if h != "h0"]
        pk = round(np.mean([l["pkt_s"] for l in links])) if links else 0
        kb = round(float(np.mean([l["kB_s"] for l in links])), 1) if links else 0
        rl = r["radio_latency_ms"] or {}
        print(f"{r['hosts']:>5} {r['agents']:>6} {r['delay_ms']:>5g} | {r['up_wall_s']:>6.2f}s "
              f"{r['alive_after_launch_s']:>5.2f}s | {r['probe_ms']['p50']:>8}ms "
              f"{r['probe_ms']['p99']:>5}ms | {round(rl.get('p50', 0), 2):>7}ms {round(rl.get('p99', 0), 2):>5}ms | "
              f"{r['radio_msgs_s']:>11} {pk:>10} {kb:>9} {r['links'].get('h0', {}).get('kB_s', 0):>8} | "
              f"{r['order_steady']:>6} {r['rtf']:>5}")
    print("up wall: `compose up -d` command start to every agent alive (target <= 5 s for 12 "
          "agents on 3 hosts); alive: launchers started -> all alive; x-host: one-way probe "
          "h1 -> last host via 3 routers; radio: agent heartbeat -> neighbour agent via the "
          "world broker; link: mean per agent host veth, both directions (h0: the world host's veth); shaping: "
          f"{rows[0]['shaping'] if rows else '-'}")
    if a.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
