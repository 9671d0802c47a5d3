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
    ax.set_title(title or result.mission.name, fontsize=8)


def plot_mrcp_trajectories(results: Sequence[tuple[Any, str]], path: Path, columns: int = 4) -> None:
    """A grid of runs, each with its title; base ^, targets o (hollow: not collected)."""
    rows = -(-len(results) // columns)
    fig = _figure((2.6 * columns, 2.6 * rows))
    for k, (result, title) in enumerate(results):
        draw_mrcp(fig.add_subplot(rows, columns, k + 1), result, title)
    _save(fig, path)
