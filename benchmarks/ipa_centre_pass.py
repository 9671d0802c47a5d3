"""IPA against finite differences when a path passes exactly over the base's centre: Case I
from its elliptical start curves (which pass through the base), for base ranges from 0.5 down
to 1e-4, and with both ellipses moved off the centre by a little. Prints the largest gap
between the gradient of J2 (the forward sweep's, dJ2 of (4.39); both sweeps agree) and
five-point central differences of J2 (h = 1e-6, error O(h^4)), the gradient's norm, and the
largest gap between the two sweeps' gradients of J.

Over the centre the delivery rate beta p_B(d) has its apex (a kink for an exact pass), so the
objective's rule is cut there (``models.harvesting.PASS_CUT``), and an exact pass is among the
curve's closest approaches that grade the distance integral (docs/ipa.md). At ranges of 0.005
and below what is left is the differences' own error: over an exact pass J2 has a term like
delta^2 log delta in the pass's offset, whose h^2 log h error the five-point rule leaves.

    python benchmarks/ipa_centre_pass.py                  (about 90 s)
    python benchmarks/ipa_centre_pass.py --convergence    (the differences' own error at 0.005)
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


def start(base_range: float, offset: float = 0.0, horizon: float | None = None):
    """Case I's elliptical start curves with the given base range (and horizon), both ellipses
    moved ``offset`` off the centre in x; and their Theta."""
    case = load_mission(ROOT / "examples" / "case-i.toml")
    case = replace(case, base=replace(case.base, range=base_range), horizon=horizon or case.horizon)
    mission = starting_mission(case, "ellipse")
    theta = theta_of(mission)
    theta[[0, 5]] += offset  # the ellipses' centres, x
    return with_theta(mission, theta), theta


def J2(mission, theta: np.ndarray) -> float:
    return simulate(with_theta(mission, theta), plot_samples=0).summary["J2"]


def gap(base_range: float, offset: float) -> tuple[float, float, float]:
    """(largest |dJ2 - FD|, |FD|, largest gap between the two sweeps' whole gradients)."""
    mission, theta = start(base_range, offset)
    _, forward = simulate_with_gradient(mission, sweep="forward")
    _, adjoint = simulate_with_gradient(mission, sweep="adjoint")
    ipa = forward.integrals[1] / forward.system.T
    fd = np.array([(8.0 * (J2(mission, theta + H * e) - J2(mission, theta - H * e))
                    - (J2(mission, theta + 2 * H * e) - J2(mission, theta - 2 * H * e))) / (12 * H)
                   for e in np.eye(theta.size)])
    return (float(np.abs(ipa - fd).max()), float(np.linalg.norm(fd)),
            float(np.abs(forward.gradient() - adjoint.gradient()).max()))


def convergence() -> None:
    """At base range 0.005, horizon 9.5 (just after agent 1's exact pass while delivering), on
    the coordinate of the largest gap: central and one-sided differences minus dJ2, by h. The
    central error follows A h^2 log h (J2 has a delta^2 log delta term in the pass's offset),
    the one-sided one h log h; both go to the gradient."""
    mission, theta = start(0.005, horizon=9.5)
    _, forward = simulate_with_gradient(mission, sweep="forward")
    k = 7
    ipa = forward.integrals[1][k] / forward.system.T
    e = np.eye(theta.size)[k]
    J0 = J2(mission, theta)
    print(f"{'h':>6} {'central - dJ2':>14} {'/ (h^2 log h)':>14} {'forward - dJ2':>14}")
    for h in (1e-5, 3e-6, 1e-6):
        plus, minus = J2(mission, theta + h * e), J2(mission, theta - h * e)
        central = (plus - minus) / (2 * h) - ipa
        print(f"{h:>6.0e} {central:>14.3e} {central / (h * h * np.log(h)):>14.4g} {(plus - J0) / h - ipa:>14.3e}")


def main() -> int:
    if sys.argv[1:] == ["--convergence"]:
        convergence()
        return 0
    print(f"{'base range':>10} {'offset':>8} {'max |dJ2 - FD|':>15} {'|FD|':>8} {'sweeps apart':>13}")
    for base_range, offset in [(0.5, 0.0), (0.1, 0.0), (0.02, 0.0), (0.01, 0.0), (0.005, 0.0), (1e-3, 0.0),
                               (1e-4, 0.0), (0.01, 1e-4), (0.01, 1e-3)]:
        err, norm, sweeps = gap(base_range, offset)
        print(f"{base_range:>10g} {offset:>8g} {err:>15.2e} {norm:>8.3f} {sweeps:>13.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
