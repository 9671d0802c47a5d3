"""The dJ3 mesh graded as deep as each end of a mode needs (``PathGradient._idling_levels``, both sweeps)
against one graded the full IDLING_LEVELS at every end, on the 50 random pairs of
tests/test_ipa.py: the largest relative difference of the gradients.

    python benchmarks/ipa_idling_levels.py        (about half a minute)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from policies.ipa import IDLING_LEVELS, PathGradient, simulate_with_gradient  # noqa: E402
from test_ipa import _pairs  # noqa: E402


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    adaptive = PathGradient._idling_levels
    worst = 0.0
    for mission in _pairs():
        g = simulate_with_gradient(mission)[1].gradient()
        PathGradient._idling_levels = lambda self, seg, idle: (IDLING_LEVELS, IDLING_LEVELS)
        try:
            full = simulate_with_gradient(mission)[1].gradient()
        finally:
            PathGradient._idling_levels = adaptive
        worst = max(worst, float((np.abs(g - full) / np.maximum(np.abs(full), 1e-12)).max()))
    print(f"largest relative difference, graded as needed vs {IDLING_LEVELS} levels everywhere: {worst:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
