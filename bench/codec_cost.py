"""What the codec's validation costs per radio packet: decoding recorded heartbeats with
the typed checks (``mesh.codec.decode``) against a bare msgpack unpack, and encoding them.

Why: every receiver decodes the newest heartbeat of each neighbour each tick (the broker and
the world's radio tap decode every one), so this cost times the radio degree is part of each
agent's tick; the mission's heartbeats carry CBBA and map payloads. Also a flock heartbeat
(no payload) built here, and what a receiver spends on one batch of the recording's size:
its typed decode plus the newest packet per sender (late and superseded ones are dropped on
the batch header, never decoded).

    python -m world --agents 12 --record run.mcap        # any recording with radio/tx
    python bench/codec_cost.py run.mcap [--packets 3000]

Each figure is the best of ``--repeat`` passes over the packets (the machine's other work
only ever adds time).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import msgpack  # noqa: E402

from mesh import PROTOCOL_VERSION  # noqa: E402
from mesh.codec import decode, encode  # noqa: E402
from mesh.messages import Heartbeat, RadioBatch  # noqa: E402
from recorder.logfile import Log  # noqa: E402
from recorder.wire import from_json, to_wire  # noqa: E402


def per_call_us(fn, items, repeat: int = 5) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for x in items:
            fn(x)
        best = min(best, time.perf_counter() - t)
    return best / max(1, len(items)) * 1e6


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("file", help="an MCAP recording with /radio/tx")
    p.add_argument("--packets", type=int, default=3000)
    p.add_argument("--repeat", type=int, default=5, help="passes; the best is reported")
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
    n = 64                                     # ids as large as the recording's
    full = per_call_us(lambda r: decode(r, expect=Heartbeat, max_id=n), raws, a.repeat)
    bare = per_call_us(lambda r: msgpack.unpackb(r, raw=False), raws, a.repeat)
    enc = per_call_us(encode, msgs, a.repeat)
    print(f"{len(raws)} heartbeats, mean {sum(map(len, raws)) / len(raws):.0f} B "
          f"({sys.platform}, python {sys.version.split()[0]}, protocol {PROTOCOL_VERSION}, "
          f"load average {os.getloadavg()[0]:.2f})")
    print(f"decode + validate {full:.1f} us, bare msgpack unpack {bare:.1f} us "
          f"({full / bare:.1f}x), encode {enc:.1f} us")
    flock = Heartbeat(id=3, seq=7123, t=1797611318.736, x=12.25, y=-3.5, vx=0.41, vy=-0.22,
                      heading=1.2)
    fb = encode(flock)
    f_full = per_call_us(lambda r: decode(r, expect=Heartbeat, max_id=n), [fb] * 20000,
                         a.repeat)
    f_bare = per_call_us(lambda r: msgpack.unpackb(r, raw=False), [fb] * 20000, a.repeat)
    f_enc = per_call_us(encode, [flock] * 20000, a.repeat)
    print(f"flock heartbeat {len(fb)} B: decode + validate {f_full:.2f} us, bare msgpack "
          f"unpack {f_bare:.2f} us ({f_full / f_bare:.1f}x), encode {f_enc:.2f} us")
    # one receiver's batch: 8 neighbours, 3 packets each (2 superseded), as the broker sends
    by = {}
    for m, r in zip(msgs, raws):
        by.setdefault(m.id, []).append((m, r))
    senders = sorted(by, key=lambda i: -len(by[i]))[:8]
    if senders and all(len(by[i]) >= 3 for i in senders):
        pk = [(m, r) for i in senders for m, r in by[i][:3]]
        batch = encode(RadioBatch(seq=1, t=1.0, to=63, pk=[r for _, r in pk],
                                  delay=[0.0] * len(pk), src=[m.id for m, _ in pk],
                                  sseq=[m.seq for m, _ in pk], sent=[m.t for m, _ in pk]))

        def receive(b):
            rb = decode(b, expect=RadioBatch, max_id=n)
            newest = {}
            for i, q, data in zip(rb.src, rb.sseq, rb.pk):
                if i not in newest or q > newest[i][0]:
                    newest[i] = (q, data)
            for q, data in newest.values():
                decode(data, expect=Heartbeat, max_id=n)
        rx = per_call_us(receive, [batch] * 2000, a.repeat)
        every = per_call_us(lambda b: [decode(d, expect=Heartbeat, max_id=n) for d in
                                       decode(b, expect=RadioBatch, max_id=n).pk],
                            [batch] * 2000, a.repeat)
        print(f"a batch of {len(pk)} packets from {len(senders)} senders ({len(batch)} B): "
              f"{rx:.1f} us on its header + the newest per sender, {every:.1f} us decoding "
              f"every packet")
    return 0


if __name__ == "__main__":
    sys.exit(main())
