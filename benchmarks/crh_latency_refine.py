"""Which reward-to-go refinement shortens table-2.1's tours, side by side in one run: the
greedy tours (2.26)-(2.27) as the thesis, improved by 2-opt on their travel cost (``refine =
"2opt"``, the table's refined columns), by 2-opt and Or-opt alternated on it (``refine =
"2opt-oropt"``: a better estimate of the tour's travel cost, thesis 5.1.1's "heuristic
methods"), or improved by 2-opt on the sum of collection times
(:func:`policies.tsp_reference.latency_two_opt`). In the TSP use every rate lambda_i / D_i is
equal, so a path's reward (2.29) is linear in that sum: the last variant refines the
reward-to-go on the reward itself. For each, the best of the 2- and 3-step full-information
tours: its error against the optimum and the smallest sum of collection times (unrounded
Euclidean, the `sum_tau_*` columns of table-2.1), and at the end each variant's run time as a
ratio to the greedy one's (all timed in this run).

    python benchmarks/crh_latency_refine.py [--instances att48 eil51 ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_mrcp import TABLE_2_1_INSTANCES, crh_tour, euclidean, tsplib_dir, tsplib_optimum  # noqa: E402
from models.tsplib import collection_times, distance_matrix, read_tsp, tour_length  # noqa: E402
from policies.crh import Crh, Planner  # noqa: E402
from policies.tsp_reference import latency_two_opt  # noqa: E402

VARIANTS = ("greedy", "2opt", "2opt-oropt", "latency")
REFINE = {"greedy": "none", "2opt": "2opt", "2opt-oropt": "2opt-oropt"}


class LatencyPlanner(Planner):
    """The greedy tours improved by 2-opt on their sum of collection times."""

    def refined(self, order: np.ndarray) -> np.ndarray:
        return latency_two_opt(self.dist, order)


class LatencyCrh(Crh):
    def __init__(self, **params: object) -> None:
        super().__init__(**params)
        self.planner = LatencyPlanner(self.params)


def best_tour(instance, variant: str) -> tuple[float, float]:
    """(length under EUC_2D, sum of collection times) of the better of the 2- and 3-step tours."""
    D, E = distance_matrix(instance, "EUC_2D"), euclidean(instance)
    out = []
    for lookahead in (2, 3):
        if variant == "latency":
            tour, _ = crh_tour(instance, lookahead, policy=LatencyCrh)
        else:
            tour, _ = crh_tour(instance, lookahead, refine=REFINE[variant])
        out.append((tour_length(D, tour), float(collection_times(E, tour).sum())))
    return min(length for length, _ in out), min(tau for _, tau in out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", nargs="*", default=list(TABLE_2_1_INSTANCES))
    args = parser.parse_args(argv)
    errors = {v: [] for v in VARIANTS}
    seconds = dict.fromkeys(VARIANTS, 0.0)
    print(f"{'instance':10}" + "".join(f"{v + ' error':>18}{v + ' sum tau':>20}" for v in VARIANTS))
    for name in args.instances:
        instance = read_tsp(tsplib_dir() / f"{name}.tsp")
        optimal = tsplib_optimum(name, distance_matrix(instance, "EUC_2D"))  # as table-2.1's
        line = f"{name:10}"
        for v in VARIANTS:
            started = time.perf_counter()
            length, tau = best_tour(instance, v)
            seconds[v] += time.perf_counter() - started
            errors[v].append(100.0 * (length - optimal) / optimal)
            line += f"{errors[v][-1]:17.1f}%{tau:20.0f}"
        print(line, flush=True)
    print("mean error: " + ", ".join(f"{v} {np.mean(errors[v]):.2f}%" for v in VARIANTS))
    print("run time / greedy's: " + ", ".join(f"{v} {seconds[v] / seconds['greedy']:.2f}"
                                            for v in VARIANTS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
