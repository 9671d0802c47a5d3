"""Chapter 2 experiments on the new CRH's parameters: ``figure-2.13`` (look-ahead depth against
the exact optimum, Section 2.4.6), ``table-2.3`` (the sparsity weight gamma of (2.17) on uniform
and clustered missions, Section 2.10) and ``event-vs-time-crh`` (re-solving at events, Section
2.4.3, against re-solving on a clock).

Registered in the registry of :mod:`analysis.experiments`, which imports this module at its end.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.experiments import ExperimentOutput, register
from analysis.report import markdown_table, write_frame_csv

SIDE = 300.0
"""The mission space is SIDE x SIDE (Sections 2.9.1 and 2.10); the base is at its centre."""

FIGURE_2_13_TARGETS, FIGURE_2_13_REWARD, FIGURE_2_13_DEADLINE = 10, 10.0, 5000.0
"""Ten equal targets (lambda = 10); D = 5000 exceeds any 10-leg path in the space (10 * 300
sqrt 2), so the rewards stay linear and the reward is 100 - (sum of collection times) / 500."""
FIGURE_2_13_DEPTHS = (1, 2, 3, 4, 5, 6)
FIGURE_2_13_INSTANCES = 10
THESIS_FIGURE_2_13 = {1: 92.6683, 2: 92.6683, 3: 92.5253, 5: 92.6031, 6: 92.7436}
"""Figure 2.13's rewards by look-ahead depth on the thesis's own instance (positions not
published); 6 steps found its exhaustive optimum, 92.7436."""
THESIS_FIGURE_2_13_OPTIMUM = 92.7436

TABLE_2_3_TARGETS, TABLE_2_3_AGENTS, TABLE_2_3_MISSIONS = 20, 2, 8
TABLE_2_3_REWARD, TABLE_2_3_DEADLINE = (2.0, 12.0), 300.0
"""Section 2.10 uses "rewards and deadlines the same as the previous case" (Section 2.9.1):
lambda ~ U(2, 12), D = 300, two agents starting at the base."""
TABLE_2_3_GAMMAS = (0.0, 0.3)
TABLE_2_3_LOOKAHEAD = 3
"""The thesis does not give the look-ahead of Table 2.3; its neighbour Table 2.2 uses 3 steps."""
CLUSTERS, CLUSTER_SPREAD = 9, 12.0
"""Clustered layout: 9 centres uniform in [40, 260]^2, target i in cluster i mod 9 at a normal
offset of standard deviation 12 per axis (clipped to the space); the thesis gives no geometry."""
THESIS_TABLE_2_3 = [  # total reward and mission time at gamma = 0, then at gamma = 0.3
    (40.62, 552, 61.9, 413), (64.89, 447, 64.64, 420), (35.24, 471, 63.8, 461),
    (63.78, 465, 64.64, 478), (25.42, 493, 26.5, 449), (22.0, 454, 22.0, 454),
    (44.1, 458, 46.84, 449), (34.26, 466, 61.21, 472),
]

EVENT_VS_TIME_PERIODS = (1.0, 5.0, 20.0)
EVENT_VS_TIME_MISSIONS = 4
EVENT_VS_TIME_LOOKAHEAD = 1


def random_targets(rng: np.random.Generator, m: int, layout: str, clusters: int = CLUSTERS,
                   spread: float = CLUSTER_SPREAD) -> np.ndarray:
    """m target positions in the SIDE x SIDE space, ``uniform`` or in ``clusters`` clusters
    of normal offsets of standard deviation ``spread`` (``clustered``)."""
    if layout == "uniform":
        return rng.uniform(0.0, SIDE, (m, 2))
    centres = rng.uniform(40.0, SIDE - 40.0, (clusters, 2))
    offsets = rng.normal(0.0, spread, (m, 2))
    return np.clip(centres[np.arange(m) % clusters] + offsets, 0.0, SIDE)


def reward_mission(Y: np.ndarray, rewards: np.ndarray, deadline: float, agents: int,
                   name: str) -> Any:
    """The MRCP mission of the given targets (alpha = 1, beta = 0, point targets) with
    ``agents`` unit-speed agents starting at the base, the centre of the space."""
    from models.mrcp_spec import MrcpMissionSpec, RewardAgentSpec, RewardTargetSpec

    centre = (SIDE / 2.0, SIDE / 2.0)
    targets = tuple(RewardTargetSpec((float(a), float(b)), float(r), deadline)
                    for (a, b), r in zip(Y, rewards))
    return MrcpMissionSpec(space=((0.0, SIDE), (0.0, SIDE)), base=centre, targets=targets,
                           agents=tuple(RewardAgentSpec(centre) for _ in range(agents)),
                           name=name)


def run_crh(mission: Any, **params: Any) -> tuple[Any, float]:
    """One run of the new CRH with ``params``; returns the run and its wall time."""
    from models.mrcp import run_mrcp
    from policies.crh import Crh

    started = time.perf_counter()
    run = run_mrcp(mission, Crh(**params))
    return run, time.perf_counter() - started


def last_reward_time(run: Any) -> float:
    """The time of the last collection worth more than 0 (after D = 300 with alpha = 1 a target
    is worth nothing, yet the agents still collect it before going home)."""
    system = run.system
    times = [system.collected_at[i] for i in range(system.n)
             if system.collector[i] >= 0 and system.value(i, system.collected_at[i]) > 0.0]
    return float(max(times, default=0.0))


# ------------------------------------------------------------------------------ figure-2.13


@register("figure-2.13", "Look-ahead depth of the new CRH against the exact optimum, 10 equal "
          "targets, one agent (thesis Figure 2.13, Section 2.4.6)")
def figure_2_13(out_dir: Path, quick: bool) -> ExperimentOutput:
    """Thesis Figure 2.13. ``quick``: one instance, depths 1-3."""
    from analysis.plots_mrcp import plot_lookahead
    from policies.mrcp_optimum import optimal_order

    instances = 1 if quick else FIGURE_2_13_INSTANCES
    depths = FIGURE_2_13_DEPTHS[:3] if quick else FIGURE_2_13_DEPTHS
    rows = []
    for k in range(instances):
        rng = np.random.default_rng(213 + k)
        Y = random_targets(rng, FIGURE_2_13_TARGETS, "uniform")
        lam = np.full(len(Y), FIGURE_2_13_REWARD)
        mission = reward_mission(Y, lam, FIGURE_2_13_DEADLINE, 1, f"instance {k + 1}")
        started = time.perf_counter()
        best = optimal_order(np.array(mission.base), Y, lam, FIGURE_2_13_DEADLINE)
        optimum_wall = time.perf_counter() - started
        # ours, beyond the thesis: the visit tree over every target, as deep as the targets
        visits, visits_wall = run_crh(mission, lookahead=len(Y), tree="visits", headings="all")
        for depth in depths:
            run, wall = run_crh(mission, lookahead=depth)
            s = run.summary
            reward = s["total_reward"]
            rows.append({
                "instance": k + 1, "seed": 213 + k, "lookahead": depth, "reward": reward,
                "optimal": best.reward, "gap_pct": 100.0 * (best.reward - reward) / best.reward,
                "is_optimal": bool(reward >= best.reward * (1.0 - 1e-9)),
                "mission_time": s["mission_time"], "decisions": s["replans"],
                "tour": "-".join(str(i + 1) for i in s["tours"][0]),
                "optimal_tour": "-".join(str(i + 1) for i in best.order),
                "wall_time_s": wall, "optimum_wall_time_s": optimum_wall,
                "optimum_labels": best.labels,
                "visit_tree_reward": visits.summary["total_reward"],
                "visit_tree_wall_time_s": visits_wall,
            })
    table = pd.DataFrame(rows)
    figure = "figure-2.13-lookahead.png"
    plot_lookahead(table, out_dir / figure)
    above = int((table["reward"] > table["optimal"] * (1.0 + 1e-9)).sum())
    gaps = table.groupby("lookahead")["gap_pct"].agg(["mean", "max"])
    hits = table.groupby("lookahead")["is_optimal"].sum()
    steps = table.pivot(index="instance", columns="lookahead", values="reward")
    drops = int((steps.diff(axis=1) < -1e-9).to_numpy().sum())
    per_instance = table.groupby("instance").first()
    visit_hits = int((per_instance["visit_tree_reward"]
                      >= per_instance["optimal"] * (1.0 - 1e-9)).sum())
    summary = pd.DataFrame({"lookahead": gaps.index, "mean_gap_pct": gaps["mean"].to_numpy(),
                            "max_gap_pct": gaps["max"].to_numpy(),
                            "instances_optimal": hits.to_numpy()})
    # the thesis's one (unpublished) instance, per depth: shapes compare, rows do not
    summary["thesis_reward"] = [THESIS_FIGURE_2_13.get(d, np.nan) for d in summary["lookahead"]]
    summary["thesis_gap_pct"] = 100.0 * (THESIS_FIGURE_2_13_OPTIMUM - summary["thesis_reward"]) / THESIS_FIGURE_2_13_OPTIMUM
    write_frame_csv(summary, out_dir / "figure-2.13-depths.csv")
    body = f"""\
{instances} random instances of {FIGURE_2_13_TARGETS} equal targets (lambda =
{FIGURE_2_13_REWARD:g}, D = {FIGURE_2_13_DEADLINE:g}, alpha = 1, so every reward stays linear)
uniform in a {SIDE:g} x {SIDE:g} space, one unit-speed agent starting at the base in the
centre; gamma = 0, event-driven. Each is solved by the new CRH with {depths[0]}- to
{depths[-1]}-step look-ahead and exactly by `policies.mrcp_optimum.optimal_order`: dynamic
programming over (visited set, last target) that keeps the Pareto set of (arrival time, reward)
labels per state, exact because every discount is non-increasing (a single earliest-arrival
label per state is not exact when rewards depend on arrival times). The thesis's instance is not
published, so its values (Figure 2.13: `thesis_reward` per depth, where it gives one, and
`thesis_gap_pct` against its optimum {THESIS_FIGURE_2_13_OPTIMUM:g}) are beside our means per depth, to
compare shapes only (also in `figure-2.13-depths.csv`).

