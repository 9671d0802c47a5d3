"""Chapter 2 experiments comparing the original CRH (Section 2.3) with the new one (Section 2.4):
``table-2.2`` (random missions, Section 2.9.1), ``figure-2.14`` (the symmetric three-target
case, Sections 2.3.3 and 2.8) and ``figure-2.16`` (a 25-target random case, Section 2.9).

Missions are drawn from fixed seeds (:func:`random_mission`), so every number is reproducible.
Registered in the registry of :mod:`analysis.experiments`, which imports this module at its end.
"""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.experiments import ExperimentOutput, register
from analysis.report import markdown_table, write_frame_csv

SIDE = 300.0
"""Side of the square mission space of Sections 2.9 and 2.9.1; the base is at its centre."""
TABLE_2_2_MISSIONS = 200
"""Missions of the statistical part of ``table-2.2`` (the thesis has 10; the first 10 of
these are the 10 of the table). A mission costs about 1.2 s for both controllers, so 200
take about 2 minutes on 2 idle cores (9 minutes measured on a loaded shared machine);
lower it here for a faster ``edmas reproduce``."""
TABLE_2_2_QUICK = (2, 8)
"""``quick`` mode of ``table-2.2``: 2 missions of 8 targets."""
THESIS_TABLE_2_2 = (  # original reward, original time, three-step reward, three-step time
    (33.92, 412, 45.24, 536), (41.48, 439, 30.12, 426), (17.03, 476, 41.19, 483),
    (14.08, 389, 37.24, 457), (21.5, 444, 47.25, 537), (44.61, 389, 47.91, 471),
    (23.93, 528, 19.61, 462), (16.39, 415, 24.46, 489), (30.92, 478, 19.8, 429),
    (18.8, 458, 19.4, 476))
THESIS_AVERAGE_2_2 = (26.26, 443, 33.22, 479)
"""The Average row printed under Table 2.2 (its rows' mean mission time of the three-step CRH
is 476.6, not 479)."""
THESIS_GAIN = {"reward": 26.0, "time": 8.0}
"""Section 2.9.1: the three-step CRH's average reward is 26% higher, its mission time 8%."""
REVERSAL_ANGLE = math.pi / 2
"""A heading reversal turns by more than this (90 degrees), see :func:`heading_reversals`."""


def random_mission(key: tuple[int, ...], targets: int, reward: tuple[float, float],
                   deadline: tuple[float, float], agents: int = 2,
                   horizon: float | None = None, name: str = "") -> Any:
    """A mission of Section 2.9: ``targets`` targets uniform in [0, SIDE]^2 (x, y, then lambda
    ~ U(reward), then D ~ U(deadline) drawn from ``numpy.random.default_rng(key)``), alpha = 1,
    point targets, ``agents`` agents of speed 1 starting at the central base."""
    from models.mrcp_spec import MrcpMissionSpec, RewardAgentSpec, RewardTargetSpec

    rng = np.random.default_rng(list(key))
    xy = rng.uniform(0.0, SIDE, (targets, 2))
    lam = rng.uniform(*reward, targets)
    D = rng.uniform(*deadline, targets)
    base = (SIDE / 2, SIDE / 2)
    return MrcpMissionSpec(
        space=((0.0, SIDE), (0.0, SIDE)), base=base,
        targets=tuple(RewardTargetSpec((float(x), float(y)), float(l), float(d))
                      for (x, y), l, d in zip(xy, lam, D)),
        agents=tuple(RewardAgentSpec(base) for _ in range(agents)), horizon=horizon, name=name)


def table_2_2_mission(k: int, targets: int = 20) -> Any:
    """Mission k (1-based) of Table 2.2: seed key (22, k), lambda ~ U(2, 12), D = 300. The
    horizon 10 D = 3000 is only a safety net (no run reaches it; the pages report if one does)."""
    return random_mission((22, k), targets, (2.0, 12.0), (300.0, 300.0), horizon=3000.0,
                          name=f"table-2.2 mission {k}")


