"""Timing of the new CRH (run on demand: ``python benchmarks/bench_crh.py``; never in tests).

1. Median wall time of one decision of the 3-step CRH on a mission of 100 targets, one agent
   (random positions in 100 x 100, equal rewards, linear discount), over all its decisions.
2. Wall time of the whole ``table-2.1`` experiment (goal: under 2 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments import get, run_experiment  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from models.mrcp_spec import MrcpMissionSpec, RewardAgentSpec, RewardTargetSpec  # noqa: E402
from policies.crh import Crh  # noqa: E402


class TimedCrh(Crh):
    """The CRH with the wall time of each decision recorded."""

    def decide(self, view):
        started = time.perf_counter()
        out = super().decide(view)
        self.timings.append(time.perf_counter() - started)
        return out

    timings: list[float]


def decision_time(n_targets: int = 100, lookahead: int = 3, seed: int = 0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    targets = tuple(RewardTargetSpec(tuple(map(float, y)), 1.0, 10_000.0)
                    for y in rng.uniform(0, 100, (n_targets, 2)))
    mission = MrcpMissionSpec(space=((0.0, 100.0), (0.0, 100.0)), base=(50.0, 50.0),
                              targets=targets, agents=(RewardAgentSpec((50.0, 50.0)),))
    policy = TimedCrh(lookahead=lookahead)
    policy.timings = []
    run_mrcp(mission, policy)
    first = policy.timings[0]
    return {"decisions": len(policy.timings), "median_s": statistics.median(policy.timings),
            "first_s": first, "max_s": max(policy.timings)}


def table_wall_time() -> float:
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        run_experiment(get("table-2.1"), Path(folder), quick=False)
        return time.perf_counter() - started


if __name__ == "__main__":
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    d = decision_time()
    print(f"3-step CRH, 100 targets: {d['decisions']} decisions, median {d['median_s'] * 1e3:.2f} ms "
          f"(first {d['first_s'] * 1e3:.2f} ms, max {d['max_s'] * 1e3:.2f} ms)")
    print(f"table-2.1 wall time: {table_wall_time():.1f} s")
