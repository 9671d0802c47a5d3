"""Which reading of the thesis's controller reproduces its Table 2.1 numbers, side by side in one
run: for each variant of the new CRH, the 2- and 3-step full-information tours and the
limited-range agent's best of 2 and 3 steps (Section 2.7: 20% of the bounding box's larger
side), in unrounded Euclidean length cut to an integer (the thesis's numbers appear to be so),
and which of the thesis's 33 numbers they are within 1 of.

The variants: when a newly sensed target triggers a decision (``sensed`` "replan", the
default) or waits for the next one due ("wait"); h_k to the first multiple-immediate-target
event (``action_horizon`` "mit", (2.24), the default) or H_k itself ("planning"); and, for the
limited-range agent, a sensor read at the decisions only (a target counts once it is within
range at a decision time; sensing triggers a decision only when none is due).

    python benchmarks/table_2_1_matches.py [--instances att48 eil51 ...]
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.experiments_mrcp import (SENSING_FRACTION, TABLE_2_1_INSTANCES,  # noqa: E402
                                       THESIS_TABLE_2_1, thesis_length, tsplib_dir)
from models.mrcp import MrcpView  # noqa: E402
from models.tsplib import read_tsp  # noqa: E402
from policies.crh import ACTION_HORIZONS, SENSED_MODES, Crh, Planner  # noqa: E402
from policies.crh_terms import distances  # noqa: E402


class SeenPlanner(Planner):
    """Plans over the open targets its controller has seen at a decision."""

    seen = np.zeros(0, bool)

    def load(self, view: MrcpView) -> None:
        super().load(view)
        self.open = self.open[self.seen[self.open]]
        self._zeta_key = None
        self._set_zeta()


class DecisionSensingCrh(Crh):
    """The new CRH whose sensor is read at its decisions only: ``sensed = "wait"`` (sensing
    triggers a decision only when none is due) planning over the targets within range at some
    decision."""

    def __init__(self, **params: object) -> None:
        super().__init__(**params, sensed="wait")
        self.planner = SeenPlanner(self.params)

    def decide(self, view: MrcpView):
        Y = view.targets()["position"]
        work = view.working()
        near = (distances(view.positions()[work], Y) <= view.sensing[work][:, None]).any(axis=0)
        seen = np.zeros(len(Y), bool)
        seen[:self.planner.seen.size] = self.planner.seen
        self.planner.seen = seen | near
        return super().decide(view)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", nargs="*", default=list(TABLE_2_1_INSTANCES))
    args = parser.parse_args(argv)
    variants = [(f"sensed={s}, action_horizon={a}", Crh, {"sensed": s, "action_horizon": a})
                for s, a in itertools.product(SENSED_MODES, ACTION_HORIZONS)]
    variants.append(("sensor read at decisions", DecisionSensingCrh, {}))
    columns = ("2-step", "3-step", "limited")
    for label, policy, params in variants:
        hits: dict[str, list[str]] = {c: [] for c in columns}
        alone: list[str] = []
        print(f"{label}:")
        for name in args.instances:
            instance = read_tsp(tsplib_dir() / f"{name}.tsp")
            side = float(np.ptp(instance.coords, axis=0).max())
            thesis = dict(zip(columns, THESIS_TABLE_2_1[name][1:4]))
            full = [thesis_length(instance, k, None, policy, **params) for k in (2, 3)]
            limited = [thesis_length(instance, k, SENSING_FRACTION * side, policy, **params) for k in (2, 3)]
            ours = dict(zip(columns, (*full, min(limited) if min(limited) >= 0 else -1)))
            line = f"  {name:9}"
            for c in columns:
                hit = ours[c] >= 0 and abs(ours[c] - thesis[c]) <= 1
                if hit:
                    hits[c].append(name)
                line += f"  {c} {ours[c]:7} ({thesis[c]:7}){' =' if hit else '  '}"
            if any(abs(n - thesis["limited"]) <= 1 for n in limited):
                alone.append(name)
            print(line + f"  limited 2-, 3-step {limited[0]}, {limited[1]}", flush=True)
        total = sum(len(v) for v in hits.values())
        print(f"  within 1 of the thesis: {total} of {3 * len(args.instances)}; "
              + "; ".join(f"{c}: {', '.join(v) or 'none'}" for c, v in hits.items())
              + f" (limited, the 2- or the 3-step tour alone: {', '.join(alone) or 'none'})",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
