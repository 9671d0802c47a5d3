"""The start curves' aim (``policies.optimize.AIMS``) against the J the optimizer reaches from
them: Cases I-III, every family (ellipse sequences with 1-3 ellipses per agent), both aims,
the optimizer's defaults with 30 iterations. What ``DEFAULT_AIM`` was chosen from.

    python benchmarks/start_curves.py [--iterations 30]          (about 4-5 minutes)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_optimized import load_example  # noqa: E402
from policies.optimize import AIMS, DEFAULT_AIM, optimize, starting_mission  # noqa: E402

CASES = ("case-i.toml", "case-ii.toml", "case-iii.toml")
FAMILIES = (("ellipse", 1), ("fourier", 1), ("ellipses", 1), ("ellipses", 2), ("ellipses", 3))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=30)
    args = parser.parse_args(argv)
    print(f"{'mission':14} {'family':12} " + " ".join(f"{aim + ' start/best':>22}" for aim in AIMS)
          + "  default")
    for case in CASES:
        mission = load_example(case)
        for family, ellipses in FAMILIES:
            cells = []
            for aim in AIMS:
                start = starting_mission(mission, family, 2, ellipses=ellipses, aim=aim)
                result = optimize(start, iterations=args.iterations)
                cells.append(f"{result.J_start:10.4f} {result.J_best:10.4f}")
            label = family if family != "ellipses" else f"ellipses E={ellipses}"
            print(f"{case:14} {label:12} " + " ".join(f"{c:>22}" for c in cells)
                  + f"  {DEFAULT_AIM[family]}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
