"""Where the IPA estimator's time goes, on the mission of bench_ipa.py: the cumulative time of
each part under cProfile, as a share of the whole gradient run, and the lazy state's share of
both runs (the profiler's overhead inflates many small calls, so read the shares, not the
seconds).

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
from policies.ipa import simulate_with_gradient  # noqa: E402

PARTS = {  # label -> the functions (file suffix, name) whose cumulative times it adds
    "estimator between events (_segment)": [("policies/ipa.py", "_segment")],
    "  ds/dTheta at the nodes (_paths)": [("policies/ipa.py", "_paths")],
    "  running integrals of grad d . s' (running_adaptive)": [("des/quadrature.py", "running_adaptive")],
    "  closest approaches (closest_time)": [("models/motion.py", "closest_time")],
    "  dJ1, dJ2, dJ4 on the rule (_integrals)": [("policies/ipa.py", "_integrals")],
    "  dJ3 integrand (_idling_gradient)": [("policies/ipa.py", "_idling_gradient")],
    "  dJ3 mesh (_idle, _idling_levels)": [("policies/ipa.py", "_idle"), ("policies/ipa.py", "_idling_levels")],
    "estimator at events (on_event)": [("policies/ipa.py", "on_event")],
    "the run's lazy state: integrals of p to the nodes (integral_p)": [("models/motion.py", "integral_p")],
}
PLAIN_PARTS = {label: functions for label, functions in PARTS.items() if label.startswith("the run's")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    mission = curve_mission()
    simulate_with_gradient(mission)  # warm caches and imports
    for run, entry, parts in (("gradient", simulate_with_gradient, PARTS),
                              ("plain", lambda m: simulate(m, plot_samples=0), PLAIN_PARTS)):
        profile = cProfile.Profile()
        profile.enable()
        for _ in range(args.repeats):
            entry(mission)
        profile.disable()
        cumulative = {(path, name): cum for (path, _, name), (_, _, _, cum, _) in pstats.Stats(profile).stats.items()}
        total = sum(cum for (path, name), cum in cumulative.items() if name == "simulate")
        print(f"share of the {run} run's time ({args.repeats} runs under cProfile):")
        for label, functions in parts.items():
            part = sum(cum for (path, name), cum in cumulative.items()
                       if any(name == f and path.endswith(suffix) for suffix, f in functions))
            print(f"  {label:64s} {100 * part / total:5.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
