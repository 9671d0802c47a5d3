"""What a variant of the new CRH changes against the thesis's controller (the defaults of
:class:`policies.crh.CrhParams`), side by side in one run: the 3-step CRH's reward on Table
2.2's missions (paired difference, 95% interval), and the 2-step CRH's closed tour on TSPLIB
instances (EUC_2D lengths), with the wall time of each. The variant is ``--set KEY=VALUE``
(default ``active=exact``: the active sets by their definition (2.19) against Lemma 2.1's
(2.23); ``tree=visits``: look-ahead levels that each run to the next collection).

    python benchmarks/crh_variants.py [--set active=exact] [--missions 20]
                                      [--instances att48 eil51 berlin52 st70]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_crh_original import mean_interval, table_2_2_mission  # noqa: E402
from analysis.experiments_mrcp import tsplib_dir  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from models.tsplib import distance_matrix, read_tsp, tour_length, tsp_mission  # noqa: E402
from policies.crh import Crh, CrhParams  # noqa: E402


def timed(mission, **params):
    t0 = time.perf_counter()
    run = run_mrcp(mission, Crh(**{"gamma": 0.0, **params}))
    return run.summary, time.perf_counter() - t0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", default="active=exact", metavar="KEY=VALUE")
    parser.add_argument("--missions", type=int, default=20)
    parser.add_argument("--instances", nargs="*", default=["att48", "eil51", "berlin52", "st70"])
    args = parser.parse_args(argv)
    key, _, value = args.set.partition("=")
    if key not in CrhParams.__dataclass_fields__ or key == "lookahead":
        parser.error(f"--set: {key!r} is not a CrhParams field other than lookahead")
    default = getattr(CrhParams(), key)
    if default is None:
        parser.error(f"--set: {key!r} has no default to compare with")
    variants = {"thesis": {}, "variant": {key: type(default)(value)}}
    label = f"{key}={value} against {key}={default}"

    reward = {v: [] for v in variants}
    wall = {v: 0.0 for v in variants}
    for k in range(1, args.missions + 1):
        mission = table_2_2_mission(k)
        for v, params in variants.items():
            summary, seconds = timed(mission, lookahead=3, delta=0.0, **params)
            reward[v].append(summary["total_reward"])
            wall[v] += seconds
    diff = np.array(reward["variant"]) - np.array(reward["thesis"])
    mean, lo, hi = mean_interval(diff)
    print(f"{label}. Table 2.2 missions 1..{args.missions}, 3-step CRH: mean reward "
          f"{np.mean(reward['thesis']):.3f} against {np.mean(reward['variant']):.3f}; difference "
          f"{mean:+.3f} [{lo:+.3f}, {hi:+.3f}] (95%), better on {int(np.sum(diff > 1e-9))}, worse on "
          f"{int(np.sum(diff < -1e-9))}; wall time {wall['variant'] / wall['thesis']:.2f}x")

    folder = tsplib_dir()
    print(f"\n{'instance':10} {'thesis':>10} {'variant':>10} {'change':>8} {'time ratio':>11}")
    for name in args.instances:
        instance = read_tsp(folder / f"{name}.tsp")
        D = distance_matrix(instance, "EUC_2D")
        length, seconds = {}, {}
        for v, params in variants.items():
            summary, seconds[v] = timed(tsp_mission(instance), lookahead=2, **params)
            length[v] = tour_length(D, np.array([0] + [i + 1 for i in summary["tours"][0]]))
        change = 100.0 * (length["variant"] / length["thesis"] - 1.0)
        print(f"{name:10} {length['thesis']:10.0f} {length['variant']:10.0f} {change:+7.2f}% "
              f"{seconds['variant'] / seconds['thesis']:10.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
