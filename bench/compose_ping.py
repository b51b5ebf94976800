"""Cross-host probe for bench/compose_multihost.py: ``ping`` publishes a timestamped sample at
a fixed rate from one namespace host, ``pong`` on another hears them and prints the one-way
latencies (namespaces on one machine share its clock, so receive - send is one-way).

  python bench/compose_ping.py ping --run RUN --connect tcp/127.0.0.1:7448 --seconds 8
  python bench/compose_ping.py pong --run RUN --connect tcp/127.0.0.1:7448 --seconds 10
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mesh.transport import client  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("role", choices=("ping", "pong"))
    p.add_argument("--run", required=True)
    p.add_argument("--connect", required=True)
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--hz", type=float, default=50.0)
    a = p.parse_args()
    key = f"swarm/{a.run}/bench/ping"
    session = client(a.connect).open(retry_s=20.0)
    try:
        if a.role == "ping":
            pub = session.declare_publisher(key)
            time.sleep(1.0)                      # let the subscription propagate
            end = time.monotonic() + a.seconds
            seq = 0
            while time.monotonic() < end:
                pub.put(struct.pack("<qd", seq, time.time()))
                seq += 1
                time.sleep(1.0 / a.hz)
            print(json.dumps({"sent": seq}), flush=True)
            return 0
        lat: list[float] = []
        lock = threading.Lock()

        def on(sample):
            now = time.time()
            _, t = struct.unpack("<qd", sample.payload.to_bytes())
            with lock:
                lat.append((now - t) * 1000.0)
        sub = session.declare_subscriber(key, on)
        print(json.dumps({"ready": True}), flush=True)
        time.sleep(a.seconds)
        sub.undeclare()
        with lock:
            print(json.dumps({"latency_ms": lat}), flush=True)
        return 0
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
