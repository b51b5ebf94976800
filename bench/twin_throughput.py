"""Twin throughput beside VMAS navigation, one run: agent-steps/s with
rays and radio masks, 12 agents, at 1,024 and 4,096 envs.

    nice -n 19 python bench/twin_throughput.py [--seconds 3] [--repeat 3]

Prints one line per measurement and the best twin / best VMAS ratio of each repeat (the
machine is shared: the median over repeats is the figure to quote).
"""

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from learn.bench import run_bench  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    runs = []
    for k in range(a.repeat):
        r = run_bench((1024, 4096), a.seconds, True)
        runs.append(r)
        print(f"repeat {k}: twin {r['twin_best']:,} agent-steps/s (with obs every 4 ticks "
              f"{max(x['agent_steps_per_s'] for x in r['twin_with_obs']):,}), VMAS navigation "
              f"{r.get('vmas_best', 0):,}, ratio {r.get('twin_over_vmas')}")
    print(f"median twin {statistics.median(r['twin_best'] for r in runs):,.0f}, median ratio "
          f"{statistics.median(r.get('twin_over_vmas') or 0 for r in runs):.2f}")
    if a.out:
        Path(a.out).write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
