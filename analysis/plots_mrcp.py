"""Figures of MRCP runs (thesis Chapter 2): agent paths over the targets and the base."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

from analysis.plots import BASE_COLOR, TARGET_COLOR, _figure, _save


def draw_mrcp(ax: Any, result: Any, title: str = "") -> None:
    """One run on ``ax``: targets (collected: filled), the base, each agent's path."""
    system = result.system
    Y = system.Y[: system.n]
    done = system.collector[: system.n] >= 0
    ax.plot(Y[done, 0], Y[done, 1], "o", color=TARGET_COLOR, ms=3)
    ax.plot(Y[~done, 0], Y[~done, 1], "o", mfc="none", color=TARGET_COLOR, ms=3)
    ax.plot([system.base[0]], [system.base[1]], "^", color=BASE_COLOR, ms=6)
    colors = matplotlib.colormaps["tab10"].colors
    for j, path in enumerate(result.paths):
        ax.plot(path[:, 1], path[:, 2], "-", lw=0.9, color=colors[(j + 3) % len(colors)])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title or result.mission.name, fontsize=8, parse_math=False)  # a name is text, not TeX


def plot_mrcp_trajectories(results: Sequence[tuple[Any, str]], path: Path, columns: int = 4) -> None:
    """A grid of runs, each with its title; base ^, targets o (hollow: not collected)."""
    rows = -(-len(results) // columns)
    fig = _figure((2.6 * columns, 2.6 * rows))
    for k, (result, title) in enumerate(results):
        draw_mrcp(fig.add_subplot(rows, columns, k + 1), result, title)
    _save(fig, path)


def plot_lookahead(table: Any, path: Path, columns: int = 3) -> None:
    """Figure 2.13: the CRH reward against the look-ahead depth, one panel per instance, with
    the exact optimum as a dashed line (columns ``instance, lookahead, reward, optimal``) and,
    if the table has ``visit_tree_reward``, the full-depth visit tree's reward dotted."""
    groups = list(table.groupby("instance"))
    columns = min(columns, len(groups))
    rows = -(-len(groups) // columns)
    fig = _figure((3.2 * columns, 2.6 * rows))
    for k, (instance, part) in enumerate(groups):
        ax = fig.add_subplot(rows, columns, k + 1)
        ax.plot(part["lookahead"], part["reward"], "o-", color=TARGET_COLOR, label="CRH")
        ax.axhline(float(part["optimal"].iloc[0]), ls="--", color=BASE_COLOR, label="optimum")
        if "visit_tree_reward" in part:
            ax.axhline(float(part["visit_tree_reward"].iloc[0]), ls=":", color="black",
                       label="visit tree, full depth (ours)")
        ax.set_xticks(part["lookahead"].tolist())
        ax.set_title(f"instance {instance}", fontsize=8)
        ax.set_xlabel("look-ahead steps", fontsize=8)
        ax.set_ylabel("total reward", fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=7)
    _save(fig, path)


def plot_event_vs_time(table: Any, path: Path) -> None:
    """Decisions (log scale) and total reward of each re-solving mode, one line per mission
    (columns ``mission, mode, decisions, total_reward``)."""
    fig = _figure((8.0, 3.0))
    modes = list(dict.fromkeys(table["mode"]))
    x = range(len(modes))
    for k, column in enumerate(("decisions", "total_reward")):
        ax = fig.add_subplot(1, 2, k + 1)
        for mission, part in table.groupby("mission"):
            values = part.set_index("mode").loc[modes, column]
            ax.plot(x, values, "o-", lw=0.8, label=f"mission {mission}")
        ax.set_xticks(list(x))
        ax.set_xticklabels(modes, fontsize=7)
        ax.set_ylabel(column.replace("_", " "), fontsize=8)
        if column == "decisions":
            ax.set_yscale("log")
        ax.tick_params(labelsize=7)
    fig.axes[0].legend(fontsize=6)
    _save(fig, path)