def policies_2_2() -> dict[str, Any]:
    """The two controllers of Table 2.2: the original CRH, and the new three-step CRH with
    gamma = 0 and Delta = 0."""
    from policies.crh import Crh
    from policies.crh_original import CrhOriginal

    return {"original": CrhOriginal(delta=0.0), "crh3": Crh(lookahead=3, gamma=0.0, delta=0.0)}


def table_2_2_replication(seed: int) -> dict[str, float]:
    """One row of Table 2.2: ``seed`` encodes (mission k, targets) as k * 1000 + targets."""
    from models.mrcp import run_mrcp

    mission = table_2_2_mission(seed // 1000, seed % 1000)
    row: dict[str, float] = {}
    for key, policy in policies_2_2().items():
        s = run_mrcp(mission, policy).summary
        row[f"{key}_reward"] = s["total_reward"]
        row[f"{key}_time"] = s["mission_time"]
        row[f"{key}_complete"] = float(s["complete"])
    return row


def mean_interval(x: np.ndarray) -> tuple[float, float, float]:
    """Mean and 95% Student-t confidence interval of the mean of the sample x."""
    from scipy import stats

    n = len(x)
    mean = float(np.mean(x))
    if n < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, n - 1) * np.std(x, ddof=1) / math.sqrt(n))
    return mean, mean - half, mean + half


def table_2_2_statistics(runs: pd.DataFrame) -> pd.DataFrame:
    """Means and 95% t-intervals of each policy's reward and time and of the paired
    differences (three-step minus original)."""
    rows = []
    for quantity in ("reward", "time"):
        a, b = runs[f"original_{quantity}"].to_numpy(), runs[f"crh3_{quantity}"].to_numpy()
        for label, x in ((f"original_{quantity}", a), (f"crh3_{quantity}", b),
                         (f"difference_{quantity}", b - a)):
            mean, low, high = mean_interval(x)
            rows.append({"quantity": label, "missions": len(x), "mean": mean, "ci95_low": low,
                         "ci95_high": high})
    return pd.DataFrame(rows)


@register("table-2.2", "Original vs three-step new CRH on random 20-target, 2-agent missions "
          "(thesis Table 2.2, Section 2.9.1)")
