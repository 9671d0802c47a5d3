"""How much of the IPA cost each part of the estimator carries, on the mission of bench_ipa.py:
the gradient run against a plain run, in full, then with dJ3 switched off, then also the
dJ1, dJ2, dJ4 integrals, leaving the state derivatives X', Z', Y' (ds/dTheta at the nodes, the
running integrals, tau' at events). The parts are switched off by replacing their methods for
the measurement only (the gradient is then wrong); round robin in one run, medians.

    python benchmarks/ipa_floor.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_ipa import curve_mission  # noqa: E402
from models.simulate import simulate  # noqa: E402
from policies.ipa import IPAEstimator, simulate_with_gradient  # noqa: E402

CUTS = (
    ("full estimator", {}),
    ("without dJ3", {"_idle": lambda self, seg: []}),
    ("without dJ3 and the dJ1, dJ2, dJ4 integrals",
     {"_idle": lambda self, seg: [], "_integrals": lambda self, *args: np.zeros((4, self.P))}),
)


def timed(replaced: dict, mission) -> float:
    """Wall time of one gradient run with the methods in ``replaced`` swapped in."""
    saved = {name: getattr(IPAEstimator, name) for name in replaced}
    for name, method in replaced.items():
        setattr(IPAEstimator, name, method)
    try:
        t0 = time.perf_counter()
        simulate_with_gradient(mission)
        return time.perf_counter() - t0
    finally:
        for name, method in saved.items():
            setattr(IPAEstimator, name, method)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    mission = curve_mission()
    simulate_with_gradient(mission)  # warm up
    plain, runs = [], {label: [] for label, _ in CUTS}
    for _ in range(args.repeats):  # round robin, so that the machine's load hits all alike
        t0 = time.perf_counter()
        simulate(mission, plot_samples=0)
        plain.append(time.perf_counter() - t0)
        for label, replaced in CUTS:
            runs[label].append(timed(replaced, mission))
    p = statistics.median(plain)
    print(f"{'plain simulation':46s} {p:.4f} s")
    for label, times in runs.items():
        g = statistics.median(times)
        print(f"{label:46s} {g:.4f} s  ({g / p:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
