"""The in-process swarm's command line: ``python -m world``'s flags where they make sense
(world/__main__.py: ``build_parser``, ``build_configs``), plus ``--respawn-s``."""

from __future__ import annotations

from mesh import cli

PROCESS_ONLY = (("record", "--record"), ("live", "--live"), ("no_spawn", "--no-spawn"))


def build_parser():
    from world.__main__ import build_parser as world_parser
    p = world_parser()
    p.prog = "python -m inproc"
    p.description = ("the whole swarm in one process, in lockstep on a simulated clock, as "
                     "fast as the CPU allows (inproc/swarm.py); python -m world's flags")
    p.add_argument("--respawn-s", type=cli.nonneg_float, default=None,
                   help="run seconds a respawned agent takes to come up (default 1.0)")
    return p


def swarm_from_argv(argv, parser=None):
    """A ready ``Swarm`` from ``python -m world``-style flags (a bad flag, scenario or plan:
    one line on stderr and exit status 2, as the world's)."""
    from faults.plan import Plan, PlanError
    from world.__main__ import build_configs
    from inproc.swarm import RESPAWN_S, Swarm
    p = parser or build_parser()
    args = p.parse_args(argv)
    for attr, flag in PROCESS_ONLY:
        if getattr(args, attr) not in (None, False):
            p.error(f"{flag} needs the process swarm (python -m world)")
    if args.sensor_phases == "spread":
        p.error("--sensor-phases spread needs the process swarm (python -m world): in "
                "lockstep every agent ticks at the control tick")
    run, sc, phys, radio = build_configs(args)
    run.sensor_phases = "sync"
    plan = None
    if args.chaos is not None:
        try:
            plan = Plan.load(args.chaos)
        except OSError as e:
            p.error(f"--chaos {args.chaos}: {e.strerror or e}")
        except (PlanError, ValueError) as e:
            p.error(f"--chaos {args.chaos}: {e}")
    swarm = Swarm(run, sc, phys, radio, plan,
                  respawn_s=RESPAWN_S if args.respawn_s is None else args.respawn_s)
    swarm.args = args
    return swarm


def run(argv) -> dict:
    """The summary of an in-process run with these flags."""
    return swarm_from_argv(list(map(str, argv))).run()
