"""Scale of the process mesh: n agent processes at a control rate, on this machine.

Why: the product's promise is "every agent its own OS process with its own Zenoh session";
this measures what that costs and whether the world keeps real time. For each configuration it
starts a real ``python -m world`` (which spawns the agents), samples every process of the run
from /proc while it flies (CPU seconds, RSS, PSS), and reads the world's summary for the
real-time factor, radio latency (agent-measured, send to receive through the radio broker) and
world tick time.

    python bench/mesh_scale.py                      # n = 12, 24, 48, 96 at 20 Hz + 12 at 50 Hz
    python bench/mesh_scale.py --configs 12@50 96@20 --duration 20 --json out.json

Targets (issue 2): 12 agents at 50 Hz with radio p99 <= 3 ms; 96 agents at 20 Hz with
real-time factor >= 0.99 and radio p99 <= 10 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from procstat import cpu_seconds, descendants, memory_kb  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_one(n: int, rate: float, duration: float, seed: int, record: bool,
            scenario: str = "flock_scale", nice: int = 0) -> dict:
    port, run = free_port(), f"scale{n}x{int(rate)}"
    with tempfile.TemporaryDirectory(prefix="mesh-scale-") as tmp:
        summary = Path(tmp) / "summary.json"
        cmd = [sys.executable, "-m", "world", "--agents", str(n), "--rate", str(rate),
               "--duration", str(duration), "--seed", str(seed), "--scenario", scenario,
               "--listen", f"tcp/127.0.0.1:{port}", "--run", run, "--summary", str(summary),
               "--no-progress", "--agent-nice", str(nice)] + ([] if record else ["--no-record"])
        t0 = time.monotonic()
        world = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, start_new_session=True)
        cpu: dict[int, float] = {}
        mem_samples: list[tuple[int, int, int]] = []    # (n procs, rss kB, pss kB)
        agents_seen = 0
        while world.poll() is None:
            pids = [world.pid] + descendants(world.pid)
            for p in pids:
                c = cpu_seconds(p)
                if c is not None:
                    cpu[p] = max(cpu.get(p, 0.0), c)
            if len(pids) >= n + 1:      # everyone up: sample memory
                agents_seen = max(agents_seen, len(pids) - 1)
                mems = [m for m in (memory_kb(p) for p in pids) if m]
                mem_samples.append((len(mems), sum(m[0] for m in mems), sum(m[1] for m in mems)))
            time.sleep(0.5)
        wall = time.monotonic() - t0
        if world.returncode != 0 or not summary.exists():
            return {"agents": n, "rate_hz": rate, "error": f"world exited {world.returncode}"}
        s = json.loads(summary.read_text())
    # the last complete sample of steady flight (not the teardown)
    full = [m for m in mem_samples if m[0] >= n + 1] or mem_samples or [(0, 0, 0)]
    mid = full[len(full) // 2]
    cpu_total = sum(cpu.values())
    return {
        "agents": n, "rate_hz": rate, "duration_s": s["duration_s"],
        "real_time_factor": s["real_time_factor"],
        "radio_latency_ms": s["radio"]["latency_ms"],
        "world_tick_ms": s.get("world_tick_ms"),
        "mean_degree": s["radio"]["mean_degree"],
        "order_steady": s["order_parameter"]["steady_mean"],
        "agents_alive_end": s["agents_alive_end"],
        "wall_s": round(wall, 1),
        "cpu_s_total": round(cpu_total, 1),
        "cpu_cores_avg": round(cpu_total / wall, 2),
        "rss_mb_total": round(mid[1] / 1024, 1), "pss_mb_total": round(mid[2] / 1024, 1),
        "pss_mb_per_agent": round(mid[2] / 1024 / max(1, n), 1),
        "processes_sampled": mid[0],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--configs", nargs="*", default=["12@20", "24@20", "48@20", "96@20", "12@50"],
                   help="N@HZ items (default: %(default)s)")
    p.add_argument("--duration", type=float, default=20.0, help="sim seconds per run")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--record", action="store_true", help="also run the recorder")
    p.add_argument("--scenario", default="flock_scale",
                   help="constant density by default, so the radio degree stays ~8-10")
    p.add_argument("--json", default=None, help="write the rows here")
    p.add_argument("--agent-nice", type=int, default=0,
                   help="world --agent-nice: agents below the world's CPU priority")
    args = p.parse_args(argv)
    rows = []
    print(f"machine: {os.cpu_count()} CPUs, {os.uname().machine}; python {sys.version.split()[0]};"
          f" scenario {args.scenario}; agent nice {args.agent_nice};"
          f" load average before: {os.getloadavg()[0]:.2f}")
    hdr = (f"{'n':>4} {'Hz':>4} {'RTF':>7} {'lat p50':>8} {'lat p99':>8} {'tick p50':>9} "
           f"{'tick p99':>9} {'degree':>6} {'CPU s':>7} {'cores':>6} {'RSS MB':>8} {'PSS MB':>8} {'PSS/ag':>7}"
           f" {'order':>6}")
    print(hdr)
    for item in args.configs:
        n, _, hz = item.partition("@")
        r = run_one(int(n), float(hz or 20), args.duration, args.seed, args.record,
                    args.scenario, args.agent_nice)
        rows.append(r)
        if "error" in r:
            print(f"{r['agents']:>4} {r['rate_hz']:>4.0f} {r['error']}")
            continue
        lat, tick = r["radio_latency_ms"], r["world_tick_ms"] or {}
        print(f"{r['agents']:>4} {r['rate_hz']:>4.0f} {r['real_time_factor']:>7.4f} "
              f"{lat['p50']:>8.2f} {lat['p99']:>8.2f} {tick.get('p50', 0):>9.3f} "
              f"{tick.get('p99', 0):>9.3f} {r['mean_degree']:>6.1f} {r['cpu_s_total']:>7.1f} {r['cpu_cores_avg']:>6.2f} "
              f"{r['rss_mb_total']:>8.1f} {r['pss_mb_total']:>8.1f} {r['pss_mb_per_agent']:>7.1f}"
              f" {r['order_steady'] or 0:>6.3f}", flush=True)
    targets = []
    for r in rows:
        if "error" in r:
            continue
        if r["agents"] == 12 and r["rate_hz"] == 50:
            targets.append(("12@50Hz radio p99 <= 3 ms", r["radio_latency_ms"]["p99"] <= 3.0,
                            f"{r['radio_latency_ms']['p99']:.2f} ms"))
        if r["agents"] == 96 and r["rate_hz"] == 20:
            targets.append(("96@20Hz RTF >= 0.99", r["real_time_factor"] >= 0.99,
                            f"{r['real_time_factor']:.4f}"))
            targets.append(("96@20Hz radio p99 <= 10 ms", r["radio_latency_ms"]["p99"] <= 10.0,
                            f"{r['radio_latency_ms']['p99']:.2f} ms"))
    for name, ok, got in targets:
        print(f"target {name}: {'MET' if ok else 'NOT MET'} ({got})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
