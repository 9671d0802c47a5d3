"""IPA against finite differences when a path passes exactly over the base's centre: Case I
from its elliptical start curves (which pass through the base), for base ranges from 0.5 down
to 1e-4, and with both ellipses moved off the centre by a little. Prints the largest gap
between the gradient of J2 (the forward sweep's, dJ2 of (4.39); both sweeps agree) and
five-point central differences of J2 (h = 1e-6, error O(h^4)), and the gradient's norm.

Over the centre the delivery rate beta p_B(d) has its apex (a kink for an exact pass), so the
objective's rule is cut there (``models.harvesting.PASS_CUT``), and an exact pass is among the
curve's closest approaches that grade the distance integral (docs/ipa.md). At ranges of 0.005
and below what is left is the differences' own error: over an exact pass J2 has a term like
delta^2 log delta in the pass's offset, whose h^2 log h error the five-point rule leaves.

    python benchmarks/ipa_centre_pass.py            (about a minute)
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from models.mission import load_mission  # noqa: E402
from models.simulate import simulate  # noqa: E402
from policies.ipa import simulate_with_gradient  # noqa: E402
from policies.optimize import starting_mission  # noqa: E402
from policies.trajectories import theta_of, with_theta  # noqa: E402

H = 1e-6


def gap(base_range: float, offset: float) -> tuple[float, float]:
    """(largest |dJ2 - FD|, |FD|)."""
    case = load_mission(ROOT / "examples" / "case-i.toml")
    mission = starting_mission(replace(case, base=replace(case.base, range=base_range)), "ellipse")
    theta = theta_of(mission)
    theta[[0, 5]] += offset  # the ellipses' centres, x
    mission = with_theta(mission, theta)
    _, estimator = simulate_with_gradient(mission, sweep="forward")
    ipa = estimator.integrals[1] / estimator.system.T

    def J2(step: np.ndarray) -> float:
        return simulate(with_theta(mission, theta + step), plot_samples=0).summary["J2"]

    fd = np.array([(8.0 * (J2(H * e) - J2(-H * e)) - (J2(2 * H * e) - J2(-2 * H * e))) / (12 * H)
                   for e in np.eye(theta.size)])
    return float(np.abs(ipa - fd).max()), float(np.linalg.norm(fd))


def main() -> int:
    print(f"{'base range':>10} {'offset':>8} {'max |dJ2 - FD|':>15} {'|FD|':>8}")
    for base_range, offset in [(0.5, 0.0), (0.1, 0.0), (0.02, 0.0), (0.01, 0.0), (0.005, 0.0), (1e-3, 0.0),
                               (1e-4, 0.0), (0.01, 1e-4), (0.01, 1e-3)]:
        err, norm = gap(base_range, offset)
        print(f"{base_range:>10g} {offset:>8g} {err:>15.2e} {norm:>8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
