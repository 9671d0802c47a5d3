"""Where the sparsity factor helps: Table 2.3's clustered missions (20 targets, 2 agents,
lambda ~ U(2, 12), D = 300, 3-step CRH) over a grid of cluster geometries the thesis does not
give, gamma = 0 against gamma = 0.3, side by side on the same missions.

    python benchmarks/gamma_clusters.py [--missions 8] [--clusters 3 5 9] [--spread 5 12 25]

Each line: the mean total reward at both gammas, the change of the mean, and on how many
missions gamma = 0.3 is better and worse. The thesis's clustered missions average 41.29 at
gamma = 0 and 51.44 at 0.3 (+24.6%).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_lookahead import (  # noqa: E402
    TABLE_2_3_LOOKAHEAD,
    run_crh,
    table_2_3_missions,
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=8)
    parser.add_argument("--clusters", type=int, nargs="*", default=[3, 5, 9])
    parser.add_argument("--spread", type=float, nargs="*", default=[5.0, 12.0, 25.0])
    args = parser.parse_args(argv)
    print(f"{'clusters':>8} {'spread':>6} {'gamma 0':>8} {'gamma 0.3':>9} {'change':>8} {'better':>6} {'worse':>5}")
    for clusters in args.clusters:
        for spread in args.spread:
            reward = {gamma: [] for gamma in (0.0, 0.3)}
            for mission in table_2_3_missions("clustered", args.missions, clusters, spread):
                for gamma in reward:
                    run, _ = run_crh(mission, lookahead=TABLE_2_3_LOOKAHEAD, gamma=gamma)
                    reward[gamma].append(run.summary["total_reward"])
            a, b = np.array(reward[0.0]), np.array(reward[0.3])
            print(f"{clusters:8d} {spread:6g} {a.mean():8.2f} {b.mean():9.2f} "
                  f"{100 * (b.mean() / a.mean() - 1):+7.1f}% {int(np.sum(b > a + 1e-9)):6d} "
                  f"{int(np.sum(b < a - 1e-9)):5d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
