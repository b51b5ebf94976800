"""``python -m world --agents 12``: run a swarm (world + router + agent processes)."""

from __future__ import annotations

import json
import logging
import sys

from mesh import cli
from mesh.params import MODES
from mesh.procs import stop_on_signals
from mesh.transport import add_transport_args, transport_from_args
from world.config import PhysicsConfig, RadioConfig, RunConfig, Scenario, known_scenarios


def build_parser() -> cli.ArgumentParser:
    r = RadioConfig()
    p = cli.ArgumentParser(prog="python -m world", description=__doc__,
                           epilog=f"scenarios: {', '.join(known_scenarios())}; "
                                  f"modes: {', '.join(MODES)}")
    cli.version_action(p)
    p.add_argument("--agents", type=cli.positive_int, default=12,
                   help="number of agents (default 12)")
    p.add_argument("--duration", type=cli.positive_float, default=None,
                   help="seconds of simulated time (default: until Ctrl-C or the scenario's end)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the run")
    p.add_argument("--scenario", default="mission",
                   help="scenario name or TOML path (default mission: consensus, coverage, "
                        "map fusion and CBBA allocation in one run; flock for consensus alone)")
    p.add_argument("--radio-range", type=cli.positive_float, default=None,
                   help="radio range in m (default: the scenario's)")
    p.add_argument("--radio-loss", type=cli.probability, default=None,
                   help=f"base loss probability in [0, 1] (default {r.base_loss:g})")
    p.add_argument("--radio-edge-loss", type=cli.probability, default=None,
                   help="extra loss probability at the edge of the range, in [0, 1] "
                        f"(default {r.edge_loss:g})")
    p.add_argument("--radio-delay-ms", type=cli.nonneg_float, default=None,
                   help=f"fixed delivery delay in ms (default {r.delay_ms:g})")
    p.add_argument("--radio-jitter-ms", type=cli.nonneg_float, default=None,
                   help=f"uniform extra delay in [0, jitter] ms (default {r.jitter_ms:g})")
    p.add_argument("--radio", choices=("physical", "perfect"), default="physical",
                   help="the channel: physical (range, loss, delay as configured) or perfect "
                        "(no loss, no delay, every agent hears every other: the all-to-all "
                        "reference) (default %(default)s)")
    p.add_argument("--eta", type=cli.nonneg_float, default=None,
                   help="heading noise width, rad (default: the scenario's)")
    p.add_argument("--mode", default=None, choices=MODES, metavar="MODE",
                   help="override the scenario's agent behaviour, e.g. on antipodal/crossing/"
                        "dense: direct (no-avoidance baseline) or central (the centralized "
                        "prioritized planner baseline: the world plans, agents only track); one of "
                        + ", ".join(MODES))
    p.add_argument("--policy", default=None, metavar="FILE",
                   help="spawned agents fly the learned dispatcher in FILE (python -m learn "
                        "train) in mode dispatch with controller policy; numpy inference in the "
                        "agent processes")
    p.add_argument("--rate", type=cli.positive_float, default=20.0,
                   help="agent control / sensor rate in Hz")
    p.add_argument("--sensor-phases", choices=("spread", "sync"), default=None,
                   help="when in the control period each agent's reading is taken: sync "
                        "(every agent at the tick; the default, python -m inproc's only) or "
                        "spread (seeded, stable, dealt round the physics steps: a lower median "
                        "radio lag, about 0.4 core more at 30 dense agents)")
    p.add_argument("--run", default="main", help="run id (namespaces every key)")
    p.add_argument("--summary", default=None, metavar="PATH", help="write the summary JSON here")
    p.add_argument("--no-spawn", action="store_true",
                   help="do not start agents; wait for agents started elsewhere")
    p.add_argument("--start-timeout", type=cli.positive_float, default=None,
                   help="seconds to wait for every agent's liveliness (default 30 + 0.5 per agent)")
    p.add_argument("--no-progress", action="store_true", help="no live progress line")
    p.add_argument("--agent-arg", action="append", default=[], metavar="ARG",
                   help="extra flag passed to every spawned agent (repeatable)")
    p.add_argument("--agent-nice", type=int, default=0, metavar="N",
                   help="run spawned agents N nice levels below the world (oversubscribed "
                        "machines: physics and the radio keep real time, agents run late)")
    p.add_argument("--agent-cpu-quota", type=float, default=None, metavar="Q",
                   help="run every spawned agent under a kernel-enforced CPU quota of Q cores "
                        "(a cgroup of its own; needs root): a small onboard computer")
    p.add_argument("-v", "--verbose", action="store_true")
    p.add_argument("--record", default=None, metavar="PATH",
                   help="record every message of the run to this MCAP file (default "
                        "runs/<run>-<YYYYmmdd-HHMMSS>.mcap)")
    p.add_argument("--no-record", action="store_true", help="do not record the run")
    p.add_argument("--log-dir", default="runs/logs", metavar="DIR",
                   help="the run's process logs (agents, broker, recorder) go to "
                        "DIR/<run>-<unix time>/")
    p.add_argument("--live", nargs="?", type=cli.port, const=8765, default=None, metavar="PORT",
                   help="serve the run live to Foxglove over WebSocket on PORT (default 8765; "
                        "python -m recorder live, needs pip install -e '.[live]')")
    p.add_argument("--chaos", default=None, metavar="PLAN.toml",
                   help="start the faults process with this plan for the run (python -m faults)")
    p.add_argument("--insecure", action="store_true",
                   help="open bus: no credentials, no access control (also SWARM_INSECURE=1)")
    p.add_argument("--credentials-dir", default=None, metavar="DIR",
                   help="write the run's credentials here (default: a private temp dir, "
                        "removed at exit); role files are DIR/<role>.cred")
    add_transport_args(p, role="router")
    return p


