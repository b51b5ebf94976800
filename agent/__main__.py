"""``python -m agent --id I --connect ENDPOINT``: one swarm agent in its own process."""

from __future__ import annotations

import logging
import sys

from mesh import cli
from mesh.params import MODES
from mesh.procs import stop_on_signals
from mesh.transport import add_transport_args, transport_from_args


def build_parser() -> cli.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m agent", description=__doc__)
    cli.version_action(p)
    p.add_argument("--id", type=cli.nonneg_int, required=True, help="this agent's id (0..n-1)")
    p.add_argument("--run", default="main", help="run id of the swarm to join")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--rate", type=cli.positive_float, default=20.0, help="control rate in Hz")
    p.add_argument("--mode", default=None, choices=MODES, metavar="MODE",
                   help=f"override the mission's behaviour: one of {', '.join(MODES)}")
    p.add_argument("--neighbour-timeout", type=cli.positive_float, default=0.6,
                   help="seconds of radio silence before a neighbour is dropped")
    p.add_argument("--lockstep", action="store_true",
                   help="replay mode: tick only on ReplayStep queries (python -m recorder "
                        "replay-agent starts agents this way)")
    p.add_argument("--consensus", choices=("mean", "wmsr", "median"), default=None,
                   help="heading aggregator of the flock (default: the mission's, else mean)")
    p.add_argument("--F", type=cli.nonneg_int, default=None,
                   help="W-MSR: extreme neighbour headings dropped on each side")
    p.add_argument("--noise", choices=("state", "actuation"), default=None,
                   help="flock heading noise on the consensus state (Vicsek, default) or on "
                        "the actuation only (agent/resilient.py: consensus_step)")
    p.add_argument("--rejoin", action="store_true",
                   help="restarted: listen before moving, start from the neighbours' heading")
    p.add_argument("--byzantine", default=None,
                   choices=("fixed", "random", "drift", "collude", "position",
                            "grab", "flip", "forge", "squat", "ghost", "invert"),
                   help="chaos: broadcast lies with this strategy (headings and positions: "
                        "agent/byzantine.py; allocation and maps: agent/adversary.py)")
    p.add_argument("--byzantine-bid", default="max", choices=("max", "plausible", "lock"),
                   help="chaos: the bid of an allocation liar (grab, flip, forge; squat and "
                        "ghost always bid the best physics allows)")
    p.add_argument("--byzantine-value", type=cli.finite_float, default=None,
                   help="chaos: the heading colluders push (rad)")
    p.add_argument("--policy", default=None, metavar="FILE",
                   help="fly the learned dispatcher in FILE (.npz from python -m learn train) "
                        "in mode dispatch with controller policy; numpy inference")
    p.add_argument("-v", "--verbose", action="store_true")
    add_transport_args(p, role="client")
    return p


def config_from_args(args):
    """The agent's config from its parsed flags: the process and the in-process swarm
    (inproc/, which parses the same flags a spawned agent gets) build it alike."""
    from agent.core import AgentConfig
    cfg = AgentConfig(id=args.id, run=args.run, seed=args.seed, rate=args.rate, mode=args.mode,
                      neighbour_timeout=args.neighbour_timeout, lockstep=args.lockstep)
    params = {k: v for k, v in (("consensus", args.consensus), ("F", args.F),
                                            ("noise", args.noise)) if v is not None}
    if args.policy:
        import os
        cfg.mode = cli.policy_mode(args.policy)     # a learned dispatcher: mode dispatch
        params["policy"] = os.path.abspath(args.policy)
        params["controller"] = "policy"
    cfg.params = params
    cfg.rejoin = args.rejoin
    cfg.byzantine, cfg.byzantine_value = args.byzantine, args.byzantine_value
    cfg.byzantine_bid = args.byzantine_bid
    return cfg


def config_from_argv(argv: list[str]):
    return config_from_args(build_parser().parse_args(argv))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format=f"%(asctime)s agent{args.id} %(levelname)s %(message)s")
    from agent.node import AgentNode
    cfg = config_from_args(args)
    node = AgentNode(cfg, transport_from_args(args, role="client"))

    stop_on_signals(node.stop_event)
    try:
        return node.run()
    except ConnectionError:
        if node.stop_event.is_set():        # Ctrl-C / SIGTERM before the router answered
            return 0
        raise


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
