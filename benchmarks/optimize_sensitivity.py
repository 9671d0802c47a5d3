"""How far the optimizer's iterates carry a rounding-level difference: table-4.3's and
table-4.4's runs (their start curves and iteration budgets) as they are and with every IPA
gradient moved by a relative 1e-12 (random signs per entry, the size of the rounding that
reordered sums make), side by side: |J - J'| per iteration (docs/optimize.md, "Sensitivity").

    python benchmarks/optimize_sensitivity.py [--relative 1e-12]        (about a minute)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_optimized import HARMONICS, ITERATIONS, load_example  # noqa: E402
from policies.ipa_adjoint import AdjointIPAEstimator  # noqa: E402  (the optimizer's default sweep)
from policies.optimize import optimize, starting_mission  # noqa: E402

RUNS = (  # label, example, family, ellipses per agent, experiment (for its budget)
    ("table-4.3 elliptical", "case-ii.toml", "ellipses", 2, "table-4.3"),
    ("table-4.3 Fourier", "case-ii.toml", "fourier", 1, "table-4.3"),
    ("table-4.4 elliptical", "case-iii.toml", "ellipse", 1, "table-4.4"),
    ("table-4.4 Fourier", "case-iii.toml", "fourier", 1, "table-4.4"),
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--relative", type=float, default=1e-12)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    exact = AdjointIPAEstimator.gradient

    def moved(self: AdjointIPAEstimator) -> np.ndarray:
        g = exact(self)
        return g * (1.0 + args.relative * rng.choice([-1.0, 1.0], g.size))

    for label, example, family, ellipses, experiment in RUNS:
        start = starting_mission(load_example(example), family, HARMONICS, ellipses=ellipses)
        a = optimize(start, iterations=ITERATIONS[experiment]).history["J"].to_numpy()
        AdjointIPAEstimator.gradient = moved
        b = optimize(start, iterations=ITERATIONS[experiment]).history["J"].to_numpy()
        AdjointIPAEstimator.gradient = exact
        n = min(a.size, b.size)
        gap = np.abs(a[:n] - b[:n])
        marks = ", ".join(f"{k}: {gap[k]:.0e}" for k in sorted({1, n // 4, n // 2, 3 * n // 4, n - 1}))
        print(f"{label:22s} |J - J'| at iteration {marks}; best J {a.min():.6f} vs {b.min():.6f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
