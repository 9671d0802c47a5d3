"""What the look-ahead tree's branch and bound (:meth:`policies.crh.Planner.bound`) saves,
side by side in one run: the new CRH with and without it (every subtree expanded) on Table
2.2's missions, at each look-ahead depth, with the wall times and whether every tour and
total reward is the same.

    python benchmarks/crh_bound.py [--missions 10] [--lookahead 3 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_crh_original import table_2_2_mission  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from policies.crh import Crh, Planner  # noqa: E402


def runs(missions: int, lookahead: int, full: bool) -> tuple[float, list]:
    started = time.perf_counter()
    out = []
    for k in range(1, missions + 1):
        policy = Crh(lookahead=lookahead)
        if full:
            policy.planner = Planner(policy.params, prune=False)
        s = run_mrcp(table_2_2_mission(k), policy).summary
        out.append((s["total_reward"], s["tours"]))
    return time.perf_counter() - started, out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=10)
    parser.add_argument("--lookahead", type=int, nargs="*", default=[3, 5])
    args = parser.parse_args(argv)
    for K in args.lookahead:
        pruned, a = runs(args.missions, K, full=False)
        full, b = runs(args.missions, K, full=True)
        print(f"{K}-step CRH, Table 2.2 missions 1..{args.missions}: full tree {full:.2f} s, "
              f"with branch and bound {pruned:.2f} s ({full / pruned:.2f}x faster); tours and "
              f"rewards {'identical' if a == b else 'DIFFERENT'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
