"""Chapter 2 experiments: ``table-2.1`` (the CRH controller as a TSP heuristic, Sections 2.6-2.7).

Registered in the registry of :mod:`analysis.experiments`, which imports this module at its end.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.experiments import ExperimentError, ExperimentOutput, register
from analysis.report import markdown_table

TABLE_2_1_INSTANCES = ("att48", "eil51", "berlin52", "st70", "eil76", "pr76", "rat99", "rd100",
                       "kroA100", "kroB100", "kroC100")
TSPLIB_OPTIMA = {"rat99": 1211.0, "kroB100": 22141.0}
"""Published TSPLIB optima of the instances without a ``.opt.tour`` (Reinelt 1991); the others
are measured by edmas from their ``.opt.tour``."""

THESIS_TABLE_2_1 = {  # optimal, two-step, three-step, limited range, minimum error %
    "att48": (33522, 38011, 37492, 41112, 11.8), "eil51": (426, 547, 480, 507, 12.6),
    "berlin52": (7542, 8713, 8713, 8137, 7.8), "st70": (675, 840, 818, 816, 20.8),
    "eil76": (538, 633, 635, 655, 17.6), "pr76": (108159, 146980, 131678, 146944, 21.7),
    "rat99": (1211, 1451, 1470, 1591, 19.8), "rd100": (7910, 9529, 9123, 9618, 15.3),
    "kroA100": (21282, 25871, 24795, 23782, 11.7), "kroB100": (22141, 28093, 27415, 28581, 23.8),
    "kroC100": (20749, 24603, 25561, 26171, 18.5),
}
SENSING_FRACTION = 0.2
"""Section 2.7: the limited-range agent senses 20% of the mission space's larger side."""
SUM_TAU_RUNS = ("crh_2step", "crh_3step", "crh_2opt_2step", "crh_2opt_3step")
"""The full-information runs whose sums of collection times table-2.1 reports."""
TABLE_2_1_RUNS = tuple(
    (f"{'limited' if limited else 'crh'}{variant}_{k}step", k, limited, refine, sensed)
    for limited, variant, refine, sensed in ((False, "", "none", "replan"), (True, "", "none", "replan"),
                                            (False, "_2opt", "2opt", "replan"),
                                            (True, "_2opt", "2opt", "replan"),
                                            (True, "_wait", "none", "wait"))
    for k in (2, 3))
"""The CRH runs of a table-2.1 row: (key, look-ahead, limited range, refine, sensed)."""
MIN_ERROR_RUNS = {"": ("crh_2step", "crh_3step", "limited_2step", "limited_3step"),
                  "_2opt": ("crh_2opt_2step", "crh_2opt_3step", "limited_2opt_2step",
                            "limited_2opt_3step")}
"""The runs each minimum error (``min_error{suffix}_pct``) is taken over."""


def tsplib_dir() -> Path:
    """The TSPLIB folder: ``$EDMAS_TSPLIB`` if set, else the eleven instances of Table 2.1 that
    edmas ships (``models/data/tsplib``, byte for byte TSPLIB's files)."""
    from models.tsplib import BUNDLED

    if "EDMAS_TSPLIB" not in os.environ:
        return BUNDLED
    folder = Path(os.environ["EDMAS_TSPLIB"])
    if not (folder / "att48.tsp").is_file():
        raise ExperimentError(f"EDMAS_TSPLIB: {folder} has no att48.tsp (unset it to use the "
                              "instances edmas ships)")
    return folder


def crh_tour(instance: Any, lookahead: int, sensing: float | None = None, policy: Any = None,
             **params: Any) -> tuple[np.ndarray, Any]:
    """Run the new CRH (gamma = 0, and ``params`` of :class:`policies.crh.CrhParams`, e.g.
    ``refine = "2opt"``: its reward-to-go tours improved by 2-opt, thesis 5.1.1), or the
    ``policy`` class given (a variant of it), on the instance's mission (Section 2.6); return
    the closed tour as node indexes (node 0 first) and the run."""
    from models.mrcp import run_mrcp
    from models.tsplib import tsp_mission
    from policies.crh import Crh

    run = run_mrcp(tsp_mission(instance, sensing), (policy or Crh)(lookahead=lookahead, gamma=0.0, **params))
    return np.array([0] + [i + 1 for i in run.summary["tours"][0]]), run


