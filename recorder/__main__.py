"""``python -m recorder VERB ...``: record a run to MCAP; inspect, play, replay, re-score and
render a recording.

  record        subscribe to every key family of swarm/<run>/ and write it to an MCAP file
  info          duration, messages and rates per topic, agents, faults, losses (files...)
  play          republish a recording onto Zenoh with its original timing (scaled)
  replay-agent  feed a fresh agent process one agent's recorded inputs; compare its commands
  metrics       re-score every stage of the run from the log; compare with the live summary
  render        the map (trajectories, links, tasks, coverage) + the run's panels (PNG/GIF)
  recover       rewrite the readable part of a broken (killed) recording as a valid file
  live          serve the running swarm's scene to Foxglove over WebSocket (foxglove-sdk)
  layout        write the Foxglove layout for recordings and the live view (docs/foxglove-layout.json)
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import sys

from mesh import cli
from mesh.procs import stop_on_signals
from mesh.transport import add_transport_args, transport_from_args


def _parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m recorder", description=__doc__)
    cli.version_action(p)
    p.add_argument("-v", "--verbose", action="store_true")
    sub = p.add_subparsers(dest="verb", required=True)

    r = sub.add_parser("record", help="record a run")
    r.add_argument("--run", default="main", help="run id to record (every key family of swarm/<run>/ but radio/rx)")
    r.add_argument("-o", "--output", default=None,
                   help="MCAP file (default runs/<run>-<time>.mcap)")
    r.add_argument("--duration", type=cli.positive_float, default=None, help="stop after S seconds")
    r.add_argument("--flush-every", type=cli.positive_float, default=0.5,
                   help="close a chunk at least this often, in s (bounds what a crash loses)")
    r.add_argument("--validate", action="store_true",
                   help="check every value with the mesh codec (default: structure only; "
                        "about half the throughput)")
    add_transport_args(r, role="client")

    i = sub.add_parser("info", help="what is in a recording (one or more files)")
    i.add_argument("file", nargs="+")
    i.add_argument("--json", action="store_true",
                   help="print the report as JSON (a list when several files are given)")
    i.add_argument("--scan", action="store_true",
                   help="read every message (and check every chunk's CRC) even when the file "
                        "has a summary section")

    pl = sub.add_parser("play", help="republish a recording onto Zenoh")
    pl.add_argument("file")
    pl.add_argument("--rate", type=cli.positive_float, default=1.0, help="speed factor (2 = twice as fast)")
    pl.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                    help="only these channels (e.g. /world/truth /radio/tx; /radio/rx: "
                         "the receivers' batches, rebuilt from /radio/tx and /radio/log)")
    pl.add_argument("--loop", action="store_true", help="start again at the end")
    pl.add_argument("--run", dest="new_run", default=None, metavar="NEW_ID",
                    help="publish under swarm/NEW_ID/ (default: the recorded run id)")
    pl.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                    help="be a router listening here instead of connecting to one")
    pl.add_argument("--start-delay", type=cli.nonneg_float, default=0.5,
                    help="seconds to wait after connecting before the first message")
    add_transport_args(pl, role="client")

    ra = sub.add_parser("replay-agent", help="replay one agent's inputs into a fresh agent")
    ra.add_argument("file")
    ra.add_argument("--id", type=cli.nonneg_int, required=True, help="the agent to replay")
    ra.add_argument("--max-steps", type=cli.positive_int, default=None, help="stop after this many ticks")
    ra.add_argument("--json", action="store_true")
    ra.add_argument("--agent-arg", action="append", default=[], metavar="ARG",
                    help="extra flag for the replayed agent (e.g. --agent-arg=--seed=1)")

    m = sub.add_parser("metrics", help="recompute the run's metrics from the log")
    m.add_argument("file")
    m.add_argument("--json", action="store_true", help="print the metrics as JSON")

    rd = sub.add_parser("render", help="picture of a run")
    rd.add_argument("file")
    rd.add_argument("-o", "--output", required=True, help="PNG path")
    rd.add_argument("--gif", default=None, metavar="PATH", help="also an animated GIF")
    rd.add_argument("--fps", type=cli.positive_float, default=10.0, help="GIF frames per second")

    rc = sub.add_parser("recover", help="rewrite a broken recording's readable part")
    rc.add_argument("file")
    rc.add_argument("-o", "--output", required=True)

    lv = sub.add_parser("live", help="serve a running swarm to Foxglove (WebSocket)")
    lv.add_argument("--run", default="main", help="run id to show")
    lv.add_argument("--port", type=cli.port, default=8765, help="WebSocket port")
    lv.add_argument("--host", default="127.0.0.1", help="address to serve on")
    lv.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    add_transport_args(lv, role="client")

    ly = sub.add_parser("layout", help="write the Foxglove layout (3-D arena + telemetry plots)")
    ly.add_argument("-o", "--output", default="docs/foxglove-layout.json")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s recorder %(levelname)s %(message)s")
    from recorder.logfile import LogError
    try:
        return _run(args)
    except LogError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:              # Ctrl-C of play --loop, a long render ...
        return 130
    except (OSError, ValueError) as e:     # unwritable output, bad arguments: one line
        print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 2


def _run(args) -> int:
    if args.verb == "record":
        from recorder.record import Recorder, default_path
        path = args.output or default_path(args.run)
        rec = Recorder(args.run, path, transport_from_args(args, role="client"),
                       flush_every=args.flush_every, validate=args.validate)

        stop_on_signals(rec.stop_event)
        print(f"recording swarm/{args.run}/** to {path}", flush=True)
        acc = rec.run(duration=args.duration)
        print(f"recorded {acc.get('messages')} messages to {path} (gaps {acc.get('gaps')}, "
              f"lost {acc.get('lost')}, rejected {acc.get('rejected')})", flush=True)
        return 0
    if args.verb == "info":
        from recorder.info import info_many, print_info
        reps, errors = info_many(args.file, scan=args.scan)
        if args.json and len(args.file) == 1:
            if reps:
                print(json.dumps(reps[0], indent=1))
        elif args.json:
            print(json.dumps(reps, indent=1))
        else:
            for k, rep in enumerate(reps):
                if k:
                    print()
                print_info(rep)
        for rep in reps:
            if not rep["complete"]:
                print(f"warning: {rep['path']}: {rep['status']}", file=sys.stderr)
        for e in errors:
            print(f"error: {e}", file=sys.stderr)
        return 2 if errors else 0
    if args.verb == "recover":
        from recorder.recover import recover
        rep = recover(args.file, args.output)
        print(f"recovered {rep['messages']} messages from {args.file} into {args.output}"
              + (f" ({rep['problem']})" if rep["problem"] else " (source was complete)"))
        return 0
    if args.verb == "metrics":
        from recorder.metrics import compare, metrics_from_log, print_metrics
        res = metrics_from_log(args.file)
        cmp = compare(res["metrics"], res["summary"], res["rules"], res["deps"],
                      res["missing"]) if res["summary"] else None
        if args.json:
            print(json.dumps({"metrics": res["metrics"], "comparison": cmp,
                              "notes": res["notes"], "missing": res["missing"],
                              "missing_total": res["missing_total"],
                              "recorder_missing": res["recorder_missing"],
                              "recorder_lost": res["recorder_lost"],
                              "not_derived": res["not_derived"]}, indent=1))
        else:
            print_metrics(res, cmp)
        return 0 if not cmp or all(c["match"] for c in cmp) else 1
    if args.verb == "replay-agent":
        from recorder.replay import print_report, replay_agent
        rep = replay_agent(args.file, args.id, max_steps=args.max_steps,
                           extra_args=args.agent_arg)
        if args.json:
            print(json.dumps(rep, indent=1))
        else:
            print_report(rep)
        return 0 if rep["identical"] else 1
    if args.verb == "play":
        from recorder.play import play
        from mesh.transport import Transport
        if args.listen:
            transport = Transport(mode="router", listen=list(args.listen))
        else:
            transport = transport_from_args(args, role="client")
        rep = play(args.file, transport, rate=args.rate, topics=args.topics, loop=args.loop,
                   new_run=args.new_run, start_delay=args.start_delay)
        print(f"played {rep['published']} messages in {rep['wall_s']:.2f} s"
              + (f" ({rep['rx_not_rebuilt']} radio batches not rebuilt: packets missing)"
                 if rep["rx_not_rebuilt"] else ""))
        return 0
    if args.verb == "render":
        from recorder.render import render
        rep = render(args.file, args.output, gif=args.gif, fps=args.fps)
        print(f"wrote {', '.join(rep['files'])}")
        return 0
    if args.verb in ("live", "layout") and importlib.util.find_spec("foxglove") is None:
        print(f"error: {args.verb} needs the foxglove-sdk package: pip install -e '.[live]'",
              file=sys.stderr)
        return 2
    if args.verb == "live":
        from recorder.live import LiveServer
        srv = LiveServer(args.run, transport_from_args(args, role="client"), host=args.host,
                         port=args.port)
        stop_on_signals(srv.stop_event)
        sent = srv.run(duration=args.duration)
        print(f"live: served {sum(sent.values())} messages "
              f"({', '.join(f'{k} {v}' for k, v in sorted(sent.items()))})", flush=True)
        return 0
    if args.verb == "layout":
        from recorder.layout import write
        write(args.output)
        print(f"wrote {args.output} (Foxglove: Layouts > Import from file)")
        return 0
    raise SystemExit(f"unknown verb {args.verb}")


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
