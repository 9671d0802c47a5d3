"""Step control (``optimize(..., reject=True)`` / ``edmas optimize --reject``) against the
plain iteration (4.38), side by side: best J from the start curves of table-4.2, table-4.3
and table-4.4 at their iteration budgets, and the targets figure-3.5's P3.2 run visits.

    python benchmarks/optimize_reject.py        (about a minute)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_excitation import ITERATIONS as EXCITATION_ITERATIONS  # noqa: E402
from analysis.experiments_excitation import OPTIONS, visited, with_objective  # noqa: E402
from analysis.experiments_optimized import HARMONICS, ITERATIONS, load_example  # noqa: E402
from analysis.experiments_table43 import ELLIPSES  # noqa: E402
from models.simulate import simulate  # noqa: E402
from policies.optimize import optimize, starting_mission  # noqa: E402

CASES = [("table-4.2", "case-i.toml", "ellipse", 1), ("table-4.2", "case-i.toml", "fourier", 1),
         ("table-4.3", "case-ii.toml", "ellipses", ELLIPSES), ("table-4.3", "case-ii.toml", "fourier", 1),
         ("table-4.4", "case-iii.toml", "ellipse", 1), ("table-4.4", "case-iii.toml", "fourier", 1)]


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    print("experiment  family    iterations  J best (plain)  J best (--reject)")
    for name, example, family, ellipses in CASES:
        start = starting_mission(load_example(example), family, HARMONICS, ellipses=ellipses)
        best = [optimize(start, iterations=ITERATIONS[name], reject=r).J_best for r in (False, True)]
        print(f"{name:11s} {family:9s} {ITERATIONS[name]:10d}  {best[0]:14.4f}  {best[1]:17.4f}")
    mission = with_objective(load_example("chapter3-case1.toml"), "P3.2")
    counts = [visited(simulate(optimize(mission, iterations=EXCITATION_ITERATIONS, reject=r, **OPTIONS).mission))
              for r in (False, True)]
    print(f"figure-3.5 P3.2: targets visited {counts[0]} of {mission.M} (plain), {counts[1]} (--reject)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
