"""``python -m learn train|eval|bench``: train the learned dispatcher (MAPPO, CTDE) in the
dispatch twin, evaluate it against the scripted swarm (twin and real mesh, with statistics),
measure the twin.

    python -m learn train                      # the committed learn/policies/dispatch.npz
    python -m learn eval                       # learn/eval/dispatch.{json,md}
    python -m learn bench                      # twin vs VMAS at equal work, medians
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import os
import sys

from mesh import cli


def field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass (CleanRL-style ``Args``)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for a, b in zip(body, body[1:]):
        if (isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr)
                and isinstance(getattr(b, "value", None), ast.Constant)):
            docs[a.target.id] = str(b.value.value)
    return docs


def add_dataclass_args(p: argparse.ArgumentParser, cls) -> None:
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        if f.type in (bool, "bool"):
            p.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                           default=f.default, help=docs.get(f.name, ""))
        else:
            typ = {"int": int, "float": float, "str": str}.get(str(f.type), str)
            p.add_argument(flag, dest=f.name, type=typ, default=f.default,
                           help=f"{docs.get(f.name, '')} (default {f.default})")


def main(argv=None) -> int:
    p = cli.ArgumentParser(prog="python -m learn", description=__doc__)
    cli.version_action(p)
    sub = p.add_subparsers(dest="cmd", required=True)
    from learn.mappo import Args
    pt = sub.add_parser("train", help="train the dispatcher in the twin (DAgger, then MAPPO) "
                                      "and export the actor")
    add_dataclass_args(pt, Args)
    from learn.evaluate import EvalArgs
    pe = sub.add_parser("eval", help="scripted vs teacher vs learned (DR, no DR), twin and mesh, "
                                     "with bootstrap CIs")
    add_dataclass_args(pe, EvalArgs)
    pb = sub.add_parser("bench", help="twin throughput (and VMAS beside it)")
    pb.add_argument("--envs", type=cli.positive_int, nargs="*", default=[1024])
    pb.add_argument("--dispatch-envs", type=cli.positive_int, nargs="*", default=[64])
    pb.add_argument("--seconds", type=cli.positive_float, default=3.0)
    pb.add_argument("--repeats", type=cli.positive_int, default=5)
    pb.add_argument("--vmas", action=argparse.BooleanOptionalAction, default=True)
    pb.add_argument("--out", default=None, help="write the figures as JSON here")
    args = p.parse_args(argv)
    if args.cmd == "train":
        from learn.mappo import check_args, main_train
        a = Args(**{f.name: getattr(args, f.name) for f in dataclasses.fields(Args)})
        check_args(a)
        print(json.dumps(main_train(a), indent=1))
    elif args.cmd == "eval":
        from learn.evaluate import run_eval
        from learn.evaluate import check_args as check_eval
        a = EvalArgs(**{f.name: getattr(args, f.name) for f in dataclasses.fields(EvalArgs)})
        check_eval(a)
        run_eval(a)
    else:
        from learn.bench import run_bench
        out = run_bench(args.envs, args.seconds, args.repeats, args.vmas, args.dispatch_envs)
        print(json.dumps(out, indent=1))
        if args.out:
            with open(args.out, "w") as f:
                json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    # torch's OpenMP pool must not spin while the learner waits for its rollout workers: set
    # before main imports torch, and only in the process itself (main driven in-process, as
    # the tests do, leaves its caller's environment alone)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    # the numpy actor's small matrix products run faster on one BLAS thread than on several
    # that contend with the twin's kernels and the learner (set before numpy loads)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(cli.run_main(main))
