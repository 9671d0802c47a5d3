"""Where the IPA estimators' time goes, on the mission of bench_ipa.py: the cumulative time of
each part under cProfile, as a share of the whole gradient run (forward sweep, then adjoint),
and the lazy state's share of the runs (the profiler's overhead inflates many small calls, so
read the shares, not the seconds).

    python benchmarks/ipa_profile.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_ipa import curve_mission  # noqa: E402
from models.simulate import simulate  # noqa: E402
from policies.ipa import SWEEPS, simulate_with_gradient  # noqa: E402

PARTS = {  # label -> the functions (file suffix, name) whose cumulative times it adds
    "estimator between events (_segment)": [("policies/ipa.py", "_segment")],
    "  ds/dTheta at the nodes (_paths)": [("policies/ipa.py", "_paths")],
    "  running integrals of grad d . s' (running_adaptive)": [("des/quadrature.py", "running_adaptive")],
    "  closest approaches (closest_time)": [("models/motion.py", "closest_time")],
    "  dJ1, dJ2, dJ4 on the rule (_integrals)": [("policies/ipa.py", "_integrals")],
    "  dJ3 weights and meshes (_idle_stretches, _idling_meshes)": [
        ("policies/ipa.py", "_idle_stretches"), ("policies/ipa.py", "_idling_meshes")],
    "estimator at events (on_event)": [("policies/ipa.py", "on_event")],
}
ADJOINT_PARTS = {
    "recording between events (_segment)": [("policies/ipa_adjoint.py", "_segment")],
    "  the flows' panels (_flow)": [("policies/ipa_adjoint.py", "_flow")],
    "  J4's parts (_j4_parts)": [("policies/ipa.py", "_j4_parts")],
    "  dJ3 weights at the nodes (_idle_stretches)": [("policies/ipa.py", "_idle_stretches")],
    "recording at events (on_event)": [("policies/ipa_adjoint.py", "on_event")],
    "the backward sweep (gradient)": [("policies/ipa_adjoint.py", "gradient")],
    "  dJ3 meshes of the run (_idling_weights_of_run)": [("policies/ipa_adjoint.py", "_idling_weights_of_run")],
    "  the transposed running integrals (running_adjoint)": [("des/quadrature.py", "running_adjoint")],
    "  the contraction with ds/dTheta (dposition_weighted)": [("models/motion.py", "dposition_weighted")],
}
LAZY = {"the run's lazy state: integrals of p to the nodes (integral_p)": [("models/motion.py", "integral_p")],
        "J3's refined panels (idling_refinement)": [("models/objective.py", "idling_refinement")]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    mission = curve_mission()
    for sweep in SWEEPS:
        simulate_with_gradient(mission, sweep=sweep)[1].gradient()  # warm caches and imports
    runs = [(f"{sweep} gradient", lambda m, sweep=sweep: simulate_with_gradient(m, sweep=sweep)[1].gradient(),
             {**parts, **LAZY}) for sweep, parts in (("forward", PARTS), ("adjoint", ADJOINT_PARTS))]
    for run, entry, parts in runs + [("plain", lambda m: simulate(m, plot_samples=0), LAZY)]:
        profile = cProfile.Profile()
        profile.enable()
        for _ in range(args.repeats):
            entry(mission)
        profile.disable()
        cumulative = {(path, name): cum for (path, _, name), (_, _, _, cum, _) in pstats.Stats(profile).stats.items()}
        total = sum(cum for (path, name), cum in cumulative.items() if name in ("simulate", "gradient")
                    and path.endswith(("models/simulate.py", "policies/ipa.py", "policies/ipa_adjoint.py")))
        print(f"share of the {run} run's time ({args.repeats} runs under cProfile):")
        for label, functions in parts.items():
            part = sum(cum for (path, name), cum in cumulative.items()
                       if any(name == f and path.endswith(suffix) for suffix, f in functions))
            print(f"  {label:64s} {100 * part / total:5.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
