"""How much of table-2.1 rests on exact ties: each instance's unrefined minimum error (best of
the 2- and 3-step full-information and limited-range tours, as ``min_error_pct``) when every
city is moved by at most ``--jitter`` of the instance's larger side (default 1e-8, far below
the precision of its coordinates), so that distances tied exactly in the file (integer grids:
eil51, eil76) are no longer tied and the CRH's tie rules (first of equal maxima, the nearest
target of equal distances) choose otherwise. The tours are measured on the original
coordinates in the thesis's form (``min_error_exact_pct``: the unrounded Euclidean length cut
to an integer, the percentage cut to 0.1 and compared with the thesis's). An instance without
exact ties keeps its tours; one with them shows how far the thesis's number may be a tie rule
away from ours. Mathematically tied quantities computed along different paths differ in their
last bits, so which of them wins is an accident of floating point: the thesis's own runs are
likely one such draw. The last columns count
the runs whose 2-step, 3-step and limited-range lengths are within 1 of the thesis's (as
``benchmarks/table_2_1_matches.py`` counts them), and those that match both full-information
numbers at once.

    python benchmarks/table_2_1_ties.py [--runs 20] [--jitter 1e-8] [--seed 0] [--instances eil51 ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_mrcp import (  # noqa: E402
    SENSING_FRACTION, TABLE_2_1_INSTANCES, THESIS_TABLE_2_1, euclidean, thesis_length, tsplib_dir,
    tsplib_optimum)
from models.tsplib import distance_matrix, read_tsp  # noqa: E402


def lengths(instance, E: np.ndarray, sensing: float) -> np.ndarray:
    """The CRH's 2-step, 3-step and limited-range (best of 2 and 3 steps) tour lengths on
    ``instance`` in the thesis's form, measured with the Euclidean distances E
    (:func:`analysis.experiments_mrcp.thesis_length`)."""
    two, three, *limited = [thesis_length(instance, k, s, E=E) for s in (None, sensing) for k in (2, 3)]
    return np.array([two, three, min(limited)])


def minimum_error(lengths: np.ndarray, optimal: float) -> float:
    """min_error_exact_pct of table-2.1, cut to 0.1 as the thesis's percentages are."""
    return math.floor(1000.0 * (lengths.min() - optimal) / optimal) / 10.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="jittered runs per instance")
    parser.add_argument("--jitter", type=float, default=1e-8,
                        help="largest move of a city, as a fraction of the larger side")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--instances", nargs="*", default=list(TABLE_2_1_INSTANCES))
    args = parser.parse_args(argv)
    print(f"minimum error % in the thesis's form over {args.runs} jittered runs, and the runs "
          "whose lengths are within 1 of the thesis's")
    print(f"{'instance':10}{'as given':>10}{'mean':>8}{'min':>8}{'max':>8}{'thesis':>8}"
          f"{'<= thesis':>11}{'2-step':>8}{'3-step':>8}{'limited':>9}{'2&3-step':>10}")
    for name in args.instances:
        instance = read_tsp(tsplib_dir() / f"{name}.tsp")
        optimal = tsplib_optimum(name, distance_matrix(instance, "EUC_2D"))  # as table-2.1's
        E, side = euclidean(instance), float(np.ptp(instance.coords, axis=0).max())
        sensing = SENSING_FRACTION * side
        rng = np.random.default_rng([args.seed, *name.encode()])  # the same draws in any selection
        given = minimum_error(lengths(instance, E, sensing), optimal)
        runs = np.array([lengths(dataclasses.replace(instance, coords=instance.coords + rng.uniform(
            -args.jitter * side, args.jitter * side, instance.coords.shape)), E, sensing)
            for _ in range(args.runs)])
        errors = np.array([minimum_error(row, optimal) for row in runs])
        *thesis_lengths, thesis = THESIS_TABLE_2_1[name][1:]
        match = np.abs(runs - np.array(thesis_lengths)) <= 1
        print(f"{name:10}{given:9.1f}%{errors.mean():7.1f}%{errors.min():7.1f}%{errors.max():7.1f}%"
              f"{thesis:7.1f}%{int((errors <= thesis).sum()):>11d}"
              + "".join(f"{int(c):>{w}d}" for c, w in zip(match.sum(axis=0), (8, 8, 9)))
              + f"{int(match[:, :2].all(axis=1).sum()):>10d}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