def table_2_2(out_dir: Path, quick: bool) -> ExperimentOutput:
    """Thesis Table 2.2 (10 missions) and the same comparison over ``TABLE_2_2_MISSIONS``.
    ``quick``: :data:`TABLE_2_2_QUICK`."""
    from analysis.plots_mrcp import plot_mrcp_trajectories
    from analysis.runner import run_replications
    from models.mrcp import run_mrcp

    count, targets = TABLE_2_2_QUICK if quick else (TABLE_2_2_MISSIONS, 20)
    metrics = [f"{p}_{q}" for p in ("original", "crh3") for q in ("reward", "time", "complete")]
    runs = run_replications(table_2_2_replication, [k * 1000 + targets for k in range(1, count + 1)],
                            out_dir / "table-2.2-runs.csv", metrics,
                            jobs=1 if quick else min(2, os.cpu_count() or 1),
                            config={"experiment": "table-2.2", "targets": targets},
                            progress=None)
    failed = runs[runs["error"].astype(str).str.len() > 0]
    if len(failed):
        raise RuntimeError(f"table-2.2: {len(failed)} missions failed, e.g. {failed['error'].iloc[0]}")
    runs.insert(0, "mission", runs["replication"] + 1)
    table = runs.loc[runs["mission"] <= 10, ["mission", "original_reward", "original_time",
                                             "crh3_reward", "crh3_time"]].reset_index(drop=True)
    thesis = np.array(THESIS_TABLE_2_2, float)[: len(table)]
    for c, name in enumerate(("original_reward", "original_time", "crh3_reward", "crh3_time")):
        table[f"thesis_{name}"] = thesis[:, c]
    stats = table_2_2_statistics(runs)
    write_frame_csv(stats, out_dir / "table-2.2-200.csv")
    figure = "table-2.2-mission1.png"
    first = table_2_2_mission(1, targets)
    results = [(run_mrcp(first, p), f"mission 1, {key}") for key, p in policies_2_2().items()]
    plot_mrcp_trajectories(results, out_dir / figure, columns=2)
    incomplete = int(len(runs) * 2 - runs["original_complete"].sum() - runs["crh3_complete"].sum())
    ten = table.mean(numeric_only=True)
    gain = {q: 100.0 * (runs[f"crh3_{q}"].mean() / runs[f"original_{q}"].mean() - 1.0)
            for q in ("reward", "time")}
    gain10 = {q: 100.0 * (ten[f"crh3_{q}"] / ten[f"original_{q}"] - 1.0) for q in ("reward", "time")}
    diff = stats.set_index("quantity").loc["difference_reward"]
    avg = THESIS_AVERAGE_2_2
    body = f"""\
{len(table)} random missions (thesis Section 2.9.1): {targets} targets uniform in a
{SIDE:.0f} x {SIDE:.0f} space, lambda ~ U(2, 12), D = 300, alpha = 1 (linear to zero at D,
nothing after), point targets, 2 agents of speed 1 starting at the central base, which they
return to when every target is collected (the mission time is then). Mission k is drawn from
`numpy.random.default_rng([22, k])` (`table_2_2_mission`). Controllers: the original CRH of
Section 2.3 (`crh-original`, Delta = 0, see `docs/crh-original.md`) and the
new CRH with three-step look-ahead (`crh --lookahead 3`, gamma = 0, Delta = 0). Columns
`thesis_*` are the thesis's Table 2.2 for reference: its missions are not ours (their seeds and
positions are not given), so only the averages can be compared.

Averages over these {len(table)} missions: original reward **{ten['original_reward']:.2f}**
(thesis {avg[0]:.2f} over its 10), three-step **{ten['crh3_reward']:.2f}** (thesis
{avg[2]:.2f}): **{gain10['reward']:+.1f}%** (thesis +{THESIS_GAIN['reward']:.0f}%);
mission time {ten['original_time']:.0f} vs {ten['crh3_time']:.0f}: {gain10['time']:+.1f}%
(thesis {avg[1]:.0f} vs {avg[3]:.0f}, +{THESIS_GAIN['time']:.0f}%; the thesis's printed averages, though
its rows' mean three-step time is {np.mean(THESIS_TABLE_2_2, axis=0)[3]:.1f}).

{markdown_table(table)}

## Over {len(runs)} missions (`table-2.2-200.csv`)

Missions 1..{len(runs)} of the same generator (the first {len(table)} are the table above);
every row is in `table-2.2-runs.csv`. Means with 95% Student-t confidence intervals, and of the paired
difference (three-step minus original, mission by mission):

{markdown_table(stats)}

Mean reward of the three-step CRH vs the original: **{gain['reward']:+.1f}%** (paired
difference {diff['mean']:.2f}, 95% CI [{diff['ci95_low']:.2f}, {diff['ci95_high']:.2f}]);
mission time {gain['time']:+.1f}%. Runs that hit the safety horizon T = 3000 (incomplete):
{incomplete}.

**How ours differ from the thesis.** Our mean rewards over {len(runs)} missions,
{runs['original_reward'].mean():.2f} (original) and {runs['crh3_reward'].mean():.2f}
(three-step), compare with the thesis's 10-mission averages {avg[0]:.2f} and
{avg[2]:.2f}; our mean mission times, {runs['original_time'].mean():.0f} and
{runs['crh3_time'].mean():.0f}, with its {avg[1]:.0f} and
{avg[3]:.0f}. At speed 1 the mission time is the length of the longer of the
two agents' closed paths; a closed tour through 10 uniform targets of a 300 x 300 square is
about 0.7124 sqrt(10 x 300^2) = 676 long (the Beardwood-Halton-Hammersley estimate), so two
agents sharing 20 targets cannot finish in about 450 at speed 1. We have no explanation that
fits both gaps: faster agents would finish sooner but would also collect earlier and earn
more, yet the thesis's rewards are the lower ones; the thesis states neither the speed nor
how it measures the mission time. After t = D = 300 every target is
worth nothing and both controllers' objectives are flat: the new CRH then keeps the first of
its tied controls and the original heads each agent to its nearest free target (its tie
rule), so the times measure these tie rules as much as the controllers. The rewards, earned
before t = 300, are the meaningful comparison.

![{figure}]({figure})
"""
    return ExperimentOutput(table=table, markdown=body, figures=[figure])


