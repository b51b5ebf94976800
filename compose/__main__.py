"""``python -m compose VERB``: one swarm across several hosts, from one swarm file.

  up FILE [--summary PATH] [-d]   start everything in dependency order; run until the
                                  duration ends or Ctrl-C (-d: detach), then write the summary
  down [FILE]                     stop everything of the run, delete its namespaces
  ps [FILE]                       what runs where, and whether it is alive
  logs [FILE] [PROC] [-n N]       per-process logs (world, monitor, launcher-h1, agent-3, ...)
  config FILE [--json]            the resolved plan and the exact command lines, for review
  link FILE HOST down|up          cut or restore a netns host's link (a real partition)
"""

from __future__ import annotations

import json
import shlex
import os
import subprocess
import sys
import uuid
from pathlib import Path

from mesh import cli

from compose import netns
from compose.plan import PlanError, load
from compose.runner import RUNS, Up, UpError, down, load_state, logs, make_runtime, ps
from compose.specs import copy_argv, host_argv, process_specs


def _name(args) -> str:
    if getattr(args, "name", None):
        return args.name
    if getattr(args, "file", None):
        if Path(args.file).exists():
            return load(args.file).name
        return args.file         # allow `down NAME`
    runs = sorted(p.parent.name for p in RUNS.glob("*/state.json"))
    if len(runs) == 1:
        return runs[0]
    raise SystemExit(f"which run? give the swarm file or --name (known: {', '.join(runs) or 'none'})")


def cmd_config(args) -> int:
    plan = load(args.file, name=args.name)
    if args.json:
        print(json.dumps(plan.to_dict(), indent=1))
        return 0
    rt = make_runtime(plan, RUNS / plan.name, prefix="swc-xxxxxx")
    shaped = any(h.link.shaped for h in plan.hosts.values())
    if plan.backend == "netns" and shaped and os.geteuid() == 0:
        rt.netem = netns.netem_available(f"swc-{uuid.uuid4().hex[:6]}")
    print(f"# swarm {plan.name!r} from {plan.source}: run id {plan.run!r}, {plan.n_agents} agents, "
          f"scenario {plan.scenario}, seed {plan.seed}, duration {plan.duration} s, rate {plan.rate} Hz")
    if plan.radio:
        print(f"# radio: {plan.radio}")
    print(f"# world (router) on {plan.world_host}; transport {plan.scheme}"
          f"{' with per-run certificates' if plan.tls else ''}")
    print("# hosts:")
    for h in plan.hosts.values():
        shaping = " ".join(netns.netem_args(h.link)[1:]) or "none"
        ids = ",".join(map(str, h.agents)) or "-"
        print(f"#   {h.name:<6} {h.backend:<6} {h.address:<15} agents [{ids}] link shaping: {shaping}")
    if plan.backend == "netns":
        print("# namespaces (prefix swc-<random> picked at up; shown as swc-xxxxxx):")
        if shaped:
            print(f"# link shaping: {'tc netem' if rt.netem else 'no tc netem in this kernel: delay/jitter by compose.shaper relays, rate by tbf'}")
        try:
            cmds = netns.setup_commands(plan, rt.prefix, rt.netem)
        except ValueError as e:
            raise PlanError(str(e)) from None
        for c in cmds:
            print("  " + shlex.join(c))
    if rt.ports:
        print(f"# local ports are picked free at up; example: {rt.ports}")
    print("# processes, in start order:")
    for s in process_specs(plan, rt):
        for remote, local in s.files.items():
            argv, src = copy_argv(plan.hosts[s.host], remote, local)
            print(f"  [{s.name}@{s.host} copy] {shlex.join(argv)} < {src}")
        print(f"  [{s.name}@{s.host}] {shlex.join(host_argv(plan, rt, s))}")
    return 0


def cmd_up(args) -> int:
    plan = load(args.file, name=args.name)
    try:
        return Up(plan, detach=args.detach, summary=args.summary).up()
    except UpError as e:
        print(f"[compose] {e}", file=sys.stderr)
        return 1


def cmd_link(args) -> int:
    state = load_state(_name(args))
    if state is None or state["backend"] != "netns":
        raise SystemExit("link needs an up netns run")
    if args.host not in state["plan"]["hosts"]:
        raise SystemExit(f"unknown host {args.host!r}; hosts are {sorted(state['plan']['hosts'])}")
    subprocess.run(netns.link_command(state["prefix"], args.host, args.state == "up"), check=True)
    print(f"[compose] link of {args.host} {args.state}")
    return 0


def main(argv=None) -> int:
    p = cli.ArgumentParser(prog="python -m compose", description=__doc__)
    cli.version_action(p)
    sub = p.add_subparsers(dest="verb", required=True)
    up = sub.add_parser("up", help="start the swarm")
    up.add_argument("file")
    up.add_argument("--summary", default=None, metavar="PATH", help="write the summary JSON here")
    up.add_argument("-d", "--detach", action="store_true", help="return once everything is up")
    for verb in ("down", "ps"):
        sp = sub.add_parser(verb, help=f"{verb} a run")
        sp.add_argument("file", nargs="?")
    lg = sub.add_parser("logs", help="per-process logs")
    lg.add_argument("file", nargs="?")
    lg.add_argument("proc", nargs="?", help="world, monitor, launcher-HOST, agent-I, ...")
    lg.add_argument("-n", "--lines", type=cli.nonneg_int, default=40, help="last N lines (0 = all)")
    cf = sub.add_parser("config", help="print the resolved plan")
    cf.add_argument("file")
    cf.add_argument("--json", action="store_true")
    lk = sub.add_parser("link", help="cut or restore a netns host's link")
    lk.add_argument("file")
    lk.add_argument("host")
    lk.add_argument("state", choices=("down", "up"))
    for sp in (up, cf, lk, *[sub.choices[v] for v in ("down", "ps", "logs")]):
        sp.add_argument("--name", default=None, help="run name (default: the file's name)")
    args = p.parse_args(argv)
    try:
        if args.verb == "config":
            return cmd_config(args)
        if args.verb == "up":
            return cmd_up(args)
        if args.verb == "link":
            return cmd_link(args)
        name = _name(args)
        if args.verb == "down":
            down(name)
            return 0
        if args.verb == "ps":
            return ps(name)
        return logs(name, args.proc, args.lines)
    except PlanError as e:
        print(f"swarm file error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
