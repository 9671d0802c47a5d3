"""Wall time of the Case III Fourier optimization to convergence (issue goal: under 60 s), with
the time of one plain simulation and one gradient run of the start curves measured beside it,
so that the total can be read as a count of gradient runs.

    python benchmarks/bench_optimize.py [--iterations 25]

The start curves and settings are those of ``edmas reproduce table-4.4`` (its Fourier row).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.experiments_optimized import HARMONICS, ITERATIONS, load_example  # noqa: E402
from models.simulate import simulate  # noqa: E402
from policies.ipa import simulate_with_gradient  # noqa: E402
from policies.optimize import optimize, starting_mission  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=ITERATIONS["table-4.4"])
    args = parser.parse_args(argv)
    start = starting_mission(load_example("case-iii.toml"), "fourier", HARMONICS)
    t0 = time.perf_counter()
    simulate(start, plot_samples=0)
    t1 = time.perf_counter()
    simulate_with_gradient(start)
    t2 = time.perf_counter()
    result = optimize(start, iterations=args.iterations)
    t3 = time.perf_counter()
    print(f"plain simulation of the start curves: {t1 - t0:.2f} s; with the IPA gradient: {t2 - t1:.2f} s")
    print(f"optimization: {len(result.history)} iterations ({result.stopped}), J {result.J_start:.4f} -> "
          f"{result.J_best:.4f}, {t3 - t2:.1f} s ({(t3 - t2) / (t2 - t1):.1f} gradient runs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
