"""IPA against central finite differences on the 50 random pairs of tests/test_ipa.py:
share of coordinates within 1e-3 (in all and per trajectory family), median and worst error,
for the exact and thesis forms, with the adjoint sweep (the default) or the forward one, and
the largest difference between the two sweeps' gradients (relative to the largest entry).

    python benchmarks/ipa_accuracy.py [--close-pass C] [--sweep adjoint|forward]       (about 1-2 minutes)

``--close-pass`` overrides ``policies.ipa.CLOSE_PASS`` (0: no grading towards the closest
approach, the adaptive bisection alone; a large value: grading towards it on every pass).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import policies.ipa as ipa  # noqa: E402
from policies.ipa import simulate_with_gradient  # noqa: E402
from policies.trajectories import agent_theta  # noqa: E402
from test_ipa import _finite_differences, _pairs, _relative  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--close-pass", type=float, default=ipa.CLOSE_PASS)
    parser.add_argument("--sweep", choices=ipa.SWEEPS, default="adjoint")
    args = parser.parse_args(argv)
    ipa.CLOSE_PASS = args.close_pass
    exact, thesis, family, between = [], [], [], 0.0
    other = next(sweep for sweep in ipa.SWEEPS if sweep != args.sweep)
    for mission in _pairs():
        fd = _finite_differences(mission)
        for form, errors in ((True, exact), (False, thesis)):
            g = simulate_with_gradient(mission, exact=form, sweep=args.sweep)[1].gradient()
            errors.append(_relative(g, fd))
            h = simulate_with_gradient(mission, exact=form, sweep=other)[1].gradient()
            between = max(between, float(np.abs(g - h).max() / np.abs(h).max()))
        family += [a.motion.kind for a in mission.agents for _ in agent_theta(a)]
    family = np.array(family)
    for name, errors in (("exact", np.concatenate(exact)), ("thesis (A.31)", np.concatenate(thesis))):
        print(f"{name:14s} {errors.size} coordinates: {np.mean(errors <= 1e-3):.1%} within 1e-3, "
              f"median {np.median(errors):.2e}, worst {errors.max():.2e}")
        for kind in sorted(set(family)):
            part = errors[family == kind]
            print(f"  {kind:12s} {part.size} coordinates: {np.mean(part <= 1e-3):.1%} within 1e-3")
    print(f"{args.sweep} against {other} sweep, both forms: largest difference {between:.1e} of the largest entry")
    return 0


if __name__ == "__main__":
    sys.exit(main())
