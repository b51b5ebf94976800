"""``python -m compose.monitor``: compose's eyes on the bus, run on the world's host.

A Zenoh client of the world's router that prints one JSON line per event on stdout: when it
reached the router (``connected``: the world listens), every agent and host liveliness
change, and the world's telemetry. ``compose up`` reads these lines to start things in
dependency order and to know when every agent is alive; it works the same whether the
world's host is this machine, a namespace or an ssh host (the lines come back over ssh).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh

from mesh.codec import CodecError, decode
from mesh.keys import Keys
from mesh.messages import Telemetry
from mesh.procs import stop_on_signals
from mesh.transport import add_transport_args, transport_from_args, undeclare_quietly

_out_lock = threading.Lock()


def emit(ev: str, **fields) -> None:
    with _out_lock:
        sys.stdout.write(json.dumps({"ev": ev, "t": time.time(), **fields}) + "\n")
        sys.stdout.flush()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m compose.monitor", description=__doc__.split("\n")[0])
    p.add_argument("--run", required=True)
    p.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the router")
    add_transport_args(p, role="client")
    args = p.parse_args(argv)
    keys = Keys(args.run)
    stop = threading.Event()
    stop_on_signals(stop)
    try:
        session = transport_from_args(args, role="client").open(retry_s=args.timeout,
                                                                 should_stop=stop.is_set)
    except ConnectionError as e:
        emit("error", detail=str(e))
        return 2
    emit("connected", endpoint=args.connect)

    def on_alive(sample: zenoh.Sample) -> None:
        i = keys.agent_id_from(str(sample.key_expr))
        if i is not None:
            emit("alive", agent=i, up=sample.kind == zenoh.SampleKind.PUT)

    def on_host(sample: zenoh.Sample) -> None:
        emit("host", host=str(sample.key_expr).rsplit("/", 1)[-1],
             up=sample.kind == zenoh.SampleKind.PUT)

    def on_tel(sample: zenoh.Sample) -> None:
        try:
            t = decode(sample.payload.to_bytes(), expect=Telemetry)
        except CodecError as e:
            emit("rejected", reason=e.reason)
            return
        emit("telemetry", sim_t=t.sim_t, order=t.order, alive=t.alive, degree=t.degree,
             deliveries=t.deliveries, rtf=t.rtf)

    subs = [session.liveliness().declare_subscriber(keys.alive("*"), on_alive, history=True),
            session.liveliness().declare_subscriber(keys.host_alive("*"), on_host, history=True),
            session.declare_subscriber(keys.telemetry, on_tel)]
    try:
        while not stop.wait(0.2):
            pass
    finally:
        undeclare_quietly(subs)
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
