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


def main(argv=None) -> int:
    from inproc.cli import build_parser, swarm_from_argv
    from world.__main__ import write_summary
    from world.summary import print_table
    p = build_parser()
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    swarm = swarm_from_argv(argv, p)
    stop_on_signals(swarm.stop_event)
    summary = swarm.run()
    print_table(summary)
    print(f"in-process: {summary['duration_s']} s simulated in {summary['wall_s']} s wall")
    write_summary(summary, args.summary)
    return 0


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
