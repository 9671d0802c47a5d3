"""Figures of MRCP runs (thesis Chapter 2): agent paths over the targets and the base."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import LogFormatter

from analysis.plots import (AGENT_COLOR, BASE_COLOR, BASE_STYLE, START_STYLE, TARGET_COLOR, _figure,
                            _save, agent_label, agent_line, start_key)


FAILURE_STYLE = {"marker": "x", "ls": "none", "ms": 7, "mew": 1.6}
"""Where an agent failed: a cross in its colour (in the legend, in the neutral agent colour)."""


def draw_mrcp(ax: Any, result: Any, title: str = "") -> None:
    """One run on ``ax``: the base, the targets (hollow: not collected), each agent's path and
    start, a cross where an agent failed; titled ``title`` (default: the mission's name) and the run's total reward."""
    system = result.system
    Y = system.Y[: system.n]
    done = system.collector[: system.n] >= 0
    ax.plot([system.base[0]], [system.base[1]], label="base", **BASE_STYLE)
    ax.plot(Y[done, 0], Y[done, 1], "o", color=TARGET_COLOR, ms=4, label="target, collected")
    ax.plot(Y[~done, 0], Y[~done, 1], "o", mfc="none", color=TARGET_COLOR, ms=4,
            label="target, not collected")
    for j, path in enumerate(result.paths):
        line = agent_line(j)
        ax.plot(path[:, 1], path[:, 2], lw=0.9, label=agent_label(j, len(result.paths)), **line)
        ax.plot(path[:1, 1], path[:1, 2], color=line["color"], **START_STYLE)
        if system.fails[j] <= system.now:  # its path ends where it failed
            ax.plot(path[-1:, 1], path[-1:, 2], color=line["color"], label="failure", **FAILURE_STYLE)
    # equal aspect by the limits: a box shrunk to it lets the layout clip the y label
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x", fontsize=8)
    ax.set_ylabel("y", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(_title(result, title), fontsize=9, parse_math=False)  # a name is text, not TeX


def _title(result: Any, title: str) -> str:
    """``title`` (default: the mission's name) and, on a second line, the run's total reward."""
    name = title or result.mission.name or "mission"
    reward = result.summary.get("total_reward")
    return name if reward is None else f"{name}\ntotal reward {reward:.2f}"


def plot_mrcp_trajectories(results: Sequence[tuple[Any, str]], path: Path,
                           columns: int = 4) -> None:
    """A grid of runs (at most ``columns`` a row, the rows as even as can be: 3 runs in one row
    of 3, 5 in two of 3), each drawn by :func:`draw_mrcp`, with one legend for all the panels."""
    rows = -(-len(results) // max(columns, 1))
    columns = max(1, -(-len(results) // max(rows, 1)))
    panel = 4.8 if columns == 1 else 3.4
    fig = _figure((panel * columns + 1.4, panel * rows + 0.4))
    for k, (result, title) in enumerate(results):
        draw_mrcp(fig.add_subplot(rows, columns, k + 1), result, title)
    _shared_legend(fig)
    _save(fig, path)


def _shared_legend(fig: Figure) -> None:
    """One legend, right of the panels, of every label on them (the first artist of each: the
    styles are the same in every panel; a failure's cross in the neutral colour, as each is in
    its agent's) and the start markers' key."""
    keys: dict[str, Any] = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            keys.setdefault(label, handle)
    if "failure" in keys:
        keys["failure"] = Line2D([], [], color=AGENT_COLOR, label="failure", **FAILURE_STYLE)
    fig.legend(handles=[*keys.values(), start_key()], loc="outside right upper", fontsize=8,
               frameon=False)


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
    """Decisions (log scale, plain numbers) and total reward of each re-solving mode, one line
    per mission (columns ``mission, mode, decisions, total_reward``)."""
    fig = _figure((8.0, 3.4))
    fig.suptitle("Event- vs time-driven re-solving of the CRH", fontsize=10)
    modes = list(dict.fromkeys(table["mode"]))
    x = range(len(modes))
    for k, column in enumerate(("decisions", "total_reward")):
        ax = fig.add_subplot(1, 2, k + 1)
        for mission, part in table.groupby("mission"):
            values = part.set_index("mode").loc[modes, column]
            ax.plot(x, values, "o-", lw=0.8, label=f"mission {mission}")
        ax.set_xticks(list(x))
        ax.set_xticklabels(modes, fontsize=7)
        ax.set_xlabel("re-solving mode", fontsize=8)
        ax.set_ylabel(column.replace("_", " "), fontsize=8)
        if column == "decisions":
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(LogFormatter())  # 60, not 6 x 10^1
            ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False,
                                                      minor_thresholds=(2, 0.5)))
        ax.tick_params(which="both", labelsize=7)
    fig.axes[0].legend(fontsize=6)
    _save(fig, path)
