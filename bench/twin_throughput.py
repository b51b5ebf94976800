"""Twin throughput beside VMAS flocking (learn/bench.py: equal work, observations built):
agent-steps/s, 12 agents, at 1,024 and 4,096 envs.

    nice -n 19 python bench/twin_throughput.py [--seconds 3] [--repeat 3]

Prints the median over alternating repeats per env count (the figure to quote on a shared
machine) and every repeat's twin figure.
"""

import argparse
import json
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
    r = run_bench((1024, 4096), a.seconds, a.repeat, dispatch_envs=())
    for row in r["rows"]:
        print(f"{row['envs']} envs: twin {row['twin_median']:,.0f} agent-steps/s (observations "
              f"every control period), VMAS flocking {row.get('vmas_median', 0):,.0f}, ratio "
              f"{row.get('ratio_agent_steps')}; per repeat "
              f"{[x['agent_steps_per_s'] for x in row['twin']]}")
    if a.out:
        Path(a.out).write_text(json.dumps(r, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
