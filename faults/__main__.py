"""``python -m faults --plan PLAN.toml --connect ENDPOINT --run RUN``: break a live run.

Faults can also be given on the command line, one ``--fault`` each, as ``KIND AT k=v ...``
(e.g. ``--fault "crash 5 count=2"``, ``--fault "byzantine 4 agents=[3] strategy='fixed'"``);
values are TOML. Started by ``python -m world --chaos PLAN.toml`` for that run.
"""

from __future__ import annotations

import logging
import os
import sys
import tomllib

from mesh import cli
from mesh.procs import stop_on_signals
from mesh.transport import add_transport_args, transport_from_args


def parse_fault(text: str) -> dict:
    parts = text.split()
    if len(parts) < 2:
        raise SystemExit(f"--fault expects 'KIND AT k=v ...', got {text!r}")
    try:
        at = float(parts[1])
    except ValueError:
        raise SystemExit(f"--fault {text!r}: AT must be a time in s, got {parts[1]!r}") from None
    d = {"kind": parts[0], "at": at}
    body = "\n".join(parts[2:])
    try:
        d.update(tomllib.loads(body))
    except tomllib.TOMLDecodeError as e:
        raise SystemExit(f"--fault {text!r}: {e}") from None
    return d


def main(argv=None) -> int:
    p = cli.ArgumentParser(prog="python -m faults", description=__doc__)
    cli.version_action(p)
    p.add_argument("--plan", default=None, help="TOML fault plan")
    p.add_argument("--fault", action="append", default=[], metavar="'KIND AT k=v ...'",
                   help="a fault given inline (repeatable; added to the plan's)")
    p.add_argument("--run", default="main", help="run id of the swarm to break")
    p.add_argument("--seed", type=int, default=None, help="override the plan's seed")
    p.add_argument("--wait", type=cli.nonneg_float, default=120.0,
                   help="seconds to wait for the run's telemetry")
    p.add_argument("--check", action="store_true",
                   help="only read the plan and the --fault items; exit 0 if they are valid")
    p.add_argument("-v", "--verbose", action="store_true")
    add_transport_args(p, role="client")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s faults %(levelname)s %(message)s")
    from faults.plan import PlanError, parse
    from faults.runner import FaultsRunner
    try:
        raw = {}
        if args.plan:
            if not os.path.isfile(args.plan):
                raise SystemExit(f"--plan {args.plan}: no such file")
            with open(args.plan, "rb") as f:
                raw = tomllib.load(f)
        raw.setdefault("fault", [])
        if not isinstance(raw["fault"], list):
            raise PlanError("fault must be a list of [[fault]] tables")
        raw["fault"] = raw["fault"] + [parse_fault(t) for t in args.fault]
        if args.seed is not None:
            raw["seed"] = args.seed
        plan = parse(raw)
    except (PlanError, OSError, tomllib.TOMLDecodeError) as e:
        raise SystemExit(f"bad plan: {e}") from None
    if args.check:
        return 0
    cred_dir = os.path.dirname(os.path.abspath(args.credentials)) if args.credentials else None
    runner = FaultsRunner(plan, transport_from_args(args, role="client"), args.run, cred_dir)

    stop_on_signals(runner.stop_event)
    rc = runner.run(wait_s=args.wait)
    for item in runner.log:
        print(item)
    return rc


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
