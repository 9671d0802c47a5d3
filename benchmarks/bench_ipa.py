"""Cost of one IPA gradient (both sweeps: adjoint, the default, and forward) against one plain
simulation and against central finite differences, measured side by side in one run, on a
mission whose agents fly curves.

    python benchmarks/bench_ipa.py [--repeats 5] [--case-iii ellipse|fourier] [--clock wall|cpu] [--no-fd]

The mission is examples/case-ii.toml with each agent's waypoint tour replaced by an ellipse
through the base (Fourier with 2 harmonics for agent 1), so that Theta has 5 + 8 entries;
with ``--case-iii`` it is the start curves of table-4.4's elliptical or Fourier row instead.
"""

from __future__ import annotations

import os

# one BLAS thread: otherwise the CPU clock counts its threads spinning after a large product
# in whichever run comes next (and on 2 shared cores they slow the wall clock too)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.mission import load_mission, validate  # noqa: E402
from models.simulate import simulate  # noqa: E402
from models.spec import EllipseSpec, FourierSpec  # noqa: E402
from policies.ipa import SWEEPS, simulate_with_gradient  # noqa: E402
from policies.trajectories import theta_of, with_theta  # noqa: E402


def curve_mission():
    root = Path(__file__).resolve().parents[1]
    m = load_mission(root / "examples" / "case-ii.toml")
    ellipse = EllipseSpec((5.0, 7.0), (2.6, 2.0), 0.0)  # passes the base (5, 5) at rho = -pi/2
    fourier = FourierSpec((1.0, 1.0), (2.5, 0.6), (2.2, 0.4), (0.3, 1.1), (2.0, 0.2))
    agents = (
        dataclasses.replace(m.agents[0], motion=ellipse, start=(7.6, 7.0)),
        dataclasses.replace(m.agents[1], motion=fourier, start=m.base.position),
    )
    return validate(dataclasses.replace(m, agents=agents))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--case-iii", choices=("ellipse", "fourier"))
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="cpu: this process's CPU time (less sensitive to other load on a shared machine)")
    parser.add_argument("--no-fd", action="store_true", help="skip the finite differences (many repeats)")
    args = parser.parse_args(argv)
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    if args.case_iii:
        from analysis.experiments_optimized import HARMONICS, load_example
        from policies.optimize import starting_mission

        mission = starting_mission(load_example("case-iii.toml"), args.case_iii, HARMONICS)
    else:
        mission = curve_mission()
    theta = theta_of(mission)
    for sweep in SWEEPS:
        simulate_with_gradient(mission, sweep=sweep)  # warm caches and imports
    plain, ipa, forward, fd = [], [], [], []
    for _ in range(args.repeats):
        t0 = clock()
        simulate(mission, plot_samples=0)
        t1 = clock()
        simulate_with_gradient(mission, sweep="forward")[1].gradient()
        t_forward = clock()
        simulate_with_gradient(mission)[1].gradient()  # the adjoint's backward sweep is in gradient()
        t2 = clock()
        if not args.no_fd:
            for k in range(theta.size):
                for sign in (1.0, -1.0):
                    th = theta.copy()
                    th[k] += sign * 1e-6
                    simulate(with_theta(mission, th), plot_samples=0)
        t3 = clock()
        plain.append(t1 - t0)
        forward.append(t_forward - t1)
        ipa.append(t2 - t_forward)
        fd.append(t3 - t2)
    p = statistics.median(plain)
    print(f"Theta has {theta.size} entries; medians over {args.repeats} runs ({args.clock} clock; "
          "ratios: of each repeat's runs)")
    print(f"plain simulation:            {p:.4f} s")
    for label, runs in (("adjoint", ipa), ("forward", forward)):
        # ratios of the runs made back to back, then their median: steadier than a ratio of
        # medians on a shared machine whose speed drifts between repeats
        ratio = statistics.median(b / a for a, b in zip(plain, runs))
        print(f"+ IPA gradient, {label:8s}     {statistics.median(runs):.4f} s  ({ratio:.2f}x a plain simulation)")
    if not args.no_fd:
        f, fd_ratio = statistics.median(fd), statistics.median(c / b for b, c in zip(ipa, fd))
        print(f"central finite differences:  {f:.4f} s  ({fd_ratio:.1f}x the adjoint IPA run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
