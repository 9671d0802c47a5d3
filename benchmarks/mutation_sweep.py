"""Every mutation, not a sample: each scalar of an example mission replaced, one at a time, by
each of ``tests/test_robustness.py``'s REPLACEMENTS and scaled by each of its SCALES. Each
mutant must be rejected with a MissionError or run (MRCP: the 2-step CRH; otherwise the event
engine) with no RuntimeWarning (overflow, invalid value) and no exception. The property test
samples 150 of these per run; this sweep runs them all, so a rare mutation is not left to a
lucky seed. Runs longer than ``--timeout`` seconds are listed as timeouts (the property test
skips the missions it knows to be long: a horizon scaled 1e6, thousands of random targets).

    python benchmarks/mutation_sweep.py [--timeout 60] [mrcp-random case-i ...]   (minutes each)
"""

from __future__ import annotations

import argparse
import copy
import signal
import sys
import tomllib
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from models.mission import MissionError, mission_from_dict  # noqa: E402
from models.mrcp import run_mrcp  # noqa: E402
from models.simulate import simulate  # noqa: E402
from policies.crh import Crh  # noqa: E402
from test_robustness import CASES, EXAMPLES, REPLACEMENTS, SCALES, _parent, _scalars  # noqa: E402


class Timeout(Exception):
    """A mutant ran longer than ``--timeout``."""


def mutants(data: dict):
    """(path, value, mutated data) for every scalar of ``data`` and every replacement or scale."""
    for path in sorted(_scalars(data), key=repr):
        value = _parent(data, path)[path[-1]]
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        for new in list(REPLACEMENTS) + ([value * s for s in SCALES] if numeric else []):
            mutant = copy.deepcopy(data)
            _parent(mutant, path)[path[-1]] = copy.deepcopy(new)
            yield path, new, mutant


def outcome(data: dict, timeout: int) -> str:
    """"rejected", "ran", "timeout", or the failure as ``Type: message``."""
    def too_long(signum, frame):
        raise Timeout

    signal.signal(signal.SIGALRM, too_long)
    signal.alarm(timeout)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            try:
                mission = mission_from_dict(data)
            except MissionError:
                return "rejected"
            if mission.kind == "mrcp":
                run_mrcp(mission, Crh(lookahead=2))
            else:
                simulate(mission, seed=0, plot_samples=0)
        return "ran"
    except Timeout:
        return "timeout"
    except Exception as exc:  # the finding: any failure of a mutant that was not rejected
        return f"{type(exc).__name__}: {str(exc)[:150]}"
    finally:
        signal.alarm(0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=list(CASES), choices=CASES, metavar="CASE")
    parser.add_argument("--timeout", type=int, default=60, help="seconds per mutant (default 60)")
    args = parser.parse_args(argv)
    failed = 0
    for case in args.cases:
        counts: dict[str, int] = {}
        base = tomllib.loads((EXAMPLES / f"{case}.toml").read_text())
        for path, new, mutant in mutants(base):
            result = outcome(mutant, args.timeout)
            kind = result if result in ("rejected", "ran", "timeout") else "failed"
            counts[kind] = counts.get(kind, 0) + 1
            if kind in ("failed", "timeout"):
                print(f"  {case} {'.'.join(map(str, path))} = {new!r}: {result}", flush=True)
        failed += counts.get("failed", 0)
        print(f"{case}: {sum(counts.values())} mutants: " + ", ".join(
            f"{counts.get(k, 0)} {k}" for k in ("rejected", "ran", "timeout", "failed")), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
