"""Adversaries against allocation and maps, in the pure harness (``agent/harness.py``): the
share of honest tasks serviced and the honest agents' map error for k = 0..5 liars of 12,
per strategy, without and with each hardening mechanism.

    python bench/adversary_pure.py                 # 3 seeds, every table (~10 min, 1 CPU)
    python bench/adversary_pure.py --seeds 5 --only map
    python bench/adversary_pure.py --only hetero   # mixed vs uniform team, same mission

Allocation: 12 agents on a jittered 4 m lattice, radio range 5 m, 10 % packet loss, 12 tasks
near the starts (1 s service), CBBA bundle length 2 (so 7 honest agents can still do all 12),
60 s. A cell is "mean share of honest tasks serviced (seeds where all were)"; "largest k" is
the largest k up to which every seed serviced every honest task. Map: 16 x 16 m arena, five
blocks, 12 agents on random waypoints with 16-ray 3 m scans, 40 s; error = misclassified /
observed cells of the honest agents' fused maps (mean over agents, max over seeds).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from agent.cbba import AgentClass  # noqa: E402
from agent.claim_guard import GuardParams  # noqa: E402
from agent.harness import AllocConfig, MapConfig, run_allocation, run_mapping  # noqa: E402

VARIANTS = [("grab", "max"), ("grab", "plausible"), ("grab", "lock"), ("flip", "max"),
            ("flip", "plausible"), ("forge", "plausible")]
HARDENING = {
    "none (today)": (GuardParams(), False),
    "settle on own bundle": (GuardParams(), True),
    "progress": (GuardParams(progress=True), True),
    "damping": (GuardParams(damping=True), True),
    "plausible": (GuardParams(plausible=True), True),
    "all three": (GuardParams(progress=True, damping=True, plausible=True), True),
}


def allocation(seeds: int, kmax: int, variants) -> None:
    base = AllocConfig(capacity=2)
    for strategy, bid in variants:
        print(f"\n### allocation: {strategy}, bid = {bid}\n")
        print("| hardening | " + " | ".join(f"k={k}" for k in range(kmax + 1))
              + " | largest k | double serviced | capability violations | false bans |")
        print("|---" * (kmax + 5) + "|")
        for name, (guard, settle) in HARDENING.items():
            cells, largest, doubles, violations, false_bans = [], -1, 0, 0, 0
            for k in range(kmax + 1):
                fr, ok = [], 0
                for seed in range(seeds):
                    r = run_allocation(replace(base, seed=seed, k=k, strategy=strategy, bid=bid,
                                               guard=guard, settle_on_bundle=settle))
                    fr.append(r.serviced_fraction)
                    ok += r.honest_serviced == r.honest_tasks
                    doubles += r.double_serviced
                    violations += r.capability_violations
                    false_bans += r.false_bans
                cells.append(f"{np.mean(fr):.2f} ({ok}/{seeds})")
                if ok == seeds and largest == k - 1:
                    largest = k
            print(f"| {name} | " + " | ".join(cells)
                  + f" | {'-' if largest < 0 else largest} | {doubles} | {violations}"
                  f" | {false_bans} |")
            sys.stdout.flush()


def mapping(seeds: int, kmax: int) -> None:
    print("\n### map: invert (free as occupied, occupied as free, full confidence)\n")
    print("| k | plain error mean (max) | robust error mean (max) | observed plain / robust"
          " | weight given to liars / honest |")
    print("|---|---|---|---|---|")
    for k in range(kmax + 1):
        rs = [run_mapping(MapConfig(seed=seed, k=k)) for seed in range(seeds)]
        lw = [r.liar_weight for r in rs if r.liar_weight is not None]
        print(f"| {k} | {np.mean([r.error_plain for r in rs]):.4f} "
              f"({max(r.error_plain_max for r in rs):.4f}) | "
              f"{np.mean([r.error_robust for r in rs]):.4f} "
              f"({max(r.error_robust_max for r in rs):.4f}) | "
              f"{np.mean([r.observed_plain for r in rs]):.3f} / "
              f"{np.mean([r.observed_robust for r in rs]):.3f} | "
              f"{np.mean(lw) if lw else float('nan'):.2f} / "
              f"{np.mean([r.honest_weight for r in rs]):.2f} |")
        sys.stdout.flush()


SCOUT = AgentClass("scout", speed=2.0, capabilities=frozenset({"survey"}), payload=0.0)
LIFTER = AgentClass("lifter", speed=0.5, capabilities=frozenset({"survey", "lift"}), payload=5.0)
GENERALIST = AgentClass("generalist", speed=1.25, capabilities=frozenset({"survey", "lift"}),
                        payload=5.0)


def hetero(seeds: int) -> None:
    """The same mission flown by a mixed team (6 scouts at 2 m/s that can only survey, 6
    lifters at 0.5 m/s that can also lift) and a uniform one (12 generalists at the mean
    speed, 1.25 m/s, that can do both): 6 survey tasks up to 14 m from the team's centre and
    6 lift tasks (weight 3, 2 s) near the starts, every task known from the start, bundles
    of 2."""
    print("\n### heterogeneous team: completion time, mixed vs uniform\n")
    print("| seed | mixed s | uniform s | mixed: violations / double"
          " | by class (claimed, serviced) |")
    print("|---|---|---|---|---|")
    times = {"mixed": [], "uniform": []}
    kinds = (("survey", 0.0, 1.0, 14.0), ("lift", 3.0, 2.0))
    for seed in range(seeds):
        row = {}
        for name, team in (("mixed", [SCOUT if i % 2 else LIFTER for i in range(12)]),
                           ("uniform", [GENERALIST] * 12)):
            r = run_allocation(AllocConfig(seed=seed, team=team, n_tasks=12, capacity=2,
                                           task_kinds=kinds, task_sense_r=100.0,
                                           duration=120.0))
            row[name] = r
            times[name].append(r.completion_s if r.completion_s is not None else float("nan"))
        m = row["mixed"]
        print(f"| {seed} | {times['mixed'][-1]:.1f} | {times['uniform'][-1]:.1f} | "
              f"{m.capability_violations} / {m.double_serviced} | "
              + ", ".join(f"{c}: {v['claimed']}, {v['serviced']}" for c, v in m.by_class.items())
              + " |")
    mx, un = np.array(times["mixed"]), np.array(times["uniform"])
    print(f"\nmean completion: mixed {np.nanmean(mx):.1f} s (sd {np.nanstd(mx):.1f}), uniform "
          f"{np.nanmean(un):.1f} s (sd {np.nanstd(un):.1f}); mixed / uniform = "
          f"{np.nanmean(mx) / np.nanmean(un):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--kmax", type=int, default=5)
    ap.add_argument("--only", choices=("allocation", "map", "hetero"))
    ap.add_argument("--variant", action="append", default=None,
                    help="strategy/bid, e.g. flip/plausible (repeatable; default: all)")
    a = ap.parse_args()
    variants = [tuple(v.split("/")) for v in a.variant] if a.variant else VARIANTS
    t0 = time.time()
    if a.only in (None, "allocation"):
        allocation(a.seeds, a.kmax, variants)
    if a.only in (None, "map"):
        mapping(a.seeds, a.kmax)
    if a.only in (None, "hetero"):
        hetero(max(a.seeds, 5))
    print(f"\n({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