Per depth (gap = (optimal - CRH) / optimal):

{markdown_table(summary)}

Runs above the optimum: {above} (the CRH is a feasible visiting order; equality is up to the
model's 1e-9 capture radius). Decreases of the reward when the look-ahead grows by one step:
{drops} of {steps.shape[0] * (steps.shape[1] - 1)} steps. On its instance the thesis finds
3 steps below 1 and 2 steps and reaches its optimum at 6 steps; `instances_optimal` counts our
instances at their optimum for each depth. Depth does not enumerate all orders:
the tree branches only over active targets (Lemma 2.1, see docs/mrcp.md).

Not in the thesis: `visit_tree_reward` is the CRH with our visit tree (`tree = "visits"`,
`headings = "all"`: each look-ahead level is the next collection, every open target a heading)
as deep as the targets, which holds every visit order; it is at the optimum on {visit_hits} of
{instances} instances (dotted line in the figure; docs/mrcp.md).

{markdown_table(table)}

![{figure}]({figure})
"""
    main = ["instance", "lookahead", "reward", "optimal", "gap_pct", "is_optimal", "decisions",
            "visit_tree_reward"]
    note = ("The thesis's Figure 2.13 is of its own unpublished instance, so its values are not beside "
            "these rows: they are per depth in the page's first table and `figure-2.13-depths.csv`.")
    return ExperimentOutput(table=table, markdown=body, figures=[figure], report_columns=main, notes=[note])


# ------------------------------------------------------------------------------ table-2.3


def table_2_3_missions(layout: str, count: int, clusters: int = CLUSTERS,
                       spread: float = CLUSTER_SPREAD) -> list[Any]:
    """Section 2.10's random missions of one layout (seeds 2300 + k)."""
    missions = []
    for k in range(count):
        rng = np.random.default_rng(2300 + k)
        Y = random_targets(rng, TABLE_2_3_TARGETS, layout, clusters, spread)
        lam = rng.uniform(*TABLE_2_3_REWARD, len(Y))
        missions.append(reward_mission(Y, lam, TABLE_2_3_DEADLINE, TABLE_2_3_AGENTS,
                                       f"{layout} {k + 1}"))
    return missions


@register("table-2.3", "Sparsity weight gamma = 0 vs 0.3 on uniform and clustered missions, "
          "20 targets, 2 agents (thesis Table 2.3, Section 2.10)")
def table_2_3(out_dir: Path, quick: bool) -> ExperimentOutput:
    """Thesis Table 2.3. ``quick``: one mission per layout, one-step look-ahead."""
    from analysis.plots_mrcp import plot_mrcp_trajectories

    count = 1 if quick else TABLE_2_3_MISSIONS
    lookahead = 1 if quick else TABLE_2_3_LOOKAHEAD
    rows, shown = [], []
    for layout in ("uniform", "clustered"):
        for k, mission in enumerate(table_2_3_missions(layout, count)):
            row: dict[str, Any] = {"layout": layout, "mission": k + 1}
            for gamma in TABLE_2_3_GAMMAS:
                run, wall = run_crh(mission, lookahead=lookahead, gamma=gamma)
                tag = f"gamma_{gamma:g}"
                row.update({f"reward_{tag}": run.summary["total_reward"],
                            f"mission_time_{tag}": run.summary["mission_time"],
                            f"last_reward_time_{tag}": last_reward_time(run),
                            f"wall_time_s_{tag}": wall})
                if layout == "clustered" and k == 0:
                    shown.append((run, f"clustered 1, gamma = {gamma:g}"))
            g0, g3 = (f"reward_gamma_{g:g}" for g in TABLE_2_3_GAMMAS)
            row["change_pct"] = 100.0 * (row[g3] - row[g0]) / row[g0]
            thesis = THESIS_TABLE_2_3[k] if layout == "clustered" else (np.nan,) * 4
            row.update({"thesis_reward_gamma_0": thesis[0], "thesis_mission_time_gamma_0": thesis[1],
                        "thesis_reward_gamma_0.3": thesis[2],
                        "thesis_mission_time_gamma_0.3": thesis[3]})
            rows.append(row)
    table = pd.DataFrame(rows)
    figure = "table-2.3-clustered.png"
    plot_mrcp_trajectories(shown, out_dir / figure, columns=2)
    means = table.groupby("layout", sort=False)[
        ["reward_gamma_0", "reward_gamma_0.3", "mission_time_gamma_0", "mission_time_gamma_0.3",
         "thesis_reward_gamma_0", "thesis_reward_gamma_0.3"]].mean().reset_index()
    means["change_of_mean_pct"] = 100.0 * (means["reward_gamma_0.3"] / means["reward_gamma_0"] - 1)
    means["thesis_change_of_mean_pct"] = 100.0 * (means["thesis_reward_gamma_0.3"]
                                                  / means["thesis_reward_gamma_0"] - 1)
    uniform, clustered = (means.set_index("layout").loc[name] for name in ("uniform", "clustered"))
    ours = table[table["layout"] == "clustered"]
    better = int((ours["reward_gamma_0.3"] > ours["reward_gamma_0"]).sum())
    thesis_better = int((ours["thesis_reward_gamma_0.3"] > ours["thesis_reward_gamma_0"]).sum())
    thesis_times = ours[["thesis_mission_time_gamma_0", "thesis_mission_time_gamma_0.3"]].mean().to_numpy()
    body = f"""\
{count} random missions per layout: {TABLE_2_3_TARGETS} targets in a {SIDE:g} x {SIDE:g} space,
lambda ~ U{TABLE_2_3_REWARD}, D = {TABLE_2_3_DEADLINE:g}, alpha = 1 (worthless after D),
{TABLE_2_3_AGENTS} unit-speed agents starting at the base in the centre, Delta = 0, K = 3
neighbours in (2.17), {lookahead}-step look-ahead (the thesis does not give it; Table 2.2 uses
3). Layouts: `uniform`, and `clustered` with {CLUSTERS} centres uniform in [40, 260]^2 and
normal offsets of standard deviation {CLUSTER_SPREAD:g} (the thesis gives no cluster geometry).
Each mission is run with gamma = 0 and gamma = 0.3; the same missions (seeds 2300 + k) for
both. `thesis_*` columns are the thesis's Table 2.3 (its clustered missions; its positions are
not published), beside ours for reference only; for the uniform case the thesis only says the
rewards are "equal on average".

Means by layout:

{markdown_table(means)}

**Against the thesis.** On the clustered missions gamma = 0.3 changes our mean reward by
{clustered['change_of_mean_pct']:+.1f}% and raises it on {better} of {count} missions; the thesis reports
{clustered['thesis_change_of_mean_pct']:+.1f}% and {thesis_better} of {count}. Our gamma = 0 rewards there are {clustered['reward_gamma_0'] / clustered['thesis_reward_gamma_0']:.2f}
times the thesis's already (mean {clustered['reward_gamma_0']:.2f} vs {clustered['thesis_reward_gamma_0']:.2f}): with these clusters the
gamma = 0 CRH does not leave clusters behind as the thesis's runs apparently did, so the
sparsity factor zeta_i of (2.17) has little to correct. The cluster geometry, which the thesis
does not give, is the main unknown; `python benchmarks/gamma_clusters.py` tries 3, 5 and 9
clusters of spread 5, 12 and 25 (docs/mrcp.md).

`mission_time` is the time of `mission-end` (every target collected and the agents home).
After D = 300 a target is worth 0, every control then scores J = 0 and the controller keeps the
first one (ties), so the agents pick up the worthless targets along detours. Mean mission
times at gamma = 0 and 0.3: uniform {uniform['mission_time_gamma_0']:.0f} and {uniform['mission_time_gamma_0.3']:.0f} (the thesis gives none), clustered
{clustered['mission_time_gamma_0']:.0f} and {clustered['mission_time_gamma_0.3']:.0f} against the thesis's {thesis_times[0]:.0f} and {thesis_times[1]:.0f};
`last_reward_time` (the last collection worth more than 0) is the comparable measure of how
long the rewarding part of the mission took.

{markdown_table(table)}

![{figure}]({figure})
"""
    note = (f"gamma = 0.3 changes the clustered missions' mean reward by {clustered['change_of_mean_pct']:+.1f}% here, "
            f"the thesis's by {clustered['thesis_change_of_mean_pct']:+.1f}%; the page says why they differ.")
    return ExperimentOutput(table=table, markdown=body, figures=[figure], notes=[note])


# ------------------------------------------------------------------------------ event vs time


@register("event-vs-time-crh", "Event-driven against time-driven re-solving of the new CRH: "
          "decisions and total reward (thesis Section 2.4.3)")
def event_vs_time_crh(out_dir: Path, quick: bool) -> ExperimentOutput:
    """Section 2.4.3's argument for the multiple-immediate-target event, measured.
    ``quick``: one mission, two periods."""
    from analysis.plots_mrcp import plot_event_vs_time

    count = 1 if quick else EVENT_VS_TIME_MISSIONS
    periods = EVENT_VS_TIME_PERIODS[1:] if quick else EVENT_VS_TIME_PERIODS
    rows = []
    for k, mission in enumerate(table_2_3_missions("uniform", count)):
        modes = [("event", {}), ("event h=H", {"action_horizon": "planning"})] + [
            (f"time P={p:g}", {"replan": "time", "period": p}) for p in periods]
        for mode, extra in modes:
            run, wall = run_crh(mission, lookahead=EVENT_VS_TIME_LOOKAHEAD, **extra)
            s = run.summary
            rows.append({"mission": k + 1, "mode": mode, "period": extra.get("period", np.nan),
                         "decisions": s["replans"], "total_reward": s["total_reward"],
                         "collected": s["collected"], "mission_time": s["mission_time"],
                         "last_reward_time": last_reward_time(run), "wall_time_s": wall})
    table = pd.DataFrame(rows)
    figure = "event-vs-time-crh.png"
    plot_event_vs_time(table, out_dir / figure)
    means = table.groupby("mode", sort=False)[["decisions", "total_reward", "mission_time",
                                               "wall_time_s"]].mean().reset_index()
    event = table[table["mode"] == "event"].set_index("mission")
    planning = table[table["mode"] == "event h=H"].set_index("mission")
    timed = table[table["mode"].str.startswith("time")]
    fewer = int(sum(event.loc[r.mission, "decisions"] < r.decisions for r in timed.itertuples()))
    better = int(sum(event.loc[r.mission, "total_reward"] >= r.total_reward - 1e-9
                     for r in timed.itertuples()))
    body = f"""\
The first {count} uniform missions of `table-2.3` (20 targets, 2 agents, lambda ~ U(2, 12),
D = 300), {EVENT_VS_TIME_LOOKAHEAD}-step look-ahead, gamma = 0. `event`: the controller
re-solves at the events of Section 2.4.3 (collections, and the multiple-immediate-target event
or H_k when nothing else happens first). `event h=H`: the same without the
multiple-immediate-target event (h_k = H_k, `action_horizon = "planning"`). `time P=...`: it
re-solves every P time units and at no other event (headings are held through collections).
`decisions` is the number of times P_k was solved.

Means by mode:

{markdown_table(means)}

The event-driven controller made fewer decisions than the time-driven one in {fewer} of
{len(timed)} (mission, period) pairs, and collected at least the same reward in {better} of
{len(timed)}. Between its re-solves the time-driven controller holds its headings, also past a
collection, so the agents fly on from a collected target until the period ends. Without the
multiple-immediate-target event the event-driven controller made
{planning["decisions"].mean():.2f} decisions on average (with it: {event["decisions"].mean():.2f})
and collected {planning["total_reward"].mean():.2f} ({event["total_reward"].mean():.2f}); at
least as much as with it on {int((planning["total_reward"] >= event["total_reward"] - 1e-9).sum())}
of {len(event)} missions.

{markdown_table(table)}

![{figure}]({figure})
"""
    return ExperimentOutput(table=table, markdown=body, figures=[figure])
