"""How much of the IPA cost each part of the forward estimator carries, on the mission of
bench_ipa.py: the gradient run against a plain run, in full, then with dJ3 switched off, then
also the dJ1, dJ2, dJ4 integrals, leaving the state derivatives X', Z', Y' (ds/dTheta at the
nodes, the running integrals, tau' at events), in full but with ds/dTheta only for the agents
whose flows need it, and with ds/dTheta zero everywhere (what not forming it could save: the
reason for the adjoint sweep). The parts are switched off by replacing their methods for the
measurement only (the gradient is then wrong); round robin in one run, CPU time, the median of
each repeat's ratios.

    python benchmarks/ipa_floor.py [--repeats 7]
"""

from __future__ import annotations

import os

# one BLAS thread: otherwise the CPU clock counts its threads spinning after a large product
# in whichever run comes next (and on 2 shared cores they slow the wall clock too)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_ipa import curve_mission  # noqa: E402
from models.simulate import simulate  # noqa: E402
from policies.ipa import IPAEstimator, simulate_with_gradient  # noqa: E402

_PATHS = IPAEstimator._paths


def _paths_for_flows(self, seg, idle, t3):
    """IPAEstimator._paths with ds/dTheta only for the agents some flow of the mode needs
    (collecting or delivering) and zeros for the others, which only dJ3 and dJ4 use: a bound
    on what contracting dJ3, dJ4 without forming ds/dTheta could save. (A mode whose dJ3 mesh
    is graded deeper, rare, keeps the full method.)"""
    if idle and t3 is not seg.nodes:
        return _PATHS(self, seg, idle, t3)
    mode = seg.mode
    flows = set(mode.connected[mode.connected >= 0].tolist()) | set(np.flatnonzero(mode.at_base).tolist())
    zeros = np.zeros((seg.nodes.size, 2, self.P))
    S = list(seg.S)
    D = [None if self.slices[j] is None else self.ds(j, seg.nodes) if j in flows else zeros
         for j in range(self.system.N)]
    S3, D3 = [None] * self.system.N, [None] * self.system.N
    for j in idle:
        S3[j], D3[j] = S[j], D[j]
    return S, D, S3, D3


CUTS = (
    ("full estimator", {}),
    ("without dJ3", {"_idle": lambda self, seg: []}),
    ("without dJ3 and the dJ1, dJ2, dJ4 integrals",
     {"_idle": lambda self, seg: [], "_integrals": lambda self, *args: np.zeros((4, self.P))}),
    ("ds/dTheta only for the agents a flow needs", {"_paths": _paths_for_flows}),
    ("ds/dTheta zero everywhere (nodes, refined points, events)",
     {"ds": lambda self, j, ts: np.zeros((np.size(ts), 2, self.P))}),
)


def timed(replaced: dict, mission) -> float:
    """CPU time of one gradient run with the methods in ``replaced`` swapped in."""
    saved = {name: getattr(IPAEstimator, name) for name in replaced}
    for name, method in replaced.items():
        setattr(IPAEstimator, name, method)
    try:
        t0 = time.process_time()
        simulate_with_gradient(mission, sweep="forward")
        return time.process_time() - t0
    finally:
        for name, method in saved.items():
            setattr(IPAEstimator, name, method)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    mission = curve_mission()
    simulate_with_gradient(mission, sweep="forward")  # warm up
    plain, runs = [], {label: [] for label, _ in CUTS}
    for _ in range(args.repeats):  # round robin, so that the machine's load hits all alike
        t0 = time.process_time()
        simulate(mission, plot_samples=0)
        plain.append(time.process_time() - t0)
        for label, replaced in CUTS:
            runs[label].append(timed(replaced, mission))
    print(f"{'plain simulation':60s} {statistics.median(plain):.4f} s  "
          "(CPU time, medians; ratios: of each repeat's runs)")
    for label, times in runs.items():
        ratio = statistics.median(g / p for g, p in zip(times, plain))
        print(f"{label:60s} {statistics.median(times):.4f} s  ({ratio:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
