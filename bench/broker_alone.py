"""The radio broker alone: deliveries per second it sustains, and the latency it adds.

Why: the broker is on every agent-to-agent path; it must scale with deliveries, not with
Python calls. This runs it with synthetic senders and receivers and no agents: a router
(this process), a truth publisher (this process: n fixed positions on a grid whose spacing
gives the wanted radio degree), sender processes that broadcast a Heartbeat for each of
their ids once per tick, every sender on the same wall-clock phase (as the agents do: they
tick when their sensor reading arrives, the same moment for the whole swarm), and receiver
processes that count every delivered packet and measure its latency (arrival - sender
stamp; the channel is configured with no delay and no loss, so all of it is added by the
broker and the bus). For each offered load it runs the new broker (``python -m
world.broker``: batched per receiver, vectorized routing) and the per-packet broker the
project had before (bench/legacy_broker.py), side by side in the same run.

    python bench/broker_alone.py                         # n=200, degree ~20, 5..50 Hz
    python bench/broker_alone.py --agents 200 --rates 10 25 50 --seconds 8 --json out.json

Target: >= 100,000 deliveries/s with p99 added latency <= 5 ms.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from mesh.procs import free_port  # noqa: E402
import msgpack  # noqa: E402
import numpy as np  # noqa: E402

RANGE = 6.0
SAMPLE = 4          # receivers time one message in SAMPLE (counting stays exact), so their
                    # own decoding does not queue what they measure


def grid(n: int, degree: float) -> np.ndarray:
    """n points on a square grid whose spacing gives about ``degree`` neighbours in RANGE."""
    spacing = RANGE * math.sqrt(math.pi / max(degree, 1.0))
    cols = math.ceil(math.sqrt(n))
    return np.array([[(k % cols) * spacing + 1.0, (k // cols) * spacing + 1.0]
                     for k in range(n)])


def client(port: int):
    from mesh.transport import client as client_transport
    return client_transport(f"tcp/127.0.0.1:{port}").open(retry_s=10.0)


# ------------------------------------------------------------------------------ roles
def sender(port: int, run: str, ids: list[int], rate: float, start: float, end: float) -> None:
    from mesh.codec import encode
    from mesh.keys import Keys
    from mesh.messages import Heartbeat
    import zenoh
    keys = Keys(run)
    s = client(port)
    pubs = {i: s.declare_publisher(keys.radio_tx(i), express=True,
                                   congestion_control=zenoh.CongestionControl.DROP)
            for i in ids}
    period = 1.0 / rate
    seq = 0
    time.sleep(max(0.0, start - time.time()))
    while time.time() < end:
        nxt = (math.floor(time.time() / period) + 1) * period      # the shared phase
        time.sleep(max(0.0, nxt - time.time()))
        seq += 1
        for i in ids:
            pubs[i].put(encode(Heartbeat(id=i, seq=seq, t=time.time(), x=0.0, y=0.0,
                                         vx=0.0, vy=0.0, heading=0.0)))
    print(json.dumps({"sent": seq * len(ids)}), flush=True)
    s.close()


def receiver(port: int, run: str, digits: list[int], start: float, end: float) -> None:
    """Counts the deliveries to every receiver whose id ends in one of ``digits`` (one
    wildcard subscription per digit: ``radio/rx/$*3`` is 3, 13, 23, ...) of packets sent
    in [start, end], and times a sample of them."""
    from mesh.keys import Keys
    import zenoh
    keys = Keys(run)
    s = client(port)
    subs = [s.declare_subscriber(keys.radio_rx(f"$*{d}"), zenoh.handlers.RingChannel(1 << 16))
            for d in digits]
    lat: list[float] = []
    packets = seen = 0
    unpack = msgpack.unpackb
    while time.time() < end + 3.0:
        got = False
        for sub in subs:
            while (smp := sub.try_recv()) is not None:
                got = True
                now = time.time()
                d = unpack(smp.payload.to_bytes(), raw=False)
                if d.get("k") == "rxb":        # a batch (its packets were sent within a
                    pks = d["pk"]              # flush of each other: time by the first)
                    t = unpack(pks[0], raw=False)["t"] if pks else 0.0
                else:                          # one packet per message (per-packet broker)
                    pks, t = None, d["t"]
                if not start <= t <= end:
                    continue
                seen += 1
                packets += 1 if pks is None else len(pks)
                if seen % SAMPLE == 0:
                    lat += [now - t] if pks is None else [now - unpack(p, raw=False)["t"]
                                                          for p in pks]
        if not got:
            time.sleep(0.0002)
    a = np.asarray(lat) * 1000.0 if lat else np.zeros(1)
    print(json.dumps({"packets": packets, "lat": [float(x) for x in a]}), flush=True)
    s.close()


# ------------------------------------------------------------------------------ driver
def run_case(kind: str, n: int, degree: float, rate: float, seconds: float, senders: int,
             receivers: int) -> dict:
    from mesh.codec import decode, encode
    from mesh.keys import Keys
    from mesh.messages import RadioStats, Truth
    from mesh.transport import router
    from procstat import cpu_seconds
    port, run = free_port(), f"ba{kind}{int(rate)}"
    keys = Keys(run)
    session = router(f"tcp/127.0.0.1:{port}").open()
    pos = grid(n, degree)
    from scipy.spatial import cKDTree
    links = 2 * len(cKDTree(pos).query_pairs(RANGE))      # directed links in range
    truth = Truth(seq=0, t=time.time(), sim_t=0.0, ids=list(range(n)), x=pos[:, 0].tolist(),
                  y=pos[:, 1].tolist(), vx=[0.0] * n, vy=[0.0] * n)
    pub_truth = session.declare_publisher(keys.truth)
    stats: list = []
    sub_stats = session.declare_subscriber(
        keys.radio_stats, lambda smp: stats.append(decode(smp.payload.to_bytes(),
                                                          expect=RadioStats)))
    radio = json.dumps({"range": RANGE, "base_loss": 0.0, "edge_loss": 0.0})
    common = ["--run", run, "--agents", str(n), "--connect", f"tcp/127.0.0.1:{port}",
              "--radio", radio]
    if kind == "batched":
        cmd = [sys.executable, "-m", "world.broker", *common, "--rate", str(rate)]
    else:
        cmd = [sys.executable, str(ROOT / "bench" / "legacy_broker.py"), *common]
    broker = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 20
    while not stats and time.monotonic() < deadline:
        pub_truth.put(encode(truth))
        time.sleep(0.05)
    warmup = 2.0
    me = str(Path(__file__).resolve())
    start = time.time() + 3.0                     # every process is up and subscribed
    window = ["--start", str(start + warmup), "--end", str(start + warmup + seconds)]
    rx = [subprocess.Popen([sys.executable, me, "--role", "receiver", "--port", str(port),
                            "--run", run, "--ids", f"{k}:10:{receivers}", *window],
                           cwd=ROOT, stdout=subprocess.PIPE) for k in range(receivers)]
    tx = [subprocess.Popen([sys.executable, me, "--role", "sender", "--port", str(port),
                            "--run", run, "--ids", f"{k}:{n}:{senders}", "--rate", str(rate),
                            "--start", str(start), "--end", str(start + warmup + seconds)],
                           cwd=ROOT, stdout=subprocess.PIPE) for k in range(senders)]
    cpu0 = None
    while any(p.poll() is None for p in tx):
        truth.seq += 1
        truth.t = time.time()
        pub_truth.put(encode(truth))
        if cpu0 is None and time.time() > start + warmup:
            cpu0, c_t0 = cpu_seconds(broker.pid), time.monotonic()
        time.sleep(0.05)
    cpu1, c_t1 = cpu_seconds(broker.pid), time.monotonic()
    sent = sum(json.loads(p.communicate()[0])["sent"] for p in tx)
    outs = [json.loads(p.communicate()[0]) for p in rx]
    broker.terminate()
    broker.wait(timeout=10)
    sub_stats.undeclare()
    session.close()
    lat = np.concatenate([np.asarray(o["lat"]) for o in outs])
    packets = sum(o["packets"] for o in outs)
    offered = links * rate
    return {"broker": kind, "agents": n, "rate_hz": rate, "degree": round(links / n, 2),
            "offered_deliveries_s": round(offered),
            "delivered_s": round(packets / seconds),
            "delivered_fraction": round(packets / max(1.0, offered * seconds), 3),
            "latency_ms": {"p50": round(float(np.percentile(lat, 50)), 2),
                           "p99": round(float(np.percentile(lat, 99)), 2),
                           "max": round(float(lat.max()), 2)},
            "broker_cores": round((cpu1 - cpu0) / (c_t1 - c_t0), 3) if cpu0 is not None else None,
            "sent": sent,
            "batches": (stats[-1].counters.get("batches") if stats else None),
            "broker_counters": dict(stats[-1].counters) if stats else None,
            "broker_publish_latency_ms": stats[-1].latency_ms if stats else None}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--role", default="driver", choices=("driver", "sender", "receiver"))
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--run", default="ba")
    p.add_argument("--ids", default="0:1:1",
                   help="k:n:parts: this process's share of ids (receivers: of last digits)")
    p.add_argument("--rate", type=float, default=20.0)
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--start", type=float, default=0.0, help="(roles) wall-clock start")
    p.add_argument("--end", type=float, default=0.0, help="(roles) wall-clock end")
    p.add_argument("--agents", type=int, default=200)
    p.add_argument("--degree", type=float, default=20.0)
    p.add_argument("--rates", type=float, nargs="*", default=[5.0, 10.0, 25.0, 50.0])
    p.add_argument("--brokers", nargs="*", default=["batched", "per-packet"])
    p.add_argument("--senders", type=int, default=2)
    p.add_argument("--receivers", type=int, default=4)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    if a.role != "driver":
        k, n, parts = (int(x) for x in a.ids.split(":"))
        ids = list(range(k, n, parts))
        if a.role == "sender":
            sender(a.port, a.run, ids, a.rate, a.start, a.end)
        else:
            receiver(a.port, a.run, ids, a.start, a.end)
        return 0
    print(f"machine: {os.cpu_count()} CPUs, {os.uname().machine}; python "
          f"{sys.version.split()[0]}; load average before: {os.getloadavg()[0]:.2f}; "
          f"{a.agents} ids, degree ~{a.degree}, {a.senders} sender and {a.receivers} "
          f"receiver processes, {a.seconds:.0f} s per case")
    print(f"{'broker':>10} {'Hz':>4} {'offered/s':>10} {'delivered/s':>12} {'frac':>6} "
          f"{'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'cores':>6} {'pk/batch':>8}")
    rows = []
    for rate in a.rates:
        for kind in a.brokers:
            r = run_case(kind, a.agents, a.degree, rate, a.seconds, a.senders, a.receivers)
            rows.append(r)
            per = (f"{r['delivered_s'] * a.seconds / r['batches']:.1f}"
                   if r.get("batches") else "-")
            L = r["latency_ms"]
            print(f"{kind:>10} {rate:>4.0f} {r['offered_deliveries_s']:>10} "
                  f"{r['delivered_s']:>12} {r['delivered_fraction']:>6.3f} {L['p50']:>7.2f} "
                  f"{L['p99']:>7.2f} {L['max']:>7.1f} {r['broker_cores'] or 0:>6.2f} {per:>8}",
                  flush=True)
    best = {k: max([r["delivered_s"] for r in rows if r["broker"] == k
                    and r["latency_ms"]["p99"] <= 5.0 and r["delivered_fraction"] >= 0.99]
                   or [0]) for k in a.brokers}
    for k, v in best.items():
        print(f"{k}: most deliveries/s sustained with p99 <= 5 ms and >= 99 % delivered: {v}")
    print(f"target >= 100,000 deliveries/s: {'MET' if best.get('batched', 0) >= 100_000 else 'NOT MET'}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
