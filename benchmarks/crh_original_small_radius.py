"""The original CRH at a target of tiny capture radius: a 10 x 10 space, the agent at the
centre, a target 2 ahead (radius s) and one 4 beyond it to the side (a point). With s > 0 the
lower-bound collection time (2.13), (c - s)^+ / V, is flat within s of the target, the pattern
search leaves the exact aim for a heading of equal value that nears the other target, and the
agent dithers past the first (docs/crh-original.md). Prints, per radius, when each controller
collects the two targets and its events. A second.

    python benchmarks/crh_original_small_radius.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.mission import mission_from_dict  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from policies import make_policy  # noqa: E402


def main() -> int:
    print(f"{'radius':>7} {'policy':>13} {'collected at':>22} {'events':>7}")
    for radius in (0.0, 1e-12, 1e-9, 1e-8, 1e-6, 1e-3, 0.1):
        mission = mission_from_dict({
            "kind": "mrcp", "space": [[0, 10], [0, 10]], "base": {"position": [5, 5]},
            "targets": [{"position": [7.0, 5.0], "reward": 1, "deadline": 100, "radius": radius},
                        {"position": [7.0, 9.0], "reward": 1, "deadline": 100}],
            "agents": [{"start": [5, 5]}]})
        for name in ("crh", "crh-original"):
            run = run_mrcp(mission, make_policy(name))
            times = ", ".join(f"{t:.4g}" for t in run.system.collected_at[:2])
            print(f"{radius:>7g} {name:>13} {times:>22} {run.summary['events_total']:>7}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