def tsplib_optimum(name: str, D: np.ndarray, folder: Path | None = None) -> float:
    """The optimal tour length of instance ``name`` under the distances D: measured on its
    ``.opt.tour`` in ``folder`` (default :func:`tsplib_dir`) where TSPLIB gives one, else the
    published value of :data:`TSPLIB_OPTIMA`."""
    from models.tsplib import read_tour, tour_length

    opt_file = (folder or tsplib_dir()) / f"{name}.opt.tour"
    return tour_length(D, read_tour(opt_file)) if opt_file.is_file() else TSPLIB_OPTIMA[name]


def thesis_length(instance: Any, lookahead: int, sensing: float | None = None, policy: Any = None,
                  E: np.ndarray | None = None, **params: Any) -> int:
    """:func:`crh_tour`'s closed tour measured as the thesis's Table 2.1 appears to measure
    its lengths: unrounded Euclidean (E, default the instance's own), cut to an integer; -1 if
    the tour missed a city."""
    from models.tsplib import is_closed_tour, tour_length

    tour, _ = crh_tour(instance, lookahead, sensing, policy, **params)
    if not is_closed_tour(tour, instance.dimension):
        return -1
    return math.floor(tour_length(euclidean(instance) if E is None else E, tour))


def euclidean(instance: Any) -> np.ndarray:
    """Unrounded Euclidean distances between the instance's nodes: the thesis's Table 2.1 lists
    CRH tour lengths in this metric, truncated (our tours match it there, see the page)."""
    from policies.crh_terms import distances

    return distances(instance.coords, instance.coords)


TOUR_FIGURES = {"table-2.1-tours.png": ("crh_3step",),
                "table-2.1-limited-tours.png": ("limited_2step", "limited_3step")}
"""The figures of table-2.1's tours: the full-information 3-step ones, and the best of the 2-
and 3-step limited-range ones (the ``limited_range`` column)."""


