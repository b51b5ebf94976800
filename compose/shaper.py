"""``python -m compose.shaper``: a TCP relay that delays a host's link, for kernels without
``tc netem`` (this project's CI VMs have no sch_netem; only tbf/htb/pfifo).

Runs in the shaped host's namespace: the host launcher connects to it on the host's own
loopback and it relays to the world's router across the host's real link (the veth), holding
each chunk for ``delay + U(0, jitter)`` ms in each direction. Release times never go
backwards, so the TCP byte stream stays in order (jitter delays, it never reorders). Loss
cannot be emulated inside a TCP stream, so it is refused by ``compose`` without netem; a
cut link is a real ``ip link set down``. Bandwidth uses the kernel's ``tbf``.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import signal
import sys
import time


def release_time(now: float, prev: float, delay_s: float, jitter_s: float, u: float) -> float:
    """When a chunk read at ``now`` may be written: delayed, jittered, never before the
    previous chunk of the same direction (a stream must not reorder)."""
    return max(prev, now + delay_s + jitter_s * u)


async def pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, delay_s: float,
               jitter_s: float, rng: random.Random) -> None:
    q: asyncio.Queue = asyncio.Queue()

    async def read() -> None:
        prev = 0.0
        try:
            while data := await reader.read(65536):
                prev = release_time(time.monotonic(), prev, delay_s, jitter_s, rng.random())
                q.put_nowait((prev, data))
        except (ConnectionError, OSError):
            pass
        q.put_nowait((0.0, b""))

    task = asyncio.ensure_future(read())
    try:
        while True:
            t, data = await q.get()
            if not data:
                break
            wait = t - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()
    except (ConnectionError, OSError):
        pass
    finally:
        task.cancel()
        writer.close()


async def serve(listen_host: str, listen_port: int, to_host: str, to_port: int, delay_s: float,
                jitter_s: float, seed: int) -> None:
    rng = random.Random(seed)

    async def on_client(cr: asyncio.StreamReader, cw: asyncio.StreamWriter) -> None:
        try:
            ur, uw = await asyncio.wait_for(asyncio.open_connection(to_host, to_port), 5.0)
        except (OSError, asyncio.TimeoutError):
            cw.close()
            return
        await asyncio.gather(pump(cr, uw, delay_s, jitter_s, rng), pump(ur, cw, delay_s, jitter_s, rng))

    server = await asyncio.start_server(on_client, listen_host, listen_port)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (ValueError, RuntimeError):   # not the main thread (embedded, e.g. in tests)
            break
    print(f"shaper {listen_host}:{listen_port} -> {to_host}:{to_port} delay {delay_s * 1000:g} ms "
          f"jitter {jitter_s * 1000:g} ms", flush=True)
    async with server:
        await stop.wait()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m compose.shaper", description=__doc__.split("\n")[0])
    p.add_argument("--listen", required=True, metavar="HOST:PORT")
    p.add_argument("--to", required=True, metavar="HOST:PORT")
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    lh, _, lp = a.listen.rpartition(":")
    th, _, tp = a.to.rpartition(":")
    asyncio.run(serve(lh, int(lp), th, int(tp), a.delay_ms / 1000.0, a.jitter_ms / 1000.0, a.seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
