"""What one evaluation of a curve's phase rho(t) and of ds/dTheta costs, per call and per node,
for the two curves of benchmarks/bench_ipa.py: why batching or re-meshing the gradient's nodes
does not pay (docs/ipa.md, "Cost"); and what building a curve's dS/dTheta table costs, once
per curve and run (median of 30 builds).

    python benchmarks/ipa_cost_per_call.py

A fresh phase solve (new times: Newton on the arc length) and ds/dTheta are timed at 1 to 19140
sorted times (19140: the objective's nodes of a whole Case II run).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ipa import curve_mission  # noqa: E402
from models.harvesting import HarvestingSystem  # noqa: E402
from models.motion import CurveMotion  # noqa: E402


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    system = HarvestingSystem(curve_mission(), 0)
    print(f"{'curve':14s} {'times':>6s} {'phase solve':>12s} {'ds/dTheta':>10s}   (microseconds per call)")
    for motion in system.motions:
        for n in (1, 24, 233, 3396, 19140):
            t = np.sort(np.random.default_rng(1).uniform(0.0, 50.0, n))
            repeats = max(3, 20000 // n)
            start = time.perf_counter()
            for _ in range(repeats):
                motion._rho_memo.clear()  # a fresh solve each time
                motion.rho(t)
            middle = time.perf_counter()
            for _ in range(repeats):
                motion.dposition(t)  # the phase of these times is memoized
            end = time.perf_counter()
            print(f"{type(motion.shape).__name__:14s} {n:6d} {1e6 * (middle - start) / repeats:12.1f} "
                  f"{1e6 * (end - middle) / repeats:10.1f}")
    for motion in system.motions:
        builds = []
        for _ in range(30):
            fresh = CurveMotion(motion.shape, motion.speed)
            start = time.perf_counter()
            fresh.length_gradient  # builds the dS/dTheta table
            builds.append(time.perf_counter() - start)
        print(f"{type(motion.shape).__name__:14s} dS/dTheta table: {1e3 * statistics.median(builds):.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
