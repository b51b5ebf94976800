"""Training frames/s with p rollout worker processes (Phi = p * f), MAPPO from
scratch on the service task for a fixed wall time per p.

    nice -n 19 python bench/learn_workers.py [--seconds 60] [--workers 1 2]

frames = agent decisions sampled; ``fps`` counts the whole iteration (sampling + update),
``fps_collect`` the sampling alone (medians over the iterations after the first two).
"""

import argparse
import csv
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    a = p.parse_args()
    from learn.mappo import Args, train
    for w in a.workers:
        with tempfile.TemporaryDirectory() as d:
            train(Args(bc_samples=0, time_limit=a.seconds, workers=w, out="", run_dir=d,
                       progress=False))
            rows = list(csv.DictReader(open(next(Path(d).glob("*/scalars.csv")))))[2:]
        print(f"workers {w}: {len(rows)} iterations, fps {statistics.median(float(r['fps']) for r in rows):,.0f}, "
              f"fps_collect {statistics.median(float(r['fps_collect']) for r in rows):,.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
