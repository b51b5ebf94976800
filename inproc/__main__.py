"""``python -m inproc --agents 12``: the whole swarm in one process, as fast as the CPU
allows (inproc/swarm.py). It takes ``python -m world``'s flags where they make sense
(``--agents --scenario --seed --duration --radio-* --radio perfect --eta --rate --mode
--policy --agent-arg --summary --run``) and ``--chaos PLAN`` (kills, hangs, respawns, liars
and radio faults applied in-process), and prints the same summary table."""

from __future__ import annotations

import logging
import sys

from mesh import cli
from mesh.procs import stop_on_signals

PROCESS_ONLY = (("record", "--record"), ("live", "--live"), ("no_spawn", "--no-spawn"))


def build_parser():
    from world.__main__ import build_parser as world_parser
    p = world_parser()
    p.prog = "python -m inproc"
    p.description = __doc__
    p.add_argument("--respawn-s", type=cli.nonneg_float, default=None,
                   help="run seconds a respawned agent takes to come up (default 1.0)")
    return p


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    for attr, flag in PROCESS_ONLY:
        if getattr(args, attr) not in (None, False):
            p.error(f"{flag} needs the process swarm (python -m world)")
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from world.__main__ import build_configs, write_summary
    from world.summary import print_table
    from inproc.swarm import RESPAWN_S, Swarm
    run, sc, phys, radio = build_configs(args)
    plan = None
    if args.chaos is not None:
        from faults.plan import Plan, PlanError
        try:
            plan = Plan.load(args.chaos)
        except FileNotFoundError:
            p.error(f"--chaos {args.chaos}: no such file")
        except (PlanError, ValueError) as e:
            p.error(f"--chaos {args.chaos}: {e}")
    swarm = Swarm(run, sc, phys, radio, plan,
                  respawn_s=RESPAWN_S if args.respawn_s is None else args.respawn_s)
    stop_on_signals(swarm.stop_event)
    summary = swarm.run()
    print_table(summary)
    print(f"in-process: {summary['duration_s']} s simulated in {summary['wall_s']} s")
    write_summary(summary, args.summary)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
