"""Full-depth look-ahead against the exact optimum: one agent, 7 random targets, look-ahead 7,
on the instances of tests/test_crh.py (seed 5), with the active sets of Lemma 2.1 (2.23) or
computed exactly by dense sampling of F_j (``--exact-active``, 20000 points).

    python benchmarks/lookahead_vs_optimum.py [--instances 12] [--exact-active]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import policies.crh as crh  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from policies.crh_terms import travel_cost  # noqa: E402
from policies.mrcp_optimum import optimal_order  # noqa: E402
from test_crh import one_agent  # noqa: E402

THETA = np.linspace(0.0, 2.0 * np.pi, 20000, endpoint=False)


def sampled_active(x, radius, Y, rho, zeta) -> np.ndarray:
    """The targets of least travel cost somewhere on the circle F_j (the definition)."""
    X = x + radius * np.stack((np.cos(THETA), np.sin(THETA)), 1)
    mask = np.zeros(len(Y), bool)
    mask[np.unique(np.argmin(travel_cost(X, Y, rho, zeta), 1))] = True
    return mask


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=12)
    parser.add_argument("--exact-active", action="store_true")
    args = parser.parse_args(argv)
    if args.exact_active:
        crh.active_targets = sampled_active
    rng = np.random.default_rng(5)
    gaps = []
    for _ in range(args.instances):
        x, Y = rng.uniform(0, 100, 2), rng.uniform(0, 100, (7, 2))
        lam, D = rng.uniform(2, 12, 7), rng.uniform(100, 400, 7)
        best = optimal_order(x, Y, lam, D).reward
        got = run_mrcp(one_agent(x, Y, lam, D), crh.Crh(lookahead=7)).summary["total_reward"]
        gaps.append(1.0 - got / best)
    gaps = np.array(gaps)
    print(f"{'exact' if args.exact_active else 'Lemma 2.1'} active sets: optimum on "
          f"{int(np.sum(gaps <= 1e-6))} of {gaps.size}, never above: {bool(np.all(gaps >= -1e-6))}, "
          f"largest gap {100 * gaps.max():.3f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