def heading_reversals(result: Any, angle: float = REVERSAL_ANGLE) -> list[int]:
    """Per agent, the decisions at which its heading turns by more than ``angle`` from the
    previous leg's while it collects nothing there: the agent changes its mind about where it
    is going. Counted at the breakpoints of its path between two legs of positive length (a
    turn after a collection, toward the next target, is not a reversal)."""
    system = result.system
    counts = []
    for j, path in enumerate(result.paths):
        legs = np.diff(path[:, 1:], axis=0)
        length = np.hypot(legs[:, 0], legs[:, 1])
        moving = np.flatnonzero(length > 1e-9 * system.scale)
        mine = system.collected_at[: system.n][system.collector[: system.n] == j]
        count = 0
        for a, b in itertools.pairwise(moving):
            t = path[b, 0]
            cos = float(legs[a] @ legs[b]) / (length[a] * length[b])
            collected = bool(np.any(np.abs(mine - t) <= 1e-9 * max(1.0, t)))
            if cos < math.cos(angle) and not collected:
                count += 1
        counts.append(count)
    return counts


def symmetric_mission() -> Any:
    """Figure 2.14's case (Section 2.3.3): three targets of equal reward (lambda = 10,
    D = 1000, so the discount stays linear) at the vertices of an equilateral triangle of
    circumradius 30 around the centre of a 100 x 100 space (the first at the top), and one
    agent of speed 1 starting at the centre (the base); horizon T = 200."""
    from models.mrcp_spec import MrcpMissionSpec, RewardAgentSpec, RewardTargetSpec

    angles = [math.pi / 2 + 2 * math.pi * k / 3 for k in range(3)]
    targets = tuple(RewardTargetSpec((50.0 + 30.0 * math.cos(a), 50.0 + 30.0 * math.sin(a)),
                                     10.0, 1000.0) for a in angles)
    return MrcpMissionSpec(space=((0.0, 100.0), (0.0, 100.0)), base=(50.0, 50.0),
                           targets=targets, agents=(RewardAgentSpec((50.0, 50.0)),),
                           horizon=200.0, name="figure-2.14")


def compare(mission: Any, policies: dict[str, Any]) -> tuple[pd.DataFrame, list[tuple[Any, str]]]:
    """Run ``mission`` under each policy: a table row per policy (reward, collected, mission
    time, decisions, heading reversals) and the runs with plot titles."""
    from models.mrcp import run_mrcp

    rows, runs = [], []
    for label, policy in policies.items():
        result = run_mrcp(mission, policy)
        s = result.summary
        rows.append({"policy": label, "total_reward": s["total_reward"],
                     "collected": s["collected"], "targets": s["targets"],
                     "mission_time": s["mission_time"], "decisions": s["replans"],
                     "reversals": sum(heading_reversals(result)), "complete": s["complete"]})
        runs.append((result, f"{label}: {s['collected']} collected"))
    return pd.DataFrame(rows), runs


@register("figure-2.14", "The original CRH oscillates on a symmetric three-target mission, the "
          "new one collects all three (thesis Figure 2.14, Sections 2.3.3, 2.8)")
