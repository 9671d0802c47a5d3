"""Figures of one simulation run, drawn as in the thesis (Figures 4.4-4.11).

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, never through pyplot:
plotting needs no display, does not switch the caller's backend, keeps no global state and gives
the same bytes for the same run.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle
from matplotlib.ticker import MaxNLocator

TARGET_COLOR = "tab:blue"
BASE_COLOR = "tab:green"
AGENT_COLOR = "tab:gray"
BASE_STYLE: dict[str, Any] = {"marker": "s", "ms": 10, "color": BASE_COLOR, "mec": "black",
                              "mew": 0.6, "ls": "none", "zorder": 3}
"""The base's marker: a square under the start markers, larger, so both show where they meet."""
START_STYLE: dict[str, Any] = {"marker": "^", "ms": 6, "mec": "black", "mew": 0.6, "ls": "none",
                               "zorder": 4}
"""An agent's start marker (in the agent's colour), above its path and the base."""


AGENT_LINESTYLES = ("-", "--", ":", "-.")
"""Each time tab10's colours come round again the agents' line style changes (agents 10-19 are
dashed, ...), so that no two of the first 40 agents look alike."""


def agent_line(j: int) -> dict[str, Any]:
    """Agent j's path style in every trajectory plot: a colour of tab10 from its fourth on
    (cyclic) and a line style of :data:`AGENT_LINESTYLES`."""
    colors = matplotlib.colormaps["tab10"].colors
    return {"color": colors[(j + 3) % len(colors)],
            "ls": AGENT_LINESTYLES[j // len(colors) % len(AGENT_LINESTYLES)]}


MAX_LEGEND_AGENTS = 12
"""Up to this many agents the legends name each one; beyond, one entry stands for them all (a
legend of 100 agents squeezed the axes to nothing)."""


def agent_label(j: int, n_agents: int) -> str | None:
    """Agent j's legend label among ``n_agents``: ``agent j``, or past
    :data:`MAX_LEGEND_AGENTS` agents one label for them all, on agent 0's path."""
    if n_agents <= MAX_LEGEND_AGENTS:
        return f"agent {j}"
    return f"agents 0-{n_agents - 1} (a style each)" if j == 0 else None


def start_key() -> Line2D:
    """The legend's key of the start markers (each drawn in its agent's colour)."""
    return Line2D([], [], color=AGENT_COLOR, label="start", **START_STYLE)


def plot_trajectories(result: Any, path: Path) -> None:
    """Agent paths over [0, T], targets with their range circles, the base with its range and
    the mission space's bounds, with equal aspect. ``result`` is a ``models.simulate.RunResult``."""
    mission = result.mission
    fig = _figure((6.0, 6.0))
    ax = fig.add_subplot()
    (x0, x1), (y0, y1) = mission.space
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color="black", lw=1.0,
                           label="mission space"))
    # a range circle about a point of the space with a radius beyond twice its diagonal lies
    # outside the view: drawn at that radius it looks the same (Agg stalls on radius 1e30)
    reach = 2.0 * math.hypot(x1 - x0, y1 - y0)
    for i, target in enumerate(mission.targets):
        x, y = target.position
        ax.plot([x], [y], "o", color=TARGET_COLOR, ms=5, label="targets" if i == 0 else None)
        for r in _ranges(target, mission.N):
            ax.add_patch(Circle((x, y), min(r, reach), fill=False, ls="--", lw=0.8,
                                color=TARGET_COLOR, label="target range" if i == 0 else None))
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    if mission.base is not None:
        x, y = mission.base.position
        ax.plot([x], [y], label="base", **BASE_STYLE)
        for r in _ranges(mission.base, mission.N):
            ax.add_patch(Circle((x, y), min(r, reach), fill=False, ls="--", lw=0.8,
                                color=BASE_COLOR, label="base range"))
    for j, positions in enumerate(result.paths):
        line = agent_line(j)
        ax.plot(positions[:, 0], positions[:, 1], lw=1.2, label=agent_label(j, mission.N), **line)
        ax.plot(positions[:1, 0], positions[:1, 1], color=line["color"], **START_STYLE)
    pad = 0.03 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"{mission.name or 'mission'}: trajectories", parse_math=False)  # a name is text
    ax.legend(handles=[*ax.get_legend_handles_labels()[0], start_key()], loc="upper left",
              bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    _save(fig, path)


def plot_queues(result: Any, path: Path) -> None:
    """Total data at the targets (blue), on board the agents (gray) and at the base (green)
    against time, as in the bottom panels of thesis Figures 4.4-4.11."""
    samples = result.samples
    fig = _figure((7.0, 3.2))
    ax = fig.add_subplot()
    ax.plot(samples["time"], samples["X_total"], color=TARGET_COLOR, lw=1.2,
            label="at targets (sum X)")
    ax.plot(samples["time"], samples["Z_total"], color=AGENT_COLOR, lw=0.8, ls="--",
            label="on agents (sum Z)")
    if result.mission.delivers:
        ax.plot(samples["time"], samples["Y_total"], color=BASE_COLOR, lw=1.2,
                label="at base (sum Y)")
    ax.set_xlim(0.0, result.mission.horizon)
    ax.set_xlabel("time")
    ax.set_ylabel("data")
    ax.set_title(f"{result.mission.name or 'mission'}: total data", parse_math=False)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, frameon=False)
    _save(fig, path)


def _ranges(site: Any, n_agents: int) -> list[float]:
    """The distinct ranges of a target or the base over the agents (one circle each)."""
    return sorted({float(site.range_for(j)) for j in range(max(n_agents, 1))})


def _figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> None:
    """Write PNG without a software stamp, so the bytes depend only on the drawing. A
    character of a mission's name that the font lacks (CJK, a control character) is drawn as a
    box without matplotlib's two-line warning per character: the name is a title, not data."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r"Glyph \d+ .*missing from font", UserWarning)
        fig.savefig(path, dpi=120, metadata={"Software": None})


def plot_convergence(history: Any, path: Path, title: str = "") -> None:
    """J per iteration of ``policies.optimize.optimize`` (its ``history`` DataFrame), with the
    best J so far, and J1, J2 on the same axes."""
    fig = _figure((7.0, 3.2))
    ax = fig.add_subplot()
    it = history["iteration"]
    ax.plot(it, history["J"], "o-", ms=3, lw=1.2, color="black", label="J")
    ax.plot(it, history["J"].cummin(), ":", lw=1.0, color="black", label="best J so far")
    ax.plot(it, history["J1"], "-", lw=0.8, color=TARGET_COLOR, label="J1")
    ax.plot(it, history["J2"], "-", lw=0.8, color=BASE_COLOR, label="J2")
    ax.set_xlabel("iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("objective")
    ax.set_title(f"{title}: convergence" if title else "convergence", parse_math=False)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, frameon=False)
    _save(fig, path)
