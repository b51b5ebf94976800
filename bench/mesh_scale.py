"""Scale of the process mesh: n agent processes at a control rate, on this machine.

Why: the product's promise is "every agent its own OS process with its own Zenoh session";
this measures what that costs and whether the swarm still works as it grows: not only the
real-time factor (physics can keep time while the radio lags seconds behind) but the radio's
latency and late drops, the order parameter, and the message complexity (deliveries per
round against n x degree and n(n-1)). For each configuration it starts a real
``python -m world`` (which spawns the radio broker, the recorder and the agents), samples
every process of the run from /proc while it flies (steady-state CPU per role, PSS) and reads
the world's summary.

    python bench/mesh_scale.py                                  # the milestone set below
    python bench/mesh_scale.py --configs 96@20 192@10 --duration 20 --json out.json
    python bench/mesh_scale.py --configs 30@20:flock            # fixed arena, dense (degree ~20)
    python bench/mesh_scale.py --configs 12@20:mission 30@20:mission --duration 60   # the default mission

A config is ``N@HZ`` (constant density: the flock_scale scenario, 11 m^2 per agent) or
``N@HZ:SCENARIO`` (that scenario's arena, e.g. ``flock``: 30 agents in 40 x 40 m starting in
an 8 x 8 m square, everyone within range of nearly everyone). Recorder and secure bus are on
(``--no-record`` to leave the recorder out), agents at the world's priority.

Targets: 30 dense @ 20 Hz radio p99 <= 20 ms and order >= 0.95; 96 @ 20 Hz RTF >= 0.99, radio
p99 <= 20 ms, order >= 0.95; 192 @ 10 Hz RTF >= 0.99, radio p99 <= 50 ms. The default
mission (``N@HZ:mission``, the run ends when every task is serviced): at 30 agents RTF >= 0.99,
radio p99 <= 25 ms, every task serviced, 0 agent-agent collisions; an agent process <= 0.02
core at 20 Hz.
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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from mesh.procs import free_port  # noqa: E402
from procstat import cmdline, cpu_seconds, descendants, memory_kb  # noqa: E402

DEFAULT = ["12@20", "24@20", "48@20", "96@20", "192@10", "30@20:flock"]


def role(pid: int, world: int) -> str:
    if pid == world:
        return "world"
    c = cmdline(pid)
    for name, mark in (("broker", "world.broker"), ("recorder", "-m recorder"),
                       ("agent", "-m agent")):
        if mark in c:
            return name
    return "other"


def run_one(n: int, rate: float, duration: float, seed: int, record: bool,
            scenario: str = "flock_scale", warm: float = 5.0) -> dict:
    port, run = free_port(), f"scale{n}x{int(rate)}"
    with tempfile.TemporaryDirectory(prefix="mesh-scale-") as tmp:
        summary = Path(tmp) / "summary.json"
        cmd = [sys.executable, "-m", "world", "--agents", str(n), "--rate", str(rate),
               "--duration", str(duration), "--seed", str(seed), "--scenario", scenario,
               "--listen", f"tcp/127.0.0.1:{port}", "--run", run, "--summary", str(summary),
               "--no-progress"]
        if record:
            cmd += ["--record", str(Path(tmp) / "run.mcap")]
        else:
            cmd += ["--no-record"]
        t0 = time.monotonic()
        world = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, start_new_session=True)
        t_up = None                     # when every agent process exists
        c0: dict[int, float] = {}
        c1: dict[int, float] = {}
        roles: dict[int, str] = {}
        w0 = w1 = 0.0
        mem: list[tuple[int, int]] = []
        while world.poll() is None:
            pids = [world.pid] + descendants(world.pid)
            for p in pids:
                if roles.get(p, "other") == "other":    # (a fresh child is not exec'd yet)
                    roles[p] = role(p, world.pid)
            agents = sum(1 for p in pids if roles.get(p) == "agent")
            now = time.monotonic()
            if t_up is None and agents >= n:
                t_up = now
            # steady state: from `warm` s after everyone is up until 2 s before the end
            if t_up is not None and not c0 and now - t_up >= warm:
                c0 = {p: cpu_seconds(p) or 0.0 for p in pids}
                w0 = now
            if c0 and now - w0 <= max(1.0, duration - warm - 4.0):
                c1 = {p: cpu_seconds(p) or 0.0 for p in pids if p in c0}
                w1 = now
                ms = [memory_kb(p) for p in pids if roles.get(p) == "agent"]
                ms = [m for m in ms if m]
                if len(ms) >= n:
                    mem.append((sum(m[0] for m in ms), sum(m[1] for m in ms)))
            time.sleep(0.5)
        wall = time.monotonic() - t0
        if world.returncode != 0 or not summary.exists():
            return {"agents": n, "rate_hz": rate, "scenario": scenario,
                    "error": f"world exited {world.returncode}"}
        s = json.loads(summary.read_text())
    cores: dict[str, float] = {}
    span = max(1e-9, w1 - w0)
    for p, c in c1.items():
        r = roles.get(p, "other")
        cores[r] = cores.get(r, 0.0) + (c - c0.get(p, 0.0)) / span
    rss, pss = mem[len(mem) // 2] if mem else (0, 0)
    r = s["radio"]
    return {
        "agents": n, "rate_hz": rate, "scenario": scenario, "duration_s": s["duration_s"],
        "real_time_factor": s["real_time_factor"],
        "radio_latency_ms": r["latency_ms"], "broker_latency_ms": r.get("broker_latency_ms"),
        "late": r.get("late", {}).get("total"), "delivered": r["delivered"],
        "late_fraction": round(r.get("late", {}).get("total", 0) / max(1, r["delivered"]), 5),
        "lag_warned": r.get("lag_warned"),
        "world_tick_ms": s.get("world_tick_ms"),
        "mean_degree": r["mean_degree"],
        "deliveries_per_round": r["deliveries_per_round"], "n_times_degree": r["n_times_degree"],
        "all_to_all_per_round": r["all_to_all_per_round"],
        "order_steady": s["order_parameter"]["steady_mean"],
        # the mission's own figures (None where the scenario has no tasks)
        "tasks_serviced": (s.get("allocation") or {}).get("serviced"),
        "tasks_total": len((s.get("allocation") or {}).get("task_xy") or []) or None,
        "all_serviced_s": (s.get("allocation") or {}).get("all_serviced_s"),
        "collisions": s.get("collisions", {}).get("judge_agent_agent"),
        "agents_alive_end": s["agents_alive_end"],
        "recording": {k: (s.get("recording") or {}).get(k) for k in ("messages", "gaps", "lost")},
        "wall_s": round(wall, 1),
        "cores": {k: round(v, 3) for k, v in sorted(cores.items())},
        "cores_total": round(sum(cores.values()), 3),
        "agent_core_each": round(cores.get("agent", 0.0) / n, 4),
        "pss_mb_per_agent": round(pss / 1024 / n, 1), "rss_mb_per_agent": round(rss / 1024 / n, 1),
    }


def targets(rows: list[dict]) -> list[tuple[str, bool, str]]:
    out = []
    for r in rows:
        if "error" in r:           # a failed run misses every target it was run for
            out.append((f"run {r.get('agents', '?')} agents completes", False,
                        str(r["error"])[:80]))
            continue
        n, hz, sc = r["agents"], r["rate_hz"], r["scenario"]
        p99 = r["radio_latency_ms"]["p99"] or 0.0
        if sc == "flock" and n == 30:
            out.append((f"30 dense @ {hz:.0f} Hz radio p99 <= 20 ms", p99 <= 20.0, f"{p99:.1f} ms"))
            out.append(("30 dense order >= 0.95", (r["order_steady"] or 0) >= 0.95,
                        f"{r['order_steady']}"))
        if sc == "flock_scale" and (n, hz) == (96, 20):
            out.append(("96 @ 20 Hz RTF >= 0.99", r["real_time_factor"] >= 0.99,
                        f"{r['real_time_factor']}"))
            out.append(("96 @ 20 Hz radio p99 <= 20 ms", p99 <= 20.0, f"{p99:.1f} ms"))
            out.append(("96 @ 20 Hz order >= 0.95", (r["order_steady"] or 0) >= 0.95,
                        f"{r['order_steady']}"))
        if sc == "mission" and n in (30, 48):
            out.append((f"mission {n} @ {hz:.0f} Hz RTF >= 0.99", r["real_time_factor"] >= 0.99,
                        f"{r['real_time_factor']}"))
            if n == 30:
                out.append(("mission 30 radio p99 <= 25 ms", p99 <= 25.0, f"{p99:.1f} ms"))
                out.append(("mission 30 every task serviced",
                            r["tasks_total"] is not None
                            and r["tasks_serviced"] == r["tasks_total"],
                            f"{r['tasks_serviced']}/{r['tasks_total']}"))
                out.append(("mission 30 agent-agent collisions 0", r["collisions"] == 0,
                            f"{r['collisions']}"))
        if sc == "mission":
            out.append((f"mission {n}: agent process <= 0.02 core", r["agent_core_each"] <= 0.02,
                        f"{r['agent_core_each']:.4f}"))
        if sc == "flock_scale" and (n, hz) == (192, 10):
            out.append(("192 @ 10 Hz RTF >= 0.99", r["real_time_factor"] >= 0.99,
                        f"{r['real_time_factor']}"))
            out.append(("192 @ 10 Hz radio p99 <= 50 ms", p99 <= 50.0, f"{p99:.1f} ms"))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--configs", nargs="*", default=DEFAULT,
                   help="N@HZ or N@HZ:SCENARIO items (default: %(default)s)")
    p.add_argument("--duration", type=float, default=25.0, help="sim seconds per run")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-record", action="store_true", help="leave the recorder out")
    p.add_argument("--json", default=None, help="write the rows here")
    args = p.parse_args(argv)
    rows = []
    print(f"machine: {os.cpu_count()} CPUs, {os.uname().machine}; python {sys.version.split()[0]};"
          f" recorder {'off' if args.no_record else 'on'}, secure bus on; load average before: "
          f"{os.getloadavg()[0]:.2f}")
    print(f"{'config':>14} {'RTF':>6} {'lat p50':>7} {'p99':>7} {'late %':>6} {'degree':>6} "
          f"{'del/round':>9} {'n*d':>7} {'n(n-1)':>7} {'order':>6} {'cores':>5} "
          f"{'agent':>5} {'world':>5} {'broker':>6} {'rec':>5} {'core/ag':>7} {'PSS/ag':>6}")
    for item in args.configs:
        spec, _, sc = item.partition(":")
        n, _, hz = spec.partition("@")
        r = run_one(int(n), float(hz or 20), args.duration, args.seed, not args.no_record,
                    sc or "flock_scale")
        rows.append(r)
        if "error" in r:
            print(f"{item:>14} {r['error']}", flush=True)
            continue
        lat, c = r["radio_latency_ms"], r["cores"]
        print(f"{item:>14} {r['real_time_factor']:>6.3f} {lat['p50'] or 0:>7.1f} "
              f"{lat['p99'] or 0:>7.1f} {100 * r['late_fraction']:>6.2f} {r['mean_degree']:>6.1f} "
              f"{r['deliveries_per_round']:>9.0f} {r['n_times_degree']:>7.0f} "
              f"{r['all_to_all_per_round']:>7} {r['order_steady'] or 0:>6.3f} "
              f"{r['cores_total']:>5.2f} {c.get('agent', 0):>5.2f} {c.get('world', 0):>5.2f} "
              f"{c.get('broker', 0):>6.2f} {c.get('recorder', 0):>5.2f} "
              f"{r['agent_core_each']:>7.4f} {r['pss_mb_per_agent']:>6.1f}", flush=True)
        if r["tasks_total"]:
            print(f"{'':>14} tasks serviced {r['tasks_serviced']}/{r['tasks_total']}, all by "
                  f"{r['all_serviced_s']} s; agent-agent collisions {r['collisions']}", flush=True)
    for name, ok, got in targets(rows):
        print(f"target {name}: {'MET' if ok else 'NOT MET'} ({got})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
