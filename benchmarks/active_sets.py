"""What the exact active sets (2.19) change against Lemma 2.1's (2.23), side by side in one run:
the 3-step CRH's reward on Table 2.2's missions, and the 2-step CRH's closed tour on TSPLIB
instances (EUC_2D lengths), with the wall time of each.

    python benchmarks/active_sets.py [--missions 20] [--instances att48 eil51 berlin52 st70]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_crh_original import mean_interval, table_2_2_mission  # noqa: E402
from analysis.experiments_mrcp import tsplib_dir  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from models.tsplib import distance_matrix, read_tsp, tour_length, tsp_mission  # noqa: E402
from policies.crh import Crh  # noqa: E402

SETS = ("lemma", "exact")


def timed(mission, **params):
    t0 = time.perf_counter()
    run = run_mrcp(mission, Crh(gamma=0.0, **params))
    return run.summary, time.perf_counter() - t0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=20)
    parser.add_argument("--instances", nargs="*", default=["att48", "eil51", "berlin52", "st70"])
    args = parser.parse_args(argv)

    reward = {a: [] for a in SETS}
    wall = {a: 0.0 for a in SETS}
    for k in range(1, args.missions + 1):
        mission = table_2_2_mission(k)
        for a in SETS:
            summary, seconds = timed(mission, lookahead=3, delta=0.0, active=a)
            reward[a].append(summary["total_reward"])
            wall[a] += seconds
    diff = np.array(reward["exact"]) - np.array(reward["lemma"])
    mean, lo, hi = mean_interval(diff)
    print(f"Table 2.2 missions 1..{args.missions}, 3-step CRH: mean reward lemma "
          f"{np.mean(reward['lemma']):.3f}, exact {np.mean(reward['exact']):.3f}; exact - lemma "
          f"{mean:+.3f} [{lo:+.3f}, {hi:+.3f}] (95%), better on {int(np.sum(diff > 1e-9))}, worse on "
          f"{int(np.sum(diff < -1e-9))}; wall time exact / lemma {wall['exact'] / wall['lemma']:.2f}x")

    folder = tsplib_dir()
    print(f"\n{'instance':10} {'lemma':>10} {'exact':>10} {'change':>8} {'time ratio':>11}")
    for name in args.instances:
        instance = read_tsp(folder / f"{name}.tsp")
        D = distance_matrix(instance, "EUC_2D")
        length, seconds = {}, {}
        for a in SETS:
            summary, seconds[a] = timed(tsp_mission(instance), lookahead=2, active=a)
            length[a] = tour_length(D, np.array([0] + [i + 1 for i in summary["tours"][0]]))
        change = 100.0 * (length["exact"] / length["lemma"] - 1.0)
        print(f"{name:10} {length['lemma']:10.0f} {length['exact']:10.0f} {change:+7.2f}% "
              f"{seconds['exact'] / seconds['lemma']:10.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
