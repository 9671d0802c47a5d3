"""Full-depth look-ahead against the exact optimum: one agent (or a team of ``--agents N``,
against :func:`policies.mrcp_optimum.optimal_team`), 7 random targets, look-ahead 7 (or
``--lookahead K``), on the instances of tests/test_crh.py (seed 5), with the active sets of
Lemma 2.1 (2.23) or by their definition (2.19) (``--active exact``,
:func:`policies.crh_terms.arc_targets`), with the thesis's tree (the defaults) or the visit tree
over every open target (``--tree visits --headings all``, which holds every visit order).

    python benchmarks/lookahead_vs_optimum.py [--instances 12] [--active lemma|exact] [--lookahead 7]
                                              [--rewards random|lambda|equal] [--seed 5]
                                              [--tree hops|visits] [--headings active|all]
                                              [--no-prune] [--agents 1]

``--rewards``: lambda ~ U(2, 12) and D ~ U(100, 400) (``random``, the default), lambda ~
U(2, 12) and D = 300 (``lambda``), or lambda = 10 and D = 300 (``equal``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import policies.crh as crh  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from policies.crh import Crh  # noqa: E402
from policies.crh_terms import active_targets, arc_targets  # noqa: E402
from policies.mrcp_optimum import optimal_team  # noqa: E402
from test_crh import team  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=12)
    parser.add_argument("--active", choices=("lemma", "exact"), default="lemma")
    parser.add_argument("--lookahead", type=int, default=7)
    parser.add_argument("--rewards", choices=("random", "lambda", "equal"), default="random")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--tree", choices=crh.TREES, default="hops")
    parser.add_argument("--headings", choices=crh.HEADING_SETS, default="active")
    parser.add_argument("--agents", type=int, default=1,
                        help="team size; agents after the first start at random points")
    parser.add_argument("--no-prune", action="store_true",
                        help="expand every subtree (no branch and bound; same decisions, slower)")
    args = parser.parse_args(argv)
    differ = [0, 0]  # active-set evaluations of the look-ahead trees where (2.23) and (2.19) differ, all

    def compared(*circle):
        exact, lemma = arc_targets(*circle), active_targets(*circle)
        differ[0] += bool(np.any(exact != lemma))
        differ[1] += 1
        return exact if args.active == "exact" else lemma

    crh.ACTIVE_SETS[args.active] = compared
    rng = np.random.default_rng(args.seed)
    gaps, wall = [], []
    for _ in range(args.instances):
        x, Y = rng.uniform(0, 100, 2), rng.uniform(0, 100, (7, 2))
        lam, D = rng.uniform(2, 12, 7), rng.uniform(100, 400, 7)
        if args.rewards != "random":
            D = np.full(7, 300.0)
        if args.rewards == "equal":
            lam = np.full(7, 10.0)
        starts = np.vstack([x, rng.uniform(0, 100, (args.agents - 1, 2))])
        best = optimal_team(starts, Y, lam, D)
        policy = Crh(lookahead=args.lookahead, active=args.active, tree=args.tree,
                     headings=args.headings)
        if args.no_prune:
            policy.planner = crh.Planner(policy.params, prune=False)
        started = time.perf_counter()
        run = run_mrcp(team(starts, Y, lam, D), policy).summary
        wall.append(time.perf_counter() - started)
        gaps.append(1.0 - run["total_reward"] / best.reward)
        print(f"gap {100 * gaps[-1]:7.4f}%  CRH tours {run['tours']}  optimal "
              f"{[list(o) for o in best.orders]}  headed for "
              f"{[d.targets for d in policy.decisions]}")
    gaps = np.array(gaps)
    print(f"look-ahead {args.lookahead} ({args.tree}, {args.headings} headings), {args.rewards} rewards, "
          f"{'exact (2.19)' if args.active == 'exact' else 'Lemma 2.1'} "
          f"active sets: optimum on "
          f"{int(np.sum(gaps <= 1e-6))} of {gaps.size}, never above: {bool(np.all(gaps >= -1e-6))}, "
          f"largest gap {100 * max(gaps.max(), 0.0):.3f}%, {np.mean(wall):.2f} s a CRH run"
          + (f"; the two active sets differ in {differ[0]} of {differ[1]} evaluations"
             if differ[1] else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