def figure_2_14(out_dir: Path, quick: bool) -> ExperimentOutput:
    """Thesis Figure 2.14 (already quick: ``quick`` is ignored)."""
    from analysis.plots_mrcp import plot_mrcp_trajectories
    from policies.crh import Crh
    from policies.crh_original import CrhOriginal

    mission = symmetric_mission()
    table, runs = compare(mission, {"original CRH": CrhOriginal(), "new CRH (1-step)": Crh()})
    figure = "figure-2.14.png"
    plot_mrcp_trajectories(runs, out_dir / figure, columns=2)
    orig, new = table.iloc[0], table.iloc[1]
    body = f"""\
One agent (speed 1) starts at the centre of three targets of equal reward (lambda = 10,
D = 1000, linear discount) at the vertices of an equilateral triangle of circumradius 30
(`symmetric_mission`); horizon T = 200. The thesis gives no coordinates; this is the
symmetric case its text describes (Section 2.3.3: "the agent goes toward target 3 but is
attracted to the center of gravity of the three targets").

With a linear discount the original CRH's expected reward (lower-bound collection times
(2.13)) is a constant minus (lambda / D) times the sum of the distances from the agent's
projected position to the targets, whose minimum is the centre (the Fermat point), not a
target. From the centre the agent heads toward a target for H_k / 2, then the centre is
the best point of its next circle and it turns back, and so on: **{orig['reversals']}
heading reversals** (turns of more than 90 degrees without a collection) in
{orig['decisions']} decisions, **{orig['collected']} of 3 targets** collected by T. The new
CRH (one-step look-ahead) heads to a target, then the next: {new['reversals']} reversals,
{new['collected']} of 3 collected by t = {new['mission_time']:.1f} (back at the base),
reward {new['total_reward']:.2f}. The thesis's figure shows the same contrast (it gives no
numbers).

{markdown_table(table)}

![{figure}]({figure})
"""
    return ExperimentOutput(table=table, markdown=body, figures=[figure])


def figure_2_16_mission(targets: int = 25) -> Any:
    """Figure 2.16's case (Section 2.9): ``targets`` targets, lambda ~ U(10, 20), D ~ U(300,
    600), 2 agents at the central base of the 300 x 300 space; seed key (216,)."""
    return random_mission((216,), targets, (10.0, 20.0), (300.0, 600.0), name="figure-2.16")


@register("figure-2.16", "Original vs 3- and 5-step new CRH on a 25-target, 2-agent random "
          "mission (thesis Figure 2.16, Section 2.9)")
def figure_2_16(out_dir: Path, quick: bool) -> ExperimentOutput:
    """Thesis Figure 2.16. ``quick``: 10 targets."""
    from analysis.plots_mrcp import plot_mrcp_trajectories
    from policies.crh import Crh
    from policies.crh_original import CrhOriginal

    mission = figure_2_16_mission(10 if quick else 25)
    table, runs = compare(mission, {"original CRH": CrhOriginal(),
                                    "new CRH 3-step": Crh(lookahead=3),
                                    "new CRH 5-step": Crh(lookahead=5)})
    figure = "figure-2.16.png"
    plot_mrcp_trajectories(runs, out_dir / figure, columns=3)
    rewards = ", ".join(f"{p} {r:.2f}" for p, r in zip(table["policy"], table["total_reward"]))
    top = table.loc[table["total_reward"] >= table["total_reward"].max() - 1e-9, "policy"]
    orig = table.iloc[0]
    body = f"""\
{mission.M} targets uniform in the {SIDE:.0f} x {SIDE:.0f} space, lambda ~ U(10, 20), D ~
U(300, 600), alpha = 1, 2 agents of speed 1 at the central base (`figure_2_16_mission`,
`numpy.random.default_rng([216])`); gamma = 0, Delta = 0. The thesis's mission is not given,
so ours is another draw of the same distribution, and the thesis reports no numbers for this
figure, only that the original CRH "under-performs ... by a large margin" and that the
five-step controller collects the most. Rewards here: {rewards}; the best:
**{" and ".join(top)}**. The original CRH makes {orig['reversals']} heading reversals (turns of more than 90 degrees without a
collection) in {orig['decisions']} decisions.

{markdown_table(table)}

![{figure}]({figure})
"""
    return ExperimentOutput(table=table, markdown=body, figures=[figure])