def table_2_1_row(name: str, folder: Path) -> tuple[list[dict[str, Any]], dict[str, tuple[Any, str]]]:
    """Table 2.1's row(s) for one instance: att48 gives an EUC_2D row (the thesis's metric)
    and an ATT row (TSPLIB's), measured on the same tours; and the run and title of its tour
    in each of :data:`TOUR_FIGURES`."""
    from models.tsplib import collection_times, distance_matrix, is_closed_tour, read_tour, read_tsp, tour_length
    from policies.tsp_reference import latency_two_opt, nearest_neighbour, two_opt

    started = time.perf_counter()
    instance = read_tsp(folder / f"{name}.tsp")
    n = instance.dimension
    side = float(np.ptp(instance.coords, axis=0).max())
    tours, runs = {}, {}
    for key, k, limited, refine, sensed in TABLE_2_1_RUNS:
        sensing = SENSING_FRACTION * side if limited else None
        tours[key], runs[key] = crh_tour(instance, k, sensing, refine=refine, sensed=sensed)
        if not is_closed_tour(tours[key], n):
            raise RuntimeError(f"{name}: {key} tour is not a closed tour through every city")
    wall = time.perf_counter() - started
    E = euclidean(instance)
    exact = {key: tour_length(E, tour) for key, tour in tours.items()}
    # the objective the CRH maximizes: the reward (2.4) is n - 1 - sum tau_i / D here
    sum_tau = {key: float(runs[key].events.loc[runs[key].events["kind"] == "collected", "time"].sum())
               for key in SUM_TAU_RUNS}
    opt_file = folder / f"{name}.opt.tour"
    sum_tau_optimal = sum_tau_latency = np.nan
    latency_tour = None
    if opt_file.is_file():  # the optimal tour flown from city 1, in its better direction
        opt = read_tour(opt_file)
        opt = np.roll(opt, -int(np.flatnonzero(opt == 0)[0]))
        opt = min((opt, np.r_[opt[:1], opt[:0:-1]]), key=lambda o: collection_times(E, o).sum())
        sum_tau_optimal = float(collection_times(E, opt).sum())
        latency_tour = latency_two_opt(E, opt)  # improved at what the CRH minimizes
        sum_tau_latency = float(collection_times(E, latency_tour).sum())
    metrics = ["EUC_2D", "ATT"] if instance.edge_weight_type == "ATT" else ["EUC_2D"]
    rows = []
    for metric in metrics:
        D = distance_matrix(instance, metric)
        optimal = tsplib_optimum(name, D, folder)
        lengths = {key: tour_length(D, tour) for key, tour in tours.items()}
        if metric == "EUC_2D":
            euc_lengths = lengths  # what the figures' titles show
        error = {suffix: 100.0 * (min(lengths[k] for k in keys) - optimal) / optimal
                 for suffix, keys in MIN_ERROR_RUNS.items()}
        nn = nearest_neighbour(D)
        thesis = THESIS_TABLE_2_1[name] if metric == "EUC_2D" else (np.nan,) * 5
        rows.append({
            "instance": name if len(metrics) == 1 else f"{name} ({metric})",
            "optimal": optimal, "crh_2step": lengths["crh_2step"],
            "crh_3step": lengths["crh_3step"],
            "limited_range": min(lengths["limited_2step"], lengths["limited_3step"]),
            "min_error_pct": error[""],
            "crh_2opt_2step": lengths["crh_2opt_2step"], "crh_2opt_3step": lengths["crh_2opt_3step"],
            "crh_2opt": min(lengths["crh_2opt_2step"], lengths["crh_2opt_3step"]),
            "limited_range_2opt": min(lengths["limited_2opt_2step"], lengths["limited_2opt_3step"]),
            "min_error_2opt_pct": error["_2opt"],
            "limited_range_wait": min(lengths["limited_wait_2step"], lengths["limited_wait_3step"]),
            "crh_2step_exact": exact["crh_2step"], "crh_3step_exact": exact["crh_3step"],
            **{f"limited_range{mode}_exact": min(exact[f"limited{mode}_2step"], exact[f"limited{mode}_3step"])
               for mode in ("", "_wait")},
            # the thesis's form: its lengths are unrounded Euclidean ones cut to integers
            **{f"min_error{suffix}_exact_pct":
               100.0 * (math.floor(min(exact[k] for k in keys)) - optimal) / optimal
               if metric == "EUC_2D" else np.nan for suffix, keys in MIN_ERROR_RUNS.items()},
            "nearest_neighbour": tour_length(D, nn), "nn_2opt": tour_length(D, two_opt(D, nn)),
            "metric": metric, "optimal_from": "opt.tour" if opt_file.is_file() else "TSPLIB table",
            "replans_3step": runs["crh_3step"].summary["replans"],
            "replans_limited_3step": runs["limited_3step"].summary["replans"],
            "replans_2opt_2step": runs["crh_2opt_2step"].summary["replans"],
            "replans_2opt_3step": runs["crh_2opt_3step"].summary["replans"],
            "mission_time_2opt_2step": runs["crh_2opt_2step"].summary["mission_time"],
            "cycles_broken": sum(run.summary["cycles_broken"] for run in runs.values()),
            "sum_tau_optimal": sum_tau_optimal, **{f"sum_tau_{key}": sum_tau[key] for key in SUM_TAU_RUNS},
            "optimal_latency_2opt": np.nan if latency_tour is None else tour_length(D, latency_tour),
            "sum_tau_optimal_latency_2opt": sum_tau_latency,
            "wall_time_s": wall,
            # Section 2.7: the limited-range runs "about an order of magnitude shorter"
            **{f"wall_time_{kind}_s": sum(runs[f"{kind}_{k}step"].summary["wall_time_s"] for k in (2, 3))
               for kind in ("crh", "limited")},
            "thesis_optimal": thesis[0], "thesis_crh_2step": thesis[1],
            "thesis_crh_3step": thesis[2], "thesis_limited_range": thesis[3],
            "thesis_min_error_pct": thesis[4],
        })
    figures = {}
    for figure, keys in TOUR_FIGURES.items():
        key = min(keys, key=euc_lengths.__getitem__)  # the first of equal lengths
        k, limited = next((k, limited) for run, k, limited, *_ in TABLE_2_1_RUNS if run == key)
        label = f"{k}-step" + (" limited" if limited else "")
        figures[figure] = (runs[key], f"{name}: {label}, {euc_lengths[key]:.0f}")
    return rows, figures


