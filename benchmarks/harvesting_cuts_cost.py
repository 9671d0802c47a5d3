"""Cost of cutting J's rule at close passes over a centre (``HarvestingSystem.cuts``): plain
runs of bench_ipa's curve mission and of Case II with the check, against the same with it
returning no cut, alternated in one process (CPU clock, median of the ratios). Also prints how
many stretches were checked and cut. About 15 s.

    python benchmarks/harvesting_cuts_cost.py [--repeats 8]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import models.harvesting as harvesting  # noqa: E402
from bench_ipa import curve_mission  # noqa: E402
from models.mission import load_mission  # noqa: E402
from models.simulate import simulate  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=8)
    args = parser.parse_args(argv)
    checked = harvesting.HarvestingSystem.cuts
    counts = [0, 0]

    def counting(self, nodes, S, t):
        cuts = checked(self, nodes, S, t)
        counts[0] += 1
        counts[1] += cuts.size
        return cuts

    def none(self, nodes, S, t):
        return np.empty(0)

    for name, mission in (("bench_ipa curves", curve_mission()),
                          ("case-ii", load_mission(ROOT / "examples" / "case-ii.toml"))):
        harvesting.HarvestingSystem.cuts = counting
        counts[:] = [0, 0]
        simulate(mission, plot_samples=0)
        ratios = []
        for _ in range(args.repeats):
            times = []
            for variant in (checked, none):
                harvesting.HarvestingSystem.cuts = variant
                start = time.process_time()
                simulate(mission, plot_samples=0)
                times.append(time.process_time() - start)
            ratios.append(times[0] / times[1])
        harvesting.HarvestingSystem.cuts = checked
        print(f"{name}: {counts[0]} stretches checked, {counts[1]} cuts; with the check / without: "
              f"{statistics.median(ratios):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
