"""What the codec's validation costs per radio packet: decoding recorded heartbeats with
the typed checks (``mesh.codec.decode``) against a bare msgpack unpack, and encoding them.

Why: every agent decodes every neighbour's heartbeat each tick, so this cost times the radio
degree is part of each agent's tick; the mission's heartbeats carry CBBA and map payloads.

    python -m world --agents 12 --record run.mcap        # any recording with radio/tx
    python bench/codec_cost.py run.mcap [--packets 3000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import msgpack  # noqa: E402

from mesh.codec import decode, encode  # noqa: E402
from mesh.messages import Heartbeat  # noqa: E402
from recorder.logfile import Log  # noqa: E402
from recorder.wire import from_json, to_wire  # noqa: E402


def per_call_us(fn, items) -> float:
    t = time.perf_counter()
    for x in items:
        fn(x)
    return (time.perf_counter() - t) / max(1, len(items)) * 1e6


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("file", help="an MCAP recording with /radio/tx")
    p.add_argument("--packets", type=int, default=3000)
    a = p.parse_args(argv)
    raws = []
    for e in Log(a.file).messages():
        if e.topic == "/radio/tx":
            w = to_wire(from_json(e.data))
            if w:
                raws.append(w)
            if len(raws) >= a.packets:
                break
    if not raws:
        print("no /radio/tx messages in the file", file=sys.stderr)
        return 2
    msgs = [decode(r, expect=Heartbeat) for r in raws]
    full = per_call_us(lambda r: decode(r, expect=Heartbeat), raws)
    bare = per_call_us(lambda r: msgpack.unpackb(r, raw=False), raws)
    enc = per_call_us(encode, msgs)
    print(f"{len(raws)} heartbeats, mean {sum(map(len, raws)) / len(raws):.0f} B "
          f"({sys.platform}, python {sys.version.split()[0]})")
    print(f"decode + validate {full:.1f} us, bare msgpack unpack {bare:.1f} us "
          f"({full / bare:.1f}x), encode {enc:.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