@register("table-2.1", "CRH as a TSP heuristic on TSPLIB instances (thesis Table 2.1, "
          "Sections 2.6-2.7)")
def table_2_1(out_dir: Path, quick: bool) -> ExperimentOutput:
    """Thesis Table 2.1. ``quick``: the three smallest instances."""
    from analysis.plots_mrcp import plot_mrcp_trajectories

    folder = tsplib_dir()
    names = TABLE_2_1_INSTANCES[:3] if quick else TABLE_2_1_INSTANCES
    started = time.perf_counter()
    rows, runs = [], {figure: [] for figure in TOUR_FIGURES}
    for name in names:
        r, f = table_2_1_row(name, folder)
        rows += r
        for figure, run in f.items():
            runs[figure].append(run)
    wall = time.perf_counter() - started
    table = pd.DataFrame(rows)
    for figure, figure_runs in runs.items():
        plot_mrcp_trajectories(figure_runs, out_dir / figure)
    euc = table[table["metric"] == "EUC_2D"]
    ours = euc["min_error_pct"]
    theirs = euc["thesis_min_error_pct"]
    at_or_under = int((ours <= theirs + 1e-9).sum())
    refined = euc["min_error_2opt_pct"]
    cut = {suffix: np.floor(10.0 * euc[f"min_error{suffix}_exact_pct"]) / 10.0 for suffix in MIN_ERROR_RUNS}
    combined = np.minimum(ours, refined)

    def within_one(ours_exact: str, theirs_: str) -> pd.Series:  # in the thesis's integer lengths
        return (np.floor(euc[ours_exact]) - euc[theirs_]).abs() <= 1.0

    same = [f"{name} {k}-step" for k in (2, 3)
            for name in euc.loc[within_one(f"crh_{k}step_exact", f"thesis_crh_{k}step"), "instance"]]
    same_limited = {mode: euc.loc[within_one(f"limited_range{mode}_exact", "thesis_limited_range"),
                                  "instance"].tolist() for mode in ("", "_wait")}
    chatter = euc.loc[euc["replans_2opt_2step"] > 10 * euc["replans_3step"], "instance"].tolist()
    with_opt = euc[euc["sum_tau_optimal"].notna()]
    crh_tau = with_opt[[f"sum_tau_{key}" for key in SUM_TAU_RUNS]].min(axis=1)
    below = 100.0 * (crh_tau / with_opt["sum_tau_optimal"] - 1.0)
    tau_plain = euc[["sum_tau_crh_2step", "sum_tau_crh_3step"]].min(axis=1)
    tau_refined = euc[["sum_tau_crh_2opt_2step", "sum_tau_crh_2opt_3step"]].min(axis=1)
    latency_gain = 100.0 * (1.0 - with_opt["sum_tau_optimal_latency_2opt"] / with_opt["sum_tau_optimal"])
    latency_longer = 100.0 * (with_opt["optimal_latency_2opt"] / with_opt["optimal"] - 1.0)
    most = with_opt["instance"].iloc[int(np.argmax(latency_longer.to_numpy()))]
    shorter = euc["crh_2opt"] < euc[["crh_2step", "crh_3step"]].min(axis=1)
    traded = int((shorter & (tau_refined > tau_plain)).sum())
    images = "\n".join(f"![{figure}]({figure})\n" for figure in TOUR_FIGURES)
    body = f"""\
One agent at speed 1 starts and ends at city 1 (the base); every other city is a target of
reward 1 with a linear discount (alpha = 1) whose deadline, n times the bounding-box diagonal,
exceeds any tour; gamma = 0, capture radius 0. The new CRH (Section 2.4) with two- and
three-step look-ahead (event-driven), and a limited-range agent that senses
{SENSING_FRACTION:.0%} of the larger side of the bounding box (best of 2- and 3-step; it
searches the nearest unsensed part of the space when it knows no target). Lengths are the
closed tours' TSPLIB lengths (EUC_2D; att48 also under ATT, TSPLIB's own metric, whose
optimum is 10628 — the thesis's 33522 is the EUC_2D length of that tour).

`optimal` is measured by edmas from the instance's `.opt.tour` where TSPLIB gives one (rat99,
kroB100: TSPLIB's published optimum). `nearest_neighbour` and `nn_2opt` are reference tours
computed by edmas. Columns `thesis_*` are the thesis's Table 2.1, for reference only; the runs
are deterministic, and differences from the thesis are expected (its implementation details,
such as capture radius and tie rules, are not given).

Mean minimum error (EUC_2D rows): **edmas {ours.mean():.2f}%**, thesis {theirs.mean():.2f}%;
instances at or under the thesis's minimum error: {at_or_under} of {len(euc)}. In the thesis's
own form (`min_error_exact_pct`: our best tour's unrounded Euclidean length cut to an integer,
against the same optimum, the percentage then cut to 0.1 as the thesis's are):
{int((cut[""] <= theirs + 1e-9).sum())} of {len(euc)} at or under
({", ".join(euc.loc[cut[""] <= theirs + 1e-9, "instance"]) or "none"}), mean
{euc["min_error_exact_pct"].mean():.2f}%.
Every CRH tour was checked to be a closed tour through every city once.

**Exact matches with the thesis.** The thesis's CRH lengths appear to be unrounded Euclidean
lengths cut to integers (not TSPLIB's rounded EUC_2D): `crh_2step_exact` / `crh_3step_exact`
are our tours in that metric, and {len(same)} of {2 * len(euc)} thesis numbers are within 1 of
ours ({", ".join(same) or "none"}). The method is reproduced where the thesis's run is; the other
differences come from details the thesis does not give (none of: the leg to the first target
omitted from (2.28), J_Step accumulated over siblings as Algorithm 2's pseudo-code reads, the
last instead of the first maximum, exact instead of tolerant active-set ties, reproduced the
other numbers; deeper look-ahead did not either). Its limited-range numbers within 1 of ours:
{len(same_limited[""])} of {len(euc)} ({", ".join(same_limited[""]) or "none"};
`limited_range_exact`), and {len(same_limited["_wait"])} of {len(euc)}
({", ".join(same_limited["_wait"]) or "none"}) when a newly sensed target waits for the
controller's next decision due instead of triggering one (`sensed = "wait"`, columns
`limited_range_wait`, `limited_range_wait_exact`): the thesis's agent likely re-solved only at
its other events.

**2-opt-refined reward-to-go** (`refine = "2opt"`, thesis 5.1.1): `crh_2opt_2step`,
`crh_2opt_3step` and their best `crh_2opt`, the limited-range agent with it
(`limited_range_2opt`, best of 2 and 3 steps), and `min_error_2opt_pct`, the minimum error over
these three as `min_error_pct` is over the unrefined three: mean **{refined.mean():.2f}%**
(goal: under 12%; at or under the thesis's minimum error: {int((refined <= theirs + 1e-9).sum())}
of {len(euc)}, in the thesis's form {int((cut["_2opt"] <= theirs + 1e-9).sum())} of {len(euc)}
with mean {euc["min_error_2opt_exact_pct"].mean():.2f}%; best of the original and refined
columns: {combined.mean():.2f}%);
instances where it beats the original minimum error: {int((refined < ours - 1e-9).sum())} of
{len(euc)}. The refinement does not bring every instance to the thesis's figure: the CRH
maximizes the reward, sum of (1 - t_i / D), i.e. it minimizes the sum of collection times (a
latency objective), and a shorter estimated tour is not always a better latency estimate.

**The CRH's own objective.** With unit rewards, a linear discount and every tau_i < D, the
reward (2.4) is n - 1 - (sum of tau_i) / D, so the CRH minimizes the sum of the collection times,
not the tour length. `sum_tau_*` are those sums for the full-information runs and, in
`sum_tau_optimal`, for the optimal tour flown from city 1 in its better direction (unrounded
Euclidean, speed 1; blank where TSPLIB gives no optimal tour). The smallest sum of the four CRH
runs is below the optimal tour's on **{int((below < 0).sum())} of {len(with_opt)}** instances (by
{-below.mean():.1f}% on average, from {-below.max():.1f}% to {-below.min():.1f}%): on its own
objective the CRH beats the shortest tour. The length goals thus ask for something other than
what the controller optimizes: a reward-to-go that estimates the reward better makes a better
minimizer of collection times, not necessarily a shorter tour, and the 2-opt refinement, which
estimates with shorter tours, shortened the best full-information tour while raising the
smallest sum of collection times on {traded} of {len(euc)} instances. Near the shortest tour,
tours better at that objective are longer: 2-opt on the sum of collection times
(`policies.tsp_reference.latency_two_opt`), started from the optimal tour in its better
direction, lowers the sum by {latency_gain.mean():.1f}% on average (up to {latency_gain.max():.1f}%)
and lengthens the tour by {latency_longer.mean():.1f}% (up to {latency_longer.max():.1f}%, {most};
columns `optimal_latency_2opt`, `sum_tau_optimal_latency_2opt`).

With the refined reward-to-go, event-driven
re-solving can close a loop (the agent bounces between two equidistant targets at the
multiple-immediate-target events and comes back to where it was): the controller then holds
its headings for H_k (docs/mrcp.md, "Cycles"). `cycles_broken` counts those decisions over
the row's {len(TABLE_2_1_RUNS)} runs (in all: {int(euc["cycles_broken"].sum())}). Runs whose 2-step refined
controller still made more than 10 times the decisions of the plain 3-step run:
{", ".join(chatter) or "none"}.
Wall time of the whole table: {wall:.1f} s. The limited-range agent's 2- and 3-step runs
took {euc["wall_time_limited_s"].sum() / euc["wall_time_crh_s"].sum():.2f} times as long as the
full-information ones (`wall_time_limited_s`, `wall_time_crh_s`; the thesis, Section 2.7:
"about an order of magnitude shorter"), with {euc["replans_limited_3step"].sum() / euc["replans_3step"].sum():.2f}
times their decisions at 3 steps (`replans_limited_3step`, `replans_3step`): each newly sensed
city is an event.

{markdown_table(table)}

The full-information 3-step tours, then the limited-range tours of the `limited_range` column:

{images}"""
    main = ["instance", "optimal", "optimal_from", "crh_2step", "crh_3step", "limited_range", "min_error_pct",
            "crh_2step_exact", "crh_3step_exact", "limited_range_exact", "min_error_exact_pct", "crh_2opt",
            "limited_range_2opt", "min_error_2opt_pct", "nn_2opt", "sum_tau_optimal", "sum_tau_crh_3step"]
    return ExperimentOutput(table=table, markdown=body, figures=list(TOUR_FIGURES),
                            report_columns=main + [c for c in table.columns if c.startswith("thesis_")],
                            notes=table_2_1_notes(table))


def table_2_1_notes(table: pd.DataFrame) -> list[str]:
    """What report.md says above table-2.1's columns: which lengths the thesis's compare with,
    and the rows whose ``optimal`` is a published input rather than measured."""
    notes = ["The thesis's lengths compare with the `_exact` columns (unrounded Euclidean lengths cut "
             "to an integer, as its Table 2.1 appears to measure them), TSPLIB's optima with the others."]
    published = table.loc[table["optimal_from"] != "opt.tour", "instance"].tolist()
    if published:
        notes.append(f"Published input: `optimal` of {', '.join(published)}: TSPLIB's published optimum "
                     "(`optimal_from`), as TSPLIB gives no optimal tour to measure.")
    return notes
