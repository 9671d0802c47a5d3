"""The IPA gradients of bench_ipa.py's mission (exact and thesis forms) and of table-4.4's
start curves, at full precision, saved to or compared with a JSON file: what a change did to
the gradients' last digits. Run it against older code with ``--code DIR`` (a checkout).

    python benchmarks/gradient_digits.py --save FILE [--code DIR]
    python benchmarks/gradient_digits.py --compare FILE
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def gradients() -> dict[str, list[float]]:
    from analysis.experiments_optimized import HARMONICS, load_example
    from bench_ipa import curve_mission
    from policies.ipa import simulate_with_gradient
    from policies.optimize import starting_mission

    out = {}
    for exact in (True, False):
        out[f"bench_ipa {'exact' if exact else 'thesis'}"] = simulate_with_gradient(curve_mission(), exact=exact)[1].gradient()
    for family in ("ellipse", "fourier"):
        mission = starting_mission(load_example("case-iii.toml"), family, HARMONICS)
        out[f"case-iii {family}"] = simulate_with_gradient(mission)[1].gradient()
    return {name: g.tolist() for name, g in out.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--save", type=Path)
    action.add_argument("--compare", type=Path)
    parser.add_argument("--code", type=Path, default=Path(__file__).resolve().parents[1],
                        help="the checkout whose code computes the gradients (default: this one)")
    args = parser.parse_args(argv)
    code = args.code.resolve()
    sys.path[:0] = [str(code), str(code / "benchmarks")]  # its bench_ipa too (which adds the checkout)
    current = gradients()
    if args.save:
        args.save.write_text(json.dumps(current))
        return 0
    saved = json.loads(args.compare.read_text())
    for name, g in current.items():
        a, b = np.array(saved[name]), np.array(g)
        print(f"{name:22s} largest difference {np.max(np.abs(a - b)) / np.linalg.norm(a):.1e} of the gradient's norm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
