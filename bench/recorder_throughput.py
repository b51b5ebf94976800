"""How much the recorder keeps, with zero loss, and what it costs. Prints its figures.

1. Synthetic load: this process is a Zenoh router; ``python -m recorder record`` connects as
   in a real run; publisher processes put Heartbeats on ``radio/tx/<i>`` (``--senders`` ids,
   each numbered from 1) at a fixed offered rate for ``--seconds``. Reported per rate:
   offered msg/s, recorded, missing (sent - recorded), sequence gaps, lost, how long the
   recorder took to drain its queue after the last put (its stats come once a second, so
   under ~1.5 s means it kept up), sustained msg/s (recorded / time from the first put to
   drained: a lower bound), file bytes per message, recorder CPU (cores).
2. Real swarms: ``python -m world --agents N --scenario S`` (default flock) with its default
   recording; the recorder's account from the summary, and its CPU share (of world + agents +
   recorder CPU seconds, sampled from /proc).

    flock /tmp/swarm-heavy.lock python bench/recorder_throughput.py --rates 20000 50000 \\
        --swarms 12 48 --port 7620
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mesh.codec import CodecError, decode, encode  # noqa: E402
from mesh.keys import Keys  # noqa: E402
from mesh.messages import Heartbeat, RecorderStats  # noqa: E402
from mesh.transport import Transport  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
from procstat import cmdline, cpu_seconds as cpu_s, descendants  # noqa: E402


# ---------------------------------------------------------------- publisher (child process)
def publish(args) -> None:
    import zenoh
    keys = Keys(args.run)
    s = Transport(mode="client", connect=[args.connect]).open(retry_s=10)
    ids = range(args.index, args.senders, args.procs)
    pubs = {i: s.declare_publisher(keys.radio_tx(i), express=False,
                                   congestion_control=zenoh.CongestionControl.BLOCK)
            for i in ids}
    time.sleep(1.0)
    seq = {i: 0 for i in ids}
    rate = args.rate / args.procs
    t0 = time.monotonic()
    n = 0
    order = list(ids)
    while True:
        el = time.monotonic() - t0
        if el >= args.seconds:
            break
        due = int(el * rate)
        while n < due:
            i = order[n % len(order)]
            seq[i] += 1
            pubs[i].put(encode(Heartbeat(id=i, seq=seq[i], t=time.time(), x=1.0, y=2.0,
                                         vx=0.1, vy=0.2, heading=0.3)))
            n += 1
        time.sleep(0.0005)
    wall = time.monotonic() - t0
    time.sleep(0.5)
    s.close()
    print(json.dumps({"sent": n, "wall": wall, "seq": seq, "t0": time.time() - wall - 0.5}))


# ---------------------------------------------------------------- synthetic load
class Stats:
    def __init__(self, session, keys: Keys, path: str):
        self.last: RecorderStats | None = None
        self.path = path
        self.ready = threading.Event()
        self.sub = session.declare_subscriber(keys.recorder_stats, self._on)

    def _on(self, sample):
        try:
            s = decode(sample.payload.to_bytes(), expect=RecorderStats)
        except CodecError:
            return
        if s.path == self.path:
            self.last = s
            self.ready.set()


def _tx(s: RecorderStats) -> int:
    """Heartbeats the recorder has written (its own stats messages are not counted)."""
    return (s.ext.get("streams") or {}).get("/radio/tx", {}).get("received", 0)


def synthetic(rate: int, seconds: float, senders: int, procs: int, port: int,
              tmp: Path) -> dict:
    run = f"recb{rate}"
    keys = Keys(run)
    ep = f"tcp/127.0.0.1:{port}"
    session = Transport(mode="router", listen=[ep]).open()
    path = str(tmp / f"{run}.mcap")
    stats = Stats(session, keys, path)
    rec = subprocess.Popen([sys.executable, "-m", "recorder", "record", "--run", run, "-o", path,
                            "--connect", ep], cwd=ROOT, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        if not stats.ready.wait(30):
            raise SystemExit("recorder did not come up")
        pubs = [subprocess.Popen([sys.executable, __file__, "--publish", "--connect", ep,
                                  "--run", run, "--rate", str(rate), "--seconds", str(seconds),
                                  "--senders", str(senders), "--procs", str(procs),
                                  "--index", str(k)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
                for k in range(procs)]
        outs = [json.loads(p.communicate(timeout=seconds + 60)[0]) for p in pubs]
        t_end_pub = time.time()
        sent = sum(o["sent"] for o in outs)
        t_first = min(o["t0"] for o in outs)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:     # drained: everything sent is written
            s = stats.last
            if s is not None and _tx(s) >= sent and s.ext.get("queue", 1) == 0:
                break
            time.sleep(0.05)
        t_drained = stats.last.t if stats.last else time.time()   # its stats' own clock
        rec_cpu = cpu_s(rec.pid)
        rec.send_signal(signal.SIGTERM)
        rec.wait(timeout=60)
        time.sleep(0.3)
        s = stats.last
        offered = sent / max(o["wall"] for o in outs)
        written = _tx(s) if s else 0
        return {"rate_target": rate, "offered_msg_s": round(offered), "sent": sent,
                "recorded": written, "missing": sent - written, "gaps": s.gaps if s else None,
                "lost": s.lost if s else None, "drain_lag_s": round(t_drained - t_end_pub, 2),
                "kept_up": t_drained - t_end_pub < 1.5,     # stats come once a second
                "sustained_msg_s": round(written / max(1e-9, t_drained - t_first)),
                "bytes_per_msg": round(s.ext.get("file_bytes", 0) / max(1, written), 1)
                if s else None,
                "recorder_cpu_cores": round((rec_cpu or 0) / max(1e-9, t_drained - t_first), 2)}
    finally:
        if rec.poll() is None:
            rec.kill()
        stats.sub.undeclare()
        session.close()
        Path(path).unlink(missing_ok=True)


# ---------------------------------------------------------------- real swarm
def swarm(n: int, duration: float, port: int, tmp: Path, keep: str | None = None,
          scenario: str = "flock") -> dict:
    run = f"recs{n}"
    summary = tmp / f"{run}.json"
    path = tmp / f"{run}.mcap"
    w = subprocess.Popen([sys.executable, "-m", "world", "--agents", str(n), "--duration",
                          str(duration), "--scenario", scenario,
                          "--listen", f"tcp/127.0.0.1:{port}", "--run", run,
                          "--record", str(path), "--summary", str(summary), "--no-progress"],
                         cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=open(tmp / f"{run}.err", "wb"))
    seen: dict[int, tuple[str, float]] = {}
    while w.poll() is None:
        for pid in [w.pid] + descendants(w.pid):
            c = cpu_s(pid)
            if c is not None:
                name = seen.get(pid, (None,))[0] or cmdline(pid)
                seen[pid] = (name, c)
        time.sleep(0.5)
    if not summary.exists():
        err = (tmp / f"{run}.err").read_text(errors="replace")[-600:]
        raise SystemExit(f"the {n}-agent world wrote no summary (exit {w.returncode}): {err}")
    s = json.load(open(summary))
    recs = [c for name, c in seen.values() if "recorder record" in name]
    total = sum(c for _, c in seen.values())
    acc = s.get("recording", {})
    wall = s.get("wall_s") or duration
    rec_cpu = sum(recs)
    if keep:
        os.replace(path, Path(keep) / path.name)
        os.replace(summary, Path(keep) / summary.name)
    else:
        path.unlink(missing_ok=True)
    return {"agents": n, "sim_s": s["duration_s"], "rtf": s.get("real_time_factor"),
            "messages": acc.get("messages"), "msg_s": round((acc.get("messages") or 0) / wall),
            "gaps": acc.get("gaps"), "lost": acc.get("lost"),
            "gaps_by_stream": {k: v.get("gaps") for k, v in (acc.get("streams") or {}).items()},
            "bytes_per_msg": round((acc.get("file_bytes") or 0) / max(1, acc.get("messages") or 1),
                                   1),
            "recorder_cpu_s": round(rec_cpu, 2),
            "recorder_cpu_cores": round(rec_cpu / wall, 3),
            "recorder_share_of_run_cpu": round(rec_cpu / total, 3) if total else None}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rates", type=int, nargs="*", default=[20000, 50000])
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--senders", type=int, default=48)
    p.add_argument("--procs", type=int, default=2, help="publisher processes")
    p.add_argument("--swarms", type=int, nargs="*", default=[12, 48])
    p.add_argument("--duration", type=float, default=15.0, help="sim s of each swarm run")
    p.add_argument("--scenario", default="flock",
                   help="scenario of the swarm runs (flock: a 40 x 40 m arena fits 48 agents)")
    p.add_argument("--port", type=int, default=7620)
    p.add_argument("--json", default=None, help="also write the figures here")
    p.add_argument("--keep", default=None, metavar="DIR",
                   help="keep the swarm runs' recordings and summaries here")
    p.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--connect", default=None, help=argparse.SUPPRESS)
    p.add_argument("--run", default=None, help=argparse.SUPPRESS)
    p.add_argument("--rate", type=float, default=0, help=argparse.SUPPRESS)
    p.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.publish:
        publish(args)
        return 0
    out = {"synthetic": [], "swarm": []}
    with tempfile.TemporaryDirectory(prefix="recbench") as d:
        tmp = Path(d)
        for k, rate in enumerate(args.rates):
            r = synthetic(rate, args.seconds, args.senders, args.procs, args.port + k, tmp)
            out["synthetic"].append(r)
            print("synthetic " + " ".join(f"{a}={b}" for a, b in r.items()), flush=True)
        for k, n in enumerate(args.swarms):
            r = swarm(n, args.duration, args.port + 10 + k, tmp, args.keep, args.scenario)
            out["swarm"].append(r)
            print("swarm " + " ".join(f"{a}={b}" for a, b in r.items()), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