def check_chaos_plan(path: str) -> None:
    """Have the faults process read the plan now (it is its format, not the world's), so a
    bad plan stops the run before anything starts."""
    import os
    import subprocess
    if not os.path.isfile(path):
        raise SystemExit(f"--chaos {path}: no such file")
    r = subprocess.run([sys.executable, "-m", "faults", "--plan", path, "--check"],
                       capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60)
    if r.returncode != 0:
        lines = r.stderr.strip().splitlines() or [f"exit status {r.returncode}"]
        raise SystemExit(f"--chaos {path}: {lines[-1].split('error: ', 1)[-1]}")


def build_configs(args) -> tuple[RunConfig, Scenario, PhysicsConfig, RadioConfig]:
    """The run's configs from parsed flags (``build_parser``): the Zenoh world and the
    in-process swarm (inproc/) build theirs with this."""
    sc = Scenario.load(args.scenario)
    if args.eta is not None:
        sc.eta = args.eta
    if args.mode is not None:
        sc.mode = args.mode
    if args.policy is not None:
        import os
        sc.mode = cli.policy_mode(args.policy)      # a learned dispatcher: mode dispatch
        args.agent_arg = [*args.agent_arg, "--policy", os.path.abspath(args.policy)]
    radio = RadioConfig(range=args.radio_range if args.radio_range is not None else sc.radio_range,
                        model=args.radio)
    for flag, attr in (("radio_loss", "base_loss"), ("radio_edge_loss", "edge_loss"),
                       ("radio_delay_ms", "delay_ms"), ("radio_jitter_ms", "jitter_ms")):
        if getattr(args, flag) is not None:
            setattr(radio, attr, getattr(args, flag))
    run = RunConfig(agents=args.agents, duration=args.duration, seed=args.seed, run=args.run,
                    rate=args.rate, spawn=not getattr(args, "no_spawn", False),
                    sensor_phases=args.sensor_phases or "sync",
                    summary=args.summary, progress=not getattr(args, "no_progress", True),
                    agent_args=args.agent_arg, agent_nice=getattr(args, "agent_nice", 0),
                    log_dir=getattr(args, "log_dir", "runs/logs"),
                    agent_cpu_quota=getattr(args, "agent_cpu_quota", None) or 0.0,
                    start_timeout=args.start_timeout
                    if getattr(args, "start_timeout", None) is not None
                    else 30.0 + 0.5 * args.agents)
    return run, sc, PhysicsConfig(), radio


def write_summary(summary: dict, path: str | None) -> None:
    if path:
        with open(path, "w") as f:
            json.dump(summary, f, indent=1)
        print(f"summary written to {path}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from world.node import World
    from world.summary import print_table

    run, sc, phys, radio = build_configs(args)
    if args.chaos is not None:
        check_chaos_plan(args.chaos)
    if args.agent_cpu_quota is not None:
        from mesh import cpuquota
        why = cpuquota.check_cores(args.agent_cpu_quota) or cpuquota.unavailable()
        if why:
            raise SystemExit(f"--agent-cpu-quota: {why}")
    from mesh.keys import Keys
    from world.assemble import plugins_for
    plugins = plugins_for(run, sc, phys, Keys(run.run), insecure=args.insecure,
                          credentials_dir=args.credentials_dir,
                          record=None if args.no_record else (args.record or ""),
                          chaos=args.chaos, live=args.live)
    world = World(run, sc, phys, radio, transport_from_args(args, role="router"), plugins)

    stop_on_signals(world.stop_event)
    summary = world.run()
    print_table(summary)
    write_summary(summary, args.summary)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
